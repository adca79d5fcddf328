import json
from pathlib import Path

import pytest

DATA = Path(__file__).resolve().parent / "data"  # shipped with the tests: a clone needs nothing beside it


@pytest.fixture(scope="session")
def reference_cases():
    return json.loads((DATA / "ball_throw_reference.json").read_text())["cases"]


@pytest.fixture
def libm_numpy(monkeypatch):
    """The cart-pole's numpy path with libm's sin, cos and tanh, as the compiled kernels call them."""
    from cartpole_helpers import use_libm_numpy

    use_libm_numpy(monkeypatch)
