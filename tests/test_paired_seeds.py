"""Common random numbers for antithetic pairs (``Setting.paired_seeds``): PGPE's mu + eps_i and
mu - eps_i meet the same simulation seed, on every backend."""

import numpy as np
import pytest

from policysearch.experiments import ExperimentConfig, Setting, run
from policysearch.experiments.registry import TASKS
from policysearch.experiments.seeding import sample_seeds
from policysearch.search.pgpe import PGPE


class SeedRecorder:
    """A noisy one-dimensional task that records the seed each sample was evaluated with."""

    dim = 2
    seen: list = []

    def evaluate_seeded(self, thetas, seeds):
        SeedRecorder.seen.append((np.array(thetas), np.array(seeds)))
        noise = np.array([np.random.default_rng(int(s)).normal() for s in seeds])
        return -np.sum(thetas**2, axis=1) + noise

    def evaluate(self, thetas, rng):
        return -np.sum(thetas**2, axis=1) + rng.normal(size=len(thetas))


@pytest.fixture
def recorder():
    TASKS["seed-recorder"] = SeedRecorder
    SeedRecorder.seen = []
    yield SeedRecorder
    del TASKS["seed-recorder"]


def test_pgpe_pairs_share_their_seed(tmp_path, recorder):
    assert np.array_equal(PGPE(np.zeros(2), 1.0, n_pairs=3).seed_groups(6), [0, 1, 2, 0, 1, 2])
    assert np.array_equal(PGPE(np.zeros(2), 1.0, n_pairs=3, symmetric=False).seed_groups(3), [0, 1, 2])
    setting = Setting(key="p", task="seed-recorder", optimizer="pgpe", optimizer_options={"n_pairs": 3},
                      initial_std=1.0, iterations=2, repetitions=1, paired_seeds=True)
    run(ExperimentConfig(name="paired", settings=(setting,)), tmp_path, show_progress=False)
    for iteration, (thetas, seeds) in enumerate(recorder.seen):
        middle = (thetas[:3] + thetas[3:]) / 2  # antithetic pairs about one mean
        np.testing.assert_allclose(middle, np.broadcast_to(middle[0], middle.shape), atol=1e-12)
        assert np.array_equal(seeds[:3], seeds[3:]) and len(set(seeds[:3].tolist())) == 3
        assert np.array_equal(seeds[:3], sample_seeds(0, 0, iteration, 6)[:3])  # the first n_pairs seeds
    recorder.seen = []
    run(ExperimentConfig(name="plain", settings=(setting.__class__(**{**setting.__dict__, "paired_seeds": False}),)),
        tmp_path, show_progress=False)
    assert len(set(recorder.seen[0][1].tolist())) == 6  # without it every sample has its own seed


def test_paired_seeds_needs_an_optimizer_that_pairs(tmp_path, recorder):
    setting = Setting(key="x", task="seed-recorder", optimizer="xnes", initial_std=1.0, iterations=1, repetitions=1,
                      paired_seeds=True)
    with pytest.raises(ValueError, match="paired_seeds needs an optimizer that pairs its samples"):
        run(ExperimentConfig(name="x", settings=(setting,)), tmp_path, show_progress=False)
    with pytest.raises(ValueError, match="paired_seeds must be true or false"):
        Setting(key="x", paired_seeds="yes")
