"""Rhythmic DMPs: exact period, amplitude and offset changes, imitation of periodic demonstrations,
the limit cycle; and discrete DMPs that start from any state (the sequenced hits of [TH] §3.2)."""

import numpy as np
import pytest

from policysearch.primitives import DMP, RhythmicDMP, fit_rhythmic_weights

RNG = np.random.default_rng(0)
DMP2 = RhythmicDMP(n_dof=2, n_basis=8, n_steps=1500, dt=0.002, tau=0.6 / (2 * np.pi))
WEIGHTS = RNG.normal(0, 200, size=(3, 2, 8))
GOAL = np.array([0.3, -1.2])


def test_zero_forcing_at_the_centre_stays_there_exactly():
    traj = DMP2.integrate(np.zeros((2, 8)), GOAL)
    assert np.array_equal(traj.position, np.broadcast_to(GOAL, traj.position.shape))


def test_a_period_change_rescales_time_exactly():
    base = DMP2.integrate(WEIGHTS, GOAL)
    slow = RhythmicDMP(n_dof=2, n_basis=8, n_steps=1500, dt=2 * DMP2.dt, tau=2 * DMP2.tau)  # twice the period
    doubled = slow.integrate(WEIGHTS, GOAL)
    np.testing.assert_array_equal(doubled.position, base.position)  # the same path, at half the speed
    np.testing.assert_array_equal(doubled.velocity, base.velocity / 2)
    # per-row tau: a batch with mixed periods equals the rows integrated one by one
    taus = DMP2.tau * np.array([1.0, 1.7, 0.6])
    mixed = DMP2.integrate(WEIGHTS, GOAL, tau=taus)
    for i, tau in enumerate(taus):
        np.testing.assert_allclose(mixed.position[i], DMP2.integrate(WEIGHTS[i], GOAL, tau=tau).position[0], rtol=0, atol=1e-12)
    assert abs(RhythmicDMP(tau=1.0).period - 2 * np.pi) < 1e-15


def test_amplitude_and_offset_changes_are_exact():
    base = DMP2.integrate(WEIGHTS, GOAL)
    tripled = DMP2.integrate(WEIGHTS, GOAL, amplitude=3.0)
    np.testing.assert_allclose(tripled.position - GOAL, 3.0 * (base.position - GOAL), rtol=1e-12, atol=1e-12)
    shift = np.array([0.5, -2.0])
    moved = DMP2.integrate(WEIGHTS, GOAL + shift)
    np.testing.assert_allclose(moved.position, base.position + shift, rtol=0, atol=1e-12)


def test_the_motion_settles_on_a_limit_cycle_of_the_period():
    traj = DMP2.integrate(WEIGHTS, GOAL)
    per = int(round(DMP2.period / DMP2.dt))  # 300 steps
    late = traj.position[:, -per:]
    earlier = traj.position[:, -2 * per : -per]
    assert np.max(np.abs(late - earlier)) < 1e-3 * np.max(np.abs(late - GOAL))
    assert np.max(np.abs(late - GOAL)) > 0.01  # it oscillates


def test_imitation_recovers_the_weights_that_generated_a_demonstration():
    dmp = RhythmicDMP(n_dof=2, n_basis=8, n_steps=600, dt=0.002, tau=DMP2.tau)
    traj = dmp.integrate(WEIGHTS[0], GOAL, amplitude=1.5, phase0=0.4)
    fitted = fit_rhythmic_weights(dmp, traj.position[0], traj.velocity[0], traj.acceleration[0], GOAL,
                                  amplitude=1.5, phase0=0.4, regularization=1e-10)
    np.testing.assert_allclose(fitted, WEIGHTS[0], rtol=1e-6)


def test_imitation_reproduces_a_periodic_demonstration():
    dmp = RhythmicDMP(n_dof=1, n_basis=12, n_steps=1000, dt=0.002, tau=0.5 / (2 * np.pi))
    t = np.arange(dmp.n_steps) * dmp.dt
    omega = 2 * np.pi / dmp.period  # the demonstration has the DMP's period
    centre, a = 0.1, 0.05
    demo = centre + a * (np.sin(omega * t) + 0.3 * np.sin(2 * omega * t + 1.0))
    vel = a * omega * (np.cos(omega * t) + 0.6 * np.cos(2 * omega * t + 1.0))
    acc = -a * omega**2 * (np.sin(omega * t) + 1.2 * np.sin(2 * omega * t + 1.0))
    weights = fit_rhythmic_weights(dmp, demo, vel, acc, [centre], regularization=1e-8)
    traj = dmp.integrate(weights, [centre], start=[demo[0]], start_velocity=[vel[0]])
    error = np.max(np.abs(traj.position[0, :, 0] - demo))
    assert error < 0.02 * a  # within 2% of the amplitude over two periods


def test_bad_input_names_the_expected_form():
    with pytest.raises(ValueError, match=r"weights must have shape \(N, 2, 8\)"):
        DMP2.integrate(np.zeros((2, 5)), GOAL)
    with pytest.raises(ValueError, match="tau must be a positive number or 3 positive numbers"):
        DMP2.integrate(WEIGHTS, GOAL, tau=[1.0, -1.0, 1.0])
    with pytest.raises(ValueError, match="RhythmicDMP n_basis must be a positive integer"):
        RhythmicDMP(n_basis=0)
    with pytest.raises(ValueError, match=r"demonstration position must have shape \(1500, 2\)"):
        fit_rhythmic_weights(DMP2, np.zeros((10, 2)), np.zeros((10, 2)), np.zeros((10, 2)), GOAL)


@pytest.mark.parametrize("formulation", ["homework", "ijspeert"])
def test_a_discrete_dmp_continues_exactly_from_any_state(formulation):
    """Sequencing one hit after another: a DMP started from the state another one reached."""
    dmp = DMP(n_dof=2, n_basis=5, n_steps=200, dt=0.005, formulation=formulation)
    start, goal = np.array([0.2, -0.4]), np.array([1.0, 0.5])
    first = dmp.integrate(np.zeros((2, 5)), start, goal)
    k = 60
    rest = DMP(n_dof=2, n_basis=5, n_steps=200 - k, dt=0.005, formulation=formulation)
    second = rest.integrate(np.zeros((2, 5)), first.position[0, k], goal, start_velocity=first.velocity[0, k])
    np.testing.assert_array_equal(second.position[0], first.position[0, k:])  # the spring is time-invariant
    # and from a moving start the unforced system is the critically damped spring, to the Euler step's accuracy
    y0, v0 = np.array([0.0, 1.0]), np.array([3.0, -2.0])
    moving = dmp.integrate(np.zeros((2, 5)), y0, goal, start_velocity=v0).position[0]
    t = np.arange(dmp.n_steps)[:, None] * dmp.dt
    omega = np.sqrt(dmp.alpha * dmp.beta) * (dmp.tau if formulation == "homework" else 1 / dmp.tau)
    exact = goal + (y0 - goal + (v0 + omega * (y0 - goal)) * t) * np.exp(-omega * t)
    assert np.max(np.abs(moving - exact)) < 0.05 * np.max(np.abs(y0 - goal))
