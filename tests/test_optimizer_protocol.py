"""Every registered optimizer honours the same ask/tell contract (issue: one protocol for all)."""

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from policysearch.errors import NonFiniteError
from policysearch.experiments.registry import OPTIMIZERS, make_optimizer
from policysearch.search import Optimizer

NAMES = sorted(OPTIMIZERS)
DIM = 4


def _jsonable(obj):
    return obj.tolist() if isinstance(obj, np.ndarray) else obj.item() if isinstance(obj, np.generic) else obj


def _round_trip(state):
    return json.loads(json.dumps(state, default=_jsonable))


def _sphere(thetas):
    return -np.sum((thetas - 0.5) ** 2, axis=1)


def _steps(opt, rng, n, scale=1.0, transform=None):
    for _ in range(n):
        thetas = opt.ask(rng)
        returns = scale * _sphere(thetas)
        opt.tell(thetas, returns if transform is None else transform(returns))


@pytest.mark.parametrize("name", NAMES)
def test_protocol_and_bit_for_bit_resume_through_json(name):
    cls = OPTIMIZERS[name][0]
    straight = make_optimizer(name, {}, DIM, 1.0, 1.0)
    assert isinstance(straight, Optimizer)
    rng = np.random.default_rng(0)
    _steps(straight, rng, 12)

    first = make_optimizer(name, {}, DIM, 1.0, 1.0)
    rng = np.random.default_rng(0)
    _steps(first, rng, 6)
    resumed = cls.from_state_dict(_round_trip(first.state_dict()))
    rng2 = np.random.default_rng()
    rng2.bit_generator.state = _round_trip(rng.bit_generator.state)
    _steps(resumed, rng2, 6)
    np.testing.assert_array_equal(resumed.mean, straight.mean)
    np.testing.assert_array_equal(resumed.std, straight.std)
    assert resumed.mean.shape == (DIM,) and resumed.std.shape == (DIM,)


@pytest.mark.parametrize("name", NAMES)
def test_improves_the_sphere(name):
    opt = make_optimizer(name, {}, DIM, 2.0, 1.0)
    rng = np.random.default_rng(1)
    before = _sphere(opt.mean[None])[0]
    _steps(opt, rng, 200)
    assert _sphere(opt.mean[None])[0] > before


@pytest.mark.parametrize("name", NAMES)
def test_tell_rejects_what_was_not_asked(name):
    opt = make_optimizer(name, {}, DIM, 0.0, 1.0)
    with pytest.raises(ValueError, match="before ask"):
        opt.tell(np.zeros((4, DIM)), np.zeros(4))
    thetas = opt.ask(np.random.default_rng(2))
    n = thetas.shape[0]
    with pytest.raises(ValueError, match=rf"\({n}, {DIM}\)"):  # twice the batch: works for every batch size
        opt.tell(np.vstack([thetas, thetas]), np.zeros(2 * n))
    with pytest.raises(ValueError, match="differ"):
        opt.tell(thetas + 1.0, _sphere(thetas))
    with pytest.raises(ValueError, match=r"\(%d,\)" % n):
        opt.tell(thetas, np.zeros(n + 1))
    with pytest.raises(NonFiniteError, match="penalty"):
        opt.tell(thetas, np.full(n, np.nan))
    with pytest.raises(NonFiniteError, match="penalty"):  # a single NaN among finite returns
        opt.tell(thetas, np.r_[np.zeros(n - 1), np.nan])


@settings(max_examples=25, deadline=None)
@given(
    name=st.sampled_from(NAMES),
    log_scale=st.floats(-12, 12),
    kind=st.sampled_from(["random", "constant", "outlier"]),
    seed=st.integers(0, 2**16),
)
def test_no_nan_and_positive_std_for_any_return_scale(name, log_scale, kind, seed):
    opt = make_optimizer(name, {}, DIM, 1.0, 1.0)
    rng = np.random.default_rng(seed)
    for _ in range(8):
        thetas = opt.ask(rng)
        if kind == "random":
            returns = _sphere(thetas)
        elif kind == "constant":
            returns = np.full(thetas.shape[0], -3.0)
        else:
            returns = np.zeros(thetas.shape[0])
            returns[rng.integers(thetas.shape[0])] = 1.0
        opt.tell(thetas, 10.0**log_scale * returns)
        assert np.all(np.isfinite(opt.mean)) and np.all(np.isfinite(opt.std)) and np.all(opt.std > 0)
        if hasattr(opt, "cov"):
            np.linalg.cholesky(opt.cov)  # positive definite
