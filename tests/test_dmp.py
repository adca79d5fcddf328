import numpy as np
import pytest

from policysearch.primitives import DMP, fit_weights


def test_homework_basis_known_values():
    dmp = DMP()
    np.testing.assert_allclose(dmp.centers(), [1.0, 0.5134, 0.2636, 0.1353, 0.0695], atol=5e-5)
    c = dmp.centers()
    assert dmp.widths()[0] == pytest.approx(0.5 / (0.65 * (c[1] - c[0]) ** 2))
    assert dmp.widths()[-1] == dmp.widths()[-2]
    assert dmp.phase()[99] == pytest.approx((1 - 0.02 * 4 / 3) ** 99)
    assert dmp.phase()[99] == pytest.approx(0.069, abs=1e-3)
    assert dmp.alpha**2 - 4 * dmp.alpha * dmp.beta == 0.0  # critically damped


@pytest.mark.parametrize("formulation", ["homework", "ijspeert"])
def test_zero_weights_at_goal_stay_exactly(formulation):
    dmp = DMP(n_dof=3, formulation=formulation)
    y0 = np.array([0.3, -1.0, 2.0])
    traj = dmp.integrate(np.zeros((4, 3, 5)), y0, y0)
    assert traj.position.shape == (4, 100, 3)
    assert np.all(traj.position == y0) and np.all(traj.velocity == 0.0)


@pytest.mark.parametrize("formulation", ["homework", "ijspeert"])
def test_batch_equals_one_at_a_time(formulation):
    dmp = DMP(n_dof=2, formulation=formulation)
    w = np.random.default_rng(0).normal(0, 50, (5, 2, 5))
    batch = dmp.integrate(w, [0.0, 1.0], [1.0, -1.0]).position
    for i in range(5):
        np.testing.assert_array_equal(batch[i], dmp.integrate(w[i], [0.0, 1.0], [1.0, -1.0]).position[0])


def test_reaches_goal():
    dmp = DMP(n_dof=1, n_steps=400, formulation="ijspeert", tau=1.0)
    w = np.random.default_rng(1).normal(0, 30, (1, 5))
    traj = dmp.integrate(w, [0.0], [1.5])
    assert abs(traj.position[0, -1, 0] - 1.5) < 1e-3


def test_ijspeert_amplitude_scaling_preserves_shape():
    # with the (g - y0) factor, doubling the movement amplitude doubles the whole path
    dmp = DMP(n_dof=1, formulation="ijspeert")
    w = np.random.default_rng(2).normal(0, 100, (1, 1, 5))
    one = dmp.integrate(w, [0.0], [1.0]).position
    two = dmp.integrate(w, [0.0], [2.0]).position
    np.testing.assert_allclose(two, 2 * one, rtol=1e-12, atol=1e-14)


def test_ijspeert_temporal_scaling_keeps_the_path():
    # tau is duration-like: doubling tau and the horizon traces the same path at half the speed;
    # the Euler discretisation error shrinks linearly with dt
    w = np.random.default_rng(3).normal(0, 100, (1, 1, 8))

    def deviation(dt):
        n = round(1.0 / dt)
        fast = DMP(n_dof=1, n_basis=8, n_steps=n, dt=dt, tau=1.0, formulation="ijspeert")
        slow = DMP(n_dof=1, n_basis=8, n_steps=2 * n, dt=dt, tau=2.0, formulation="ijspeert")
        a = fast.integrate(w, [0.0], [1.0]).position[0, :, 0]
        b = slow.integrate(w, [0.0], [1.0]).position[0, ::2, 0]
        return np.max(np.abs(a - b))

    coarse, fine = deviation(4e-4), deviation(2e-4)
    assert fine < 1e-3
    assert fine / coarse == pytest.approx(0.5, abs=0.05)


@pytest.mark.parametrize("formulation", ["homework", "ijspeert"])
def test_imitation_recovers_generating_weights(formulation):
    dmp = DMP(n_dof=2, n_basis=6, formulation=formulation)
    w = np.random.default_rng(4).normal(0, 80, (2, 6))
    traj = dmp.integrate(w, [0.0, 0.5], [1.0, -0.5])
    fit = fit_weights(
        dmp, traj.position[0], traj.velocity[0], traj.acceleration[0], goal=[1.0, -0.5], regularization=1e-10
    )
    assert np.linalg.norm(fit - w) / np.linalg.norm(w) < 1e-6


def test_imitation_reproduces_a_smooth_demonstration():
    # minimum-jerk reach with a sine bump, positions only; fit 20 basis functions
    dmp = DMP(n_dof=1, n_basis=20, n_steps=200, dt=0.005, formulation="ijspeert")
    s = np.linspace(0.0, 1.0, dmp.n_steps)
    demo = (10 * s**3 - 15 * s**4 + 6 * s**5) + 0.2 * np.sin(np.pi * s) ** 2
    w = fit_weights(dmp, demo[:, None], regularization=1e-8)
    repro = dmp.integrate(w, [demo[0]], [demo[-1]]).position[0, :, 0]
    # stated error: below 2% of the movement amplitude everywhere
    assert np.max(np.abs(repro - demo)) < 0.02


def test_bad_inputs():
    dmp = DMP()
    with pytest.raises(ValueError, match=r"\(N, 2, 5\)"):
        dmp.integrate(np.zeros((3, 5)), [0, 0], [0, 0])
    with pytest.raises(ValueError, match="formulation"):
        DMP(formulation="rhythmic")
    with pytest.raises(ValueError, match="n_basis"):
        DMP(n_basis=1)
    with pytest.raises(ValueError, match="dt"):
        DMP(dt=0.0)
    with pytest.raises(ValueError, match="regularization"):
        fit_weights(dmp, np.zeros((100, 2)), regularization=-1.0)
    with pytest.raises(ValueError, match=r"\(100, 2\)"):
        fit_weights(dmp, np.zeros((50, 2)))


@pytest.mark.parametrize("formulation", ["homework", "ijspeert"])
def test_per_row_tau_equal_to_the_dmps_own_gives_the_same_trajectory(formulation):
    dmp = DMP(n_dof=2, n_basis=5, tau=1.3, formulation=formulation)
    w = np.random.default_rng(5).normal(0, 50, (3, 2, 5))
    own = dmp.integrate(w, [0.1, -0.2], [0.5, 0.4], start_velocity=[1.0, -1.0])
    per_row = dmp.integrate(w, [0.1, -0.2], [0.5, 0.4], start_velocity=[1.0, -1.0], tau=np.full(3, 1.3))
    np.testing.assert_allclose(per_row.position, own.position, rtol=0, atol=1e-12)


def test_a_per_row_speed_factor_replays_the_path_faster():
    # homework form: tau is a speed factor; tau = 2 over n steps traces tau = 1's path of 2n steps,
    # to the Euler error, which halves with dt
    w = np.random.default_rng(6).normal(0, 100, (1, 1, 6))

    def deviation(dt):
        n = round(1.0 / dt)
        dmp = DMP(n_dof=1, n_basis=6, n_steps=2 * n, dt=dt)
        slow = dmp.integrate(w, [0.0], [1.0], tau=np.array([1.0])).position[0, ::2, 0]
        fast = dmp.integrate(w, [0.0], [1.0], tau=np.array([2.0]), n_steps=n).position[0, :, 0]
        return np.max(np.abs(fast - slow))

    coarse, fine = deviation(4e-4), deviation(2e-4)
    assert fine < 1e-2
    assert fine / coarse == pytest.approx(0.5, abs=0.05)


def test_integrating_past_the_horizon_continues_the_movement_and_settles_at_the_goal():
    dmp = DMP(n_dof=1, n_basis=5)
    w = np.random.default_rng(7).normal(0, 100, (1, 1, 5))
    short = dmp.integrate(w, [0.0], [0.3], start_velocity=[2.0])
    long = dmp.integrate(w, [0.0], [0.3], start_velocity=[2.0], n_steps=400)
    np.testing.assert_array_equal(long.position[:, :100], short.position)
    assert abs(long.position[0, -1, 0] - 0.3) < 1e-3
    with pytest.raises(ValueError, match="tau must be 1 positive numbers"):
        dmp.integrate(w, [0.0], [0.3], tau=np.array([-1.0]))
