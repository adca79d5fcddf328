"""Shared by the compiled cart-pole tests (tests/test_cartpole_kernel.py, test_cartpole_step_kernel.py):
the numpy reference path with libm's elementary functions, the kernel's."""

import math

import numpy as np
import pytest

import policysearch.policies.controllers as controllers_module
import policysearch.tasks.cartpole as cartpole_module


class _LibmNumpy:
    """numpy, except that ``sin``, ``cos`` and ``tanh`` are libm's, the functions the kernel calls."""

    sin = staticmethod(np.vectorize(math.sin, otypes=[float]))
    cos = staticmethod(np.vectorize(math.cos, otypes=[float]))
    tanh = staticmethod(np.vectorize(math.tanh, otypes=[float]))

    def __getattr__(self, name):
        return getattr(np, name)


def use_libm_numpy(monkeypatch) -> None:
    """The numpy path (cart-pole physics and controllers) with libm's sin, cos and tanh; the
    ``libm_numpy`` fixture of conftest.py."""
    proxy = _LibmNumpy()
    monkeypatch.setattr(cartpole_module, "np", proxy)
    monkeypatch.setattr(controllers_module, "np", proxy)


def numpy_trig_is_libm() -> bool:
    x = np.random.default_rng(0).uniform(-3.0, 3.0, 20_000)
    return np.array_equal(np.sin(x), [math.sin(v) for v in x]) and np.array_equal(np.cos(x), [math.cos(v) for v in x])


plain_numpy_is_libm = pytest.mark.skipif(not numpy_trig_is_libm(),
                                         reason="numpy's sin/cos are not libm's on this machine (AVX-512?)")
