"""Exceptions the library raises on purpose; the CLI prints their message as one line."""


class PolicySearchError(Exception):
    """Base class for errors with a message meant for the user."""


class NonFiniteError(PolicySearchError, ValueError):
    """Parameters, returns or a search distribution became NaN or infinite.

    ``problem`` is what happened without advice, so a caller (the runner, the CLI) can name
    the remedy that fits its own interface; ``str(exc)`` adds the Python-side ``remedy``.
    """

    def __init__(self, problem: str, remedy: str = "") -> None:
        super().__init__(f"{problem}; {remedy}" if remedy else problem)
        self.problem, self.remedy = problem, remedy


class TaskWarning(RuntimeWarning):
    """Something a task did to some of a batch's episodes that a run reports: ``kind`` says what
    (one sentence, the same for every batch), ``count`` how many episodes. The runner adds the
    counts up in the run directory's ``warnings.json`` and summary.md, whichever backend ran them."""

    def __init__(self, kind: str, count: int = 1) -> None:
        super().__init__(f"{kind} ({count} episode{'s' if count != 1 else ''})")
        self.kind, self.count = kind, int(count)

    def __reduce__(self):  # pickled back from worker processes
        return type(self), (self.kind, self.count)
