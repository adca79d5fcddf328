"""Tasks that misbehave on purpose, importable by worker processes (spawn and Ray)."""

import os
import signal
from pathlib import Path

from policysearch.tasks.cartpole import CartPoleBalance


class DyingTask(CartPoleBalance):
    """The cart-pole, except that the first ``deaths`` evaluations kill their own worker process."""

    def __init__(self, marker_dir, deaths=1, **options):
        super().__init__(**options)
        self.marker_dir, self.deaths = str(marker_dir), deaths

    def evaluate_seeded(self, thetas, seeds):
        for k in range(self.deaths):  # claim a death atomically: two workers must not both take the same one
            try:
                os.close(os.open(Path(self.marker_dir, f"death-{k}"), os.O_CREAT | os.O_EXCL))
            except FileExistsError:
                continue
            os.kill(os.getpid(), signal.SIGKILL)
        return super().evaluate_seeded(thetas, seeds)

    def __repr__(self):
        return "DyingTask()"


class BrokenTask(CartPoleBalance):
    """Raises on every evaluation, as a task with a bug would."""

    def evaluate_seeded(self, thetas, seeds):
        raise ValueError("the simulator lost its mesh")

    def __repr__(self):
        return "BrokenTask()"
