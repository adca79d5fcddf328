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
