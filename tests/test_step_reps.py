"""Step-based (infinite-horizon) REPS: the dual, the transitions, the linear-Gaussian fit, the learner.

Known answers come from ``tests/data/step_reps_reference.json`` (an independent implementation),
from a discrete MDP whose optimal stationary policy and differential values are known in closed
form, and from scalar linear-quadratic systems whose LQR gain follows from the Riccati equation.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from policysearch.errors import NonFiniteError
from policysearch.policies.controllers import LinearController, MLPController
from policysearch.policies.explorers import CorrelatedActionNoise, GaussianActionNoise
from policysearch.search.step_reps import (
    StepREPS,
    StepREPSConfig,
    Transitions,
    bellman_features,
    step_reps_dual,
    value_features,
    weighted_linear_gaussian,
)
from policysearch.tasks.base import Episodes

REFERENCE = json.loads((Path(__file__).resolve().parent / "data" / "step_reps_reference.json").read_text())
CASES = REFERENCE["cases"]


def _case_arrays(case):
    s, s_next = np.array(case["states"]), np.array(case["next_states"])
    return s, np.array(case["actions"]), np.array(case["rewards"]), s_next


def _dual(eta, v, phi, phi_next, rewards, epsilon):
    """``g(eta, v)`` of the module docstring, written out independently (l2 = 0)."""
    delta = rewards + (phi_next - phi) @ v
    top = delta.max()
    return eta * epsilon + top + eta * np.log(np.mean(np.exp((delta - top) / eta)))


# ---- 1. known answers of an independent implementation ------------------------------------------
@pytest.mark.parametrize("index", range(len(CASES)))
def test_dual_and_policy_fit_match_the_reference(index):
    case = CASES[index]
    s, actions, rewards, s_next = _case_arrays(case)
    phi, phi_next = value_features(s, "squares"), value_features(s_next, "squares")
    np.testing.assert_array_equal(phi, np.hstack([s, s**2]))
    eps = case["epsilon"]
    sol = step_reps_dual(phi, phi_next, rewards, eps, l2=0.0)
    np.testing.assert_allclose(sol.eta, case["eta"], rtol=1e-6)
    np.testing.assert_allclose(sol.v, case["v"], rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(sol.dual, case["dual"], rtol=1e-6)
    np.testing.assert_allclose(sol.weights, case["weights"], rtol=1e-6, atol=1e-8)
    assert abs(sol.kl - eps) <= 1e-6
    assert abs(sol.weights.sum() - 1.0) < 1e-12 and np.all(sol.weights > 0)

    coef, cov = weighted_linear_gaussian(np.hstack([s, np.ones((len(s), 1))]), actions, sol.weights, ridge=0.0)
    policy = case["policy"]
    np.testing.assert_allclose(coef[:-1].T, policy["K"], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(coef[-1], policy["k"], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(cov, policy["covariance"], rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("index", range(len(CASES)))
def test_the_solution_is_the_minimum_of_the_dual(index):
    case = CASES[index]
    s, _, rewards, s_next = _case_arrays(case)
    phi, phi_next = value_features(s, "squares"), value_features(s_next, "squares")
    eps = case["epsilon"]
    sol = step_reps_dual(phi, phi_next, rewards, eps, l2=0.0)
    g = lambda x: _dual(x[0], x[1:], phi, phi_next, rewards, eps)  # noqa: E731
    x = np.concatenate([[sol.eta], sol.v])
    np.testing.assert_allclose(g(x), sol.dual, rtol=1e-12)

    # finite-difference gradient ~ 0, as the reference's analytic gradient at its optimum
    h = 1e-6 * np.maximum(1.0, np.abs(x))
    fd = np.array([(g(x + h[k] * np.eye(x.size)[k]) - g(x - h[k] * np.eye(x.size)[k])) / (2 * h[k])
                   for k in range(x.size)])
    reference = np.concatenate([[case["gradient_at_optimum"]["eta"]], case["gradient_at_optimum"]["v"]])
    np.testing.assert_allclose(fd, reference, atol=1e-6)
    # the analytic gradient with the solution's weights: dg/deta = eps - KL, dg/dv = E_w[phi' - phi]
    np.testing.assert_allclose(sol.weights @ (phi_next - phi), 0.0, atol=1e-6)
    assert abs(eps - sol.kl) < 1e-6
    # a minimum: every perturbation of eta or of v increases g
    rng = np.random.default_rng(index)
    for step in (1e-2, 1e-3):
        for k in range(x.size):
            for sign in (-1.0, 1.0):
                assert g(x + sign * step * np.abs(x[k]) * np.eye(x.size)[k]) > sol.dual
        for _ in range(10):
            direction = rng.standard_normal(x.size)
            assert g(x + step * direction / np.linalg.norm(direction)) > sol.dual


def test_value_features_layout():
    obs = np.array([[1.0, 2.0, 3.0], [-1.0, 0.5, 2.0]])
    np.testing.assert_array_equal(value_features(obs, "linear"), obs)
    np.testing.assert_array_equal(value_features(obs, "squares"), np.hstack([obs, obs**2]))
    quad = value_features(obs, "quadratic")
    assert quad.shape == (2, 3 + 6)  # O + O (O + 1) / 2
    np.testing.assert_array_equal(quad[0], [1, 2, 3, 1, 2, 3, 4, 6, 9])
    with pytest.raises(ValueError, match="value_features"):
        value_features(obs, "cubic")


# ---- 2. a discrete MDP whose optimal stationary policy is known --------------------------------
# Three states on a ring, two deterministic actions: "stay" (s -> s) and "move" (s -> s + 1 mod 3).
#   r(s, stay) = 0.5, 0.8, 0.2      r(s, move) = 0, 0, 3
# A greedy one-step policy stays in states 0 and 1 (0.5 > 0, 0.8 > 0) and moves in state 2: it is
# trapped in the self-loop of state 0 or 1, average reward 0.5 or 0.8. The gain-optimal stationary
# policy moves everywhere: the cycle earns (0 + 0 + 3) / 3 = 1 per step from every state, more
# than any self-loop, and a policy that stays anywhere is trapped there. Its differential values
# satisfy h(s) + 1 = r(s, move) + h(s + 1): h(1) - h(0) = 1, h(2) - h(1) = 1.
# REPS on one-hot features: stationarity forces q(0, move) = q(1, move) = q(2, move) (each state's
# inflow = outflow), so each move's Bellman error r + v(s') - v(s) equals the cycle mean 1 and v is
# the differential value function; a stay's Bellman error is r(s, stay) (v cancels). The weights
# therefore prefer "move" in every state by the factor exp((1 - r(s, stay)) / eta).
R_STAY, R_MOVE = np.array([0.5, 0.8, 0.2]), np.array([0.0, 0.0, 3.0])


def _ring_transitions(copies, seed):
    states, actions = np.tile(np.repeat(np.arange(3), 2), copies), np.tile([0, 1], 3 * copies)
    order = np.random.default_rng(seed).permutation(states.size)
    states, actions = states[order], actions[order]
    next_states = np.where(actions == 1, (states + 1) % 3, states)
    rewards = np.where(actions == 1, R_MOVE[states], R_STAY[states])
    return states, actions, next_states, rewards


def _average_reward(policy, start, steps=3000):
    s, total = start, 0.0
    for _ in range(steps):
        a = policy[s]
        total += R_MOVE[s] if a == 1 else R_STAY[s]
        s = (s + 1) % 3 if a == 1 else s
    return total / steps


def test_ring_mdp_is_as_described():
    greedy = (R_MOVE > R_STAY).astype(int)
    np.testing.assert_array_equal(greedy, [0, 0, 1])
    gains = {p: min(_average_reward(p, s) for s in range(3)) for p in np.ndindex(2, 2, 2)}
    best = max(gains, key=gains.get)
    assert best == (1, 1, 1) and abs(gains[best] - 1.0) < 1e-3
    assert all(g < 0.9 for p, g in gains.items() if p != best)  # unique
    assert gains[tuple(greedy)] < 0.6


@pytest.mark.parametrize("copies, seed", [(1, 0), (3, 1), (8, 2)])
def test_ring_mdp_weights_pick_the_optimal_not_the_greedy_action(copies, seed):
    states, actions, next_states, rewards = _ring_transitions(copies, seed)
    onehot = np.eye(3)
    for eps in (0.3, 5.0):
        sol = step_reps_dual(onehot[states], onehot[next_states], rewards, eps, l2=0.0)
        q = np.zeros((3, 2))
        np.add.at(q, (states, actions), sol.weights)
        assert np.all(q[:, 1] > q[:, 0]), (eps, q)  # move beats stay in every state, greedy stays in 0 and 1
        if eps == 0.3:  # active bound: the closed form above
            assert abs(sol.kl - eps) < 1e-6
            np.testing.assert_allclose(q[:, 1] / q[:, 0], np.exp((1.0 - R_STAY) / sol.eta), rtol=1e-5)
            np.testing.assert_allclose([sol.v[1] - sol.v[0], sol.v[2] - sol.v[1]], [1.0, 1.0], atol=1e-6)
        else:  # KL <= log 2 for every stationary reweighting of these samples: the bound is inactive
            assert sol.eta == 1e-8
            np.testing.assert_allclose(sol.kl, np.log(2), rtol=1e-6)
            np.testing.assert_allclose(q[:, 1], 1 / 3, atol=1e-3)  # all mass on the optimal cycle


# ---- 3. a scalar linear-quadratic system ---------------------------------------------------------
LQ_A, LQ_B, LQ_Q, LQ_R = 0.9, 0.5, 1.0, 0.1


class ScalarLQ:
    """``x' = a x + b u + noise w``, ``w ~ N(0, 1)``, reward ``-scale (q x^2 + r u^2)``, ``x_0 ~ N(0, 1)``."""

    observation_dim, action_dim = 1, 1

    def __init__(self, steps=30, noise=0.02, scale=1.0):
        self.steps, self.noise, self.scale = steps, noise, scale
        self.controller = LinearController(1, 1, bias=True)

    def run(self, policy, n, rng):
        T = self.steps
        x = rng.standard_normal(n)
        obs, actions, rewards = np.zeros((n, T, 1)), np.zeros((n, T, 1)), np.zeros((n, T))
        for t in range(T):
            u = policy(x[:, None], t)
            obs[:, t, 0], actions[:, t] = x, u
            rewards[:, t] = -self.scale * (LQ_Q * x**2 + LQ_R * u[:, 0] ** 2)
            x = LQ_A * x + LQ_B * u[:, 0] + self.noise * rng.standard_normal(n)
        alive, survived = np.ones((n, T), bool), np.ones(n, bool)
        return Episodes(obs, actions, rewards, alive, ~survived, survived, rewards.sum(1),
                        {"final_observations": x[:, None]})


def lqr_gain(gamma):
    """``K`` of ``u = -K x`` for the discounted scalar LQR, by iterating the Riccati equation."""
    p = LQ_Q
    for _ in range(5000):
        p = LQ_Q + gamma * LQ_A**2 * p - (gamma * LQ_A * LQ_B * p) ** 2 / (LQ_R + gamma * LQ_B**2 * p)
    return gamma * LQ_A * LQ_B * p / (LQ_R + gamma * LQ_B**2 * p)


def _train(task, iterations, seed=0, n_episodes=50, **options):
    rng = np.random.default_rng(seed)
    learner = StepREPS(task.controller, np.zeros(2), CorrelatedActionNoise(1, std=1.0), n_episodes=n_episodes,
                       **options)
    returns = []
    for _ in range(iterations):
        episodes = task.run(learner.ask(rng), n_episodes, rng)
        learner.tell(episodes)
        returns.append(episodes.returns.mean())
    return learner, np.array(returns)


def test_lq_gain_approaches_the_lqr_gain_with_process_noise():
    # The reset mixing with p = 1/T makes the target the discounted LQR with gamma = 1 - 1/T
    # (K = 1.3505; the average-cost gain 1.3624 is 0.9 % away). With process noise the sample
    # Bellman error exp((r + v(x') - v(x)) / eta) also rewards lucky noise draws, which pulls the
    # gain below K_lqr (seeds 0..9: -5 % .. -12 % at noise 0.02, -1 % .. -7 % at 0.01): 20 %.
    task = ScalarLQ(steps=30, noise=0.02)
    learner, returns = _train(task, 20, seed=0, epsilon=0.5, value_features="quadratic")
    k_lqr = lqr_gain(1 - 1 / task.steps)
    gain, bias = learner.mean
    assert abs(-gain / k_lqr - 1) < 0.2, (gain, k_lqr)
    assert abs(bias) < 0.05
    assert returns[-3:].mean() > returns[0] + 20  # about -40 at theta = 0, about -2 at the end
    assert 0 < learner.std[0] < 0.1  # the exploration shrank from 1


@pytest.mark.parametrize("discount", [1.0, 0.9])
def test_lq_without_noise_converges_to_the_discounted_lqr_gain(discount):
    # deterministic dynamics: the quadratic value features are exact and the sample Bellman error
    # is the expected one, so REPS converges to the LQR gain of gamma = (1 - 1/T) * discount (the
    # restart mixture of bellman_features); seeds 0..9 within 4.2e-4 after 10 iterations, and at
    # least 8.4e-3 away from the gain of gamma = discount
    task = ScalarLQ(steps=30, noise=0.0)
    learner, returns = _train(task, 10, seed=1, epsilon=0.5, value_features="squares", discount=discount)
    gain = -learner.mean[0]
    assert abs(gain / lqr_gain((1 - 1 / task.steps) * discount) - 1) < 2e-3
    assert abs(gain / lqr_gain(discount) - 1) > 5e-3  # the restarts are a discount
    assert returns[-1] > returns[0]


# ---- 4. the KL bound holds whenever it is active ------------------------------------------------
def _cycle(rng, m, f):
    """Standardised features of a closed AR(1) trajectory (s'_i = s_{i+1}, s'_{M-1} = s_0): uniform
    weights are stationary, so the stationarity constraint is feasible."""
    x = np.zeros((m, f))
    x[0] = rng.standard_normal(f)
    for i in range(1, m):
        x[i] = 0.7 * x[i - 1] + rng.standard_normal(f)
    both = np.vstack([x, np.roll(x, -1, axis=0)])
    mean, std = both.mean(0), both.std(0)
    rewards = rng.standard_normal(m)
    return (x - mean) / std, (np.roll(x, -1, axis=0) - mean) / std, (rewards - rewards.mean()) / rewards.std()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kl_meets_epsilon_whenever_the_bound_is_active(seed):
    # M >= 5 F: with M = 20, F = 10 the solver can hang (see test_dual_does_not_hang below)
    rng = np.random.default_rng(seed)
    active = 0
    for m in (20, 50, 200, 500):
        for f in (1, 3, 10):
            if m < 5 * f:
                continue
            phi, phi_next, rewards = _cycle(rng, m, f)
            for eps in (0.01, 0.1, 0.5, 1.0, 2.0):
                sol = step_reps_dual(phi, phi_next, rewards, eps, l2=1e-6, eta_min=1e-8)
                assert np.all(np.isfinite(sol.weights)) and abs(sol.weights.sum() - 1) < 1e-12
                if sol.eta == 1e-8:  # inactive: even the sharpest stationary weights stay inside the bound
                    assert sol.kl <= eps
                else:
                    active += 1
                    assert abs(sol.kl - eps) <= 0.05 * eps, (m, f, eps, sol.kl)
    assert active >= 45  # of 55 (eps = 2 with M = 20 can be inactive)


# ---- 5. no NaN, and no dependence on the reward scale ------------------------------------------
def test_learner_is_invariant_to_the_reward_scale():
    results = []
    for k in range(-6, 7):
        learner, _ = _train(ScalarLQ(noise=0.02, scale=10.0**k), 2, seed=3, n_episodes=30, epsilon=0.5)
        assert np.all(np.isfinite(learner.mean)) and np.all(np.isfinite(learner.explorer.covariance))
        assert np.all(np.isfinite(learner.last_weights)) and abs(learner.last_weights.sum() - 1) < 1e-12
        results.append((learner.mean, learner.explorer.covariance, learner.last_kl))
    params, cov, kl = results[6]  # scale 1
    assert not np.allclose(params, 0.0)
    for p, c, d in results:
        # standardised rewards agree to ~1e-16 and the dual is solved to ~1e-8 in v: measured
        # differences <= 7e-9 (seeds 0..5); atol for the bias parameter, which is about 0.01
        np.testing.assert_allclose(p, params, rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(c, cov, rtol=1e-6)
        np.testing.assert_allclose(d, kl, rtol=1e-6)


def test_raw_dual_is_homogeneous_in_the_rewards():
    # g(c eta, c v; c r) = c g(eta, v; r) with l2 = 0: eta and v scale with the rewards, the weights
    # do not change. Measured: weights within 2e-6 relative for 1e-5 .. 1e4, 3e-5 at 1e-6 (eta =
    # 3.8e-7 there, 40 eta_min). 1e5 and more: see test_dual_does_not_hang.
    s, _, rewards, s_next = _case_arrays(CASES[0])
    phi, phi_next = value_features(s, "squares"), value_features(s_next, "squares")
    base = step_reps_dual(phi, phi_next, rewards, 0.5)
    for k in range(-6, 5):
        c = 10.0**k
        sol = step_reps_dual(phi, phi_next, c * rewards, 0.5)
        assert np.all(np.isfinite(sol.weights)) and abs(sol.weights.sum() - 1) < 1e-12
        np.testing.assert_allclose(sol.weights, base.weights, rtol=2e-4)
        np.testing.assert_allclose(sol.eta, c * base.eta, rtol=5e-6)
        np.testing.assert_allclose(sol.v, c * base.v, rtol=2e-4)


def _runaway_cases():
    s, _, rewards, s_next = _case_arrays(CASES[0])
    big = (value_features(s, "squares"), value_features(s_next, "squares"), 1e5 * rewards, 0.5)
    return [pytest.param(*big, id="rewards-1e5"),
            pytest.param(*_cycle(np.random.default_rng(6), 20, 10), 2.0, id="M20-F10-eps2")]


@pytest.mark.parametrize("phi, phi_next, rewards, eps", _runaway_cases())
def test_a_runaway_dual_optimiser_still_gives_weights_that_meet_the_bound(phi, phi_next, rewards, eps):
    # un-standardised rewards of scale 1e5 / a nearly infeasible stationarity constraint (M = 20
    # samples, F = 10 features): L-BFGS-B steps log(eta) past 700 here; the solver must recover (it
    # once looped for ever) and warn of nothing (pytest turns RuntimeWarnings into errors)
    sol = step_reps_dual(phi, phi_next, rewards, eps, l2=1e-6)
    assert np.isfinite(sol.eta) and np.all(np.isfinite(sol.weights)) and abs(sol.weights.sum() - 1) < 1e-9
    assert sol.kl <= eps * 1.05 and (sol.eta == 1e-8 or abs(sol.kl - eps) <= 0.05 * eps)


# ---- 6. episodes -> transitions -> Bellman features ----------------------------------------------
def _hand_made_episodes(final=True):
    nan = np.nan
    obs = np.array([[1.0, 2.0, nan, nan], [10.0, 11.0, 12.0, 13.0], [20.0, 21.0, 22.0, 23.0]])[..., None]
    actions = np.array([[0.1, 0.2, nan, nan], [1.1, 1.2, 1.3, 1.4], [2.1, 2.2, 2.3, 2.4]])[..., None]
    rewards = np.array([[-1.0, -2.0, 0.0, 0.0], [-3.0, -4.0, -5.0, -6.0], [-7.0, -8.0, -9.0, -10.0]])
    alive = np.array([[True, True, False, False], [True] * 4, [True] * 4])
    terminated, truncated = np.array([True, False, False]), np.array([False, True, True])
    # episode 0 failed (its final observation, finite here, must be ignored); episode 1 survived and
    # reports the state after its last step; episode 2 survived without reporting it (NaN)
    info = {"final_observations": np.array([[3.0], [14.0], [nan]])} if final else {}
    return Episodes(obs, actions, rewards, alive, terminated, truncated, np.nansum(rewards, 1), info)


def test_transitions_from_episodes():
    tr = Transitions.from_episodes(_hand_made_episodes())
    np.testing.assert_array_equal(tr.observations[:, 0], [1, 2, 10, 11, 12, 13, 20, 21, 22, 23])
    np.testing.assert_array_equal(tr.actions[:, 0], [0.1, 0.2, 1.1, 1.2, 1.3, 1.4, 2.1, 2.2, 2.3, 2.4])
    np.testing.assert_array_equal(tr.rewards, [-1, -2, -3, -4, -5, -6, -7, -8, -9, -10])
    np.testing.assert_array_equal(tr.next_observations[:, 0], [2, 0, 11, 12, 13, 14, 21, 22, 23, 0])
    np.testing.assert_array_equal(tr.ends, [False, True, False, False, False, False, False, False, False, True])
    np.testing.assert_array_equal(tr.start_observations[:, 0], [1, 10, 20])
    assert tr.ends.dtype == bool

    without = Transitions.from_episodes(_hand_made_episodes(final=False))  # no key: every last step ends
    np.testing.assert_array_equal(without.next_observations[:, 0], [2, 0, 11, 12, 13, 0, 21, 22, 23, 0])
    np.testing.assert_array_equal(without.ends, [False, True] + [False] * 3 + [True] + [False] * 3 + [True])

    pooled = Transitions.pooled([tr, without])
    assert pooled.observations.shape == (20, 1) and pooled.start_observations.shape == (6, 1)
    again = Transitions.from_dict(json.loads(json.dumps({k: v.tolist() for k, v in tr.as_dict().items()})))
    for field in ("observations", "actions", "rewards", "next_observations", "ends", "start_observations"):
        np.testing.assert_array_equal(getattr(again, field), getattr(tr, field))

    bad = _hand_made_episodes()
    bad.info["final_observations"] = np.zeros((2, 1))
    with pytest.raises(ValueError, match=r"final_observations'\] must have shape \(3, 1\)"):
        Transitions.from_episodes(bad)


def test_bellman_features_mix_in_the_start_distribution():
    tr = Transitions.from_episodes(_hand_made_episodes())
    p, gamma = 0.25, 0.8
    phi, phi_next = bellman_features(tr, "squares", p, gamma)
    start = np.array([np.mean([1, 10, 20]), np.mean([1, 100, 400])])
    s, s_next = tr.observations[:, 0], tr.next_observations[:, 0]
    np.testing.assert_array_equal(phi, np.stack([s, s**2], 1))
    stay = (1 - p) * gamma
    expected = stay * np.stack([s_next, s_next**2], 1) + (1 - stay) * start
    expected[tr.ends] = start
    np.testing.assert_allclose(phi_next, expected, rtol=1e-14)
    np.testing.assert_allclose(phi_next[5], [0.6 * 14 + 0.4 * start[0], 0.6 * 196 + 0.4 * start[1]], rtol=1e-14)
    np.testing.assert_allclose(phi_next[[1, 9]], [start, start], rtol=1e-14)
    _, plain = bellman_features(tr, "squares", 0.0, 1.0)  # no restart: the next state itself
    np.testing.assert_array_equal(plain[~tr.ends], np.stack([s_next, s_next**2], 1)[~tr.ends])


# ---- 7. the correlated action noise ------------------------------------------------------------
SIGMA = np.array([[1.0, 0.6, -0.3], [0.6, 2.0, 0.4], [-0.3, 0.4, 0.5]])


def test_correlated_noise_has_the_set_covariance():
    noise = CorrelatedActionNoise(3, covariance=SIGMA)
    rng = np.random.default_rng(0)
    means = rng.standard_normal((200_000, 3))
    draws = noise.perturb(rng, means, None, 0) - means
    np.testing.assert_allclose(draws.mean(0), 0.0, atol=0.01)
    np.testing.assert_allclose(np.cov(draws.T), SIGMA, atol=0.03 * np.max(np.diag(SIGMA)))
    np.testing.assert_allclose(noise.std, np.sqrt(np.diag(SIGMA)))
    diagonal = CorrelatedActionNoise(2, std=[0.5, 2.0])
    np.testing.assert_array_equal(diagonal.covariance, np.diag([0.25, 4.0]))


def test_correlated_noise_score_is_the_gaussian_log_density_derivative():
    noise = CorrelatedActionNoise(3, covariance=SIGMA)
    rng = np.random.default_rng(1)
    means, actions = rng.standard_normal((2, 4, 3)), rng.standard_normal((2, 4, 3))
    alive = np.array([[True, True, True, False], [True, False, False, False]])
    score, empty = noise.score(None, actions, means, alive)
    assert score.shape == (2, 4, 3) and empty.shape == (2, 0)
    precision = np.linalg.inv(SIGMA)

    def log_density(a, f):
        d = a - f
        return -0.5 * d @ precision @ d - 0.5 * np.log(np.linalg.det(2 * np.pi * SIGMA))

    h = 1e-6
    for n, t in zip(*np.nonzero(alive)):
        fd = [(log_density(actions[n, t], means[n, t] + h * e) - log_density(actions[n, t], means[n, t] - h * e))
              / (2 * h) for e in np.eye(3)]
        np.testing.assert_allclose(score[n, t], fd, rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(score[n, t], precision @ (actions[n, t] - means[n, t]), rtol=1e-10)
    np.testing.assert_array_equal(score[~alive], 0.0)
    weighted, _ = noise.score(None, actions, means, alive, weights=np.full((2, 4), 0.5))
    np.testing.assert_allclose(weighted, 0.5 * score, rtol=1e-12)


def test_set_covariance_rejects_bad_matrices():
    noise = CorrelatedActionNoise(2)
    for bad in ([[1.0, 2.0], [2.0, 1.0]], [[1.0, 0.0], [0.0, 0.0]], -np.eye(2)):
        with pytest.raises(ValueError, match="positive definite"):
            noise.set_covariance(bad)
    for bad in (np.eye(3), np.ones(2), [[1.0, np.nan], [np.nan, 1.0]]):
        with pytest.raises(ValueError, match=r"finite \(2, 2\) matrix"):
            noise.set_covariance(bad)
    np.testing.assert_array_equal(noise.covariance, np.diag(noise.std**2))  # unchanged by the failures
    noise.set_covariance([[2.0, 0.5], [0.5, 1.0]])
    np.testing.assert_array_equal(noise.covariance, [[2.0, 0.5], [0.5, 1.0]])
    with pytest.raises(ValueError, match="no gradient parameters"):
        noise.set_params(np.ones(1))


# ---- 8. resuming from a state dict is bit-for-bit ----------------------------------------------
def _copy_rng(rng):
    other = np.random.Generator(type(rng.bit_generator)())
    other.bit_generator.state = rng.bit_generator.state
    return other


def _to_plain(x):
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(type(x))


def test_state_dict_round_trip_resumes_bit_for_bit():
    task = ScalarLQ(steps=20, noise=0.05)
    rng = np.random.default_rng(7)
    learner = StepREPS(task.controller, np.zeros(2), CorrelatedActionNoise(1, std=1.0), n_episodes=20,
                       reuse_iterations=2, epsilon=0.5)
    for _ in range(3):
        learner.tell(task.run(learner.ask(rng), 20, rng))
    state = json.loads(json.dumps(learner.state_dict(), default=_to_plain))
    assert len(state["history"]) == 2 and state["iteration"] == 3
    resumed = StepREPS.from_state_dict(state, task.controller)
    np.testing.assert_array_equal(resumed.mean, learner.mean)
    np.testing.assert_array_equal(resumed.explorer.covariance, learner.explorer.covariance)
    other_rng = _copy_rng(rng)
    for _ in range(2):
        learner.tell(task.run(learner.ask(rng), 20, rng))
        resumed.tell(task.run(resumed.ask(other_rng), 20, other_rng))
        np.testing.assert_array_equal(resumed.mean, learner.mean)
        np.testing.assert_array_equal(resumed.explorer.covariance, learner.explorer.covariance)
        assert resumed.last_eta == learner.last_eta and resumed.iteration == learner.iteration
    assert resumed.iteration == 5
    assert not np.array_equal(learner.mean, np.asarray(state["params"]))  # it kept learning


def test_tell_pools_the_last_batches_and_warm_starts():
    task = ScalarLQ(steps=10)
    rng = np.random.default_rng(2)
    learner = StepREPS(task.controller, np.zeros(2), GaussianActionNoise(1, 0.7), n_episodes=8, reuse_iterations=2)
    assert isinstance(learner.explorer, CorrelatedActionNoise)
    np.testing.assert_allclose(learner.std, [0.7])
    sizes = []
    for _ in range(4):
        learner.tell(task.run(learner.ask(rng), 8, rng))
        sizes.append(learner.last_weights.size)
    assert sizes == [80, 160, 240, 240]  # the current batch and the last reuse_iterations ones


# ---- 9. bad input fails clearly ------------------------------------------------------------------
def test_bad_learner_inputs_name_the_field():
    explorer = CorrelatedActionNoise(1)
    with pytest.raises(ValueError, match="controller must be a LinearController"):
        StepREPS(MLPController(1, 2, 1), np.zeros(7), explorer)
    with pytest.raises(ValueError, match="initial_params must be 2 finite numbers"):
        StepREPS(LinearController(1, 1, bias=True), np.zeros(3), explorer)
    with pytest.raises(ValueError, match="initial_params"):
        StepREPS(LinearController(1, 1, bias=True), [0.0, np.nan], explorer)
    with pytest.raises(ValueError, match="explorer has 2 actions"):
        StepREPS(LinearController(1, 1, bias=True), np.zeros(2), CorrelatedActionNoise(2))


@pytest.mark.parametrize(
    "options, message",
    [
        ({"epsilon": 0.0}, "epsilon must be a finite number > 0"),
        ({"epsilon": -1.0}, "epsilon"),
        ({"discount": 0.0}, r"discount must be in \(0, 1\]"),
        ({"discount": 1.5}, "discount must be a number in"),
        ({"reset_probability": 2.0}, "reset_probability"),
        ({"value_features": "cubic"}, "value_features must be one of 'linear', 'squares', 'quadratic'"),
        ({"n_episodes": 1}, "n_episodes"),
        ({"reuse_iterations": -1}, "reuse_iterations"),
        ({"standardize": 1}, "standardize"),
        ({"l2": -1.0}, "l2"),
        ({"eta_min": 0.0}, "eta_min"),
    ],
)
def test_bad_config_values_name_the_field(options, message):
    with pytest.raises(ValueError, match=message):
        StepREPSConfig(**options)
    with pytest.raises(ValueError, match=message):
        StepREPS(LinearController(1, 1, bias=True), np.zeros(2), CorrelatedActionNoise(1), **options)


def test_bad_dual_inputs():
    phi = np.zeros((4, 2))
    with pytest.raises(ValueError, match=r"must be \(M, F\)"):
        step_reps_dual(phi, np.zeros((4, 3)), np.zeros(4), 0.1)
    with pytest.raises(ValueError, match="epsilon"):
        step_reps_dual(phi, phi, np.zeros(4), 0.0)
    with pytest.raises(NonFiniteError):
        step_reps_dual(phi, phi, np.array([0.0, np.inf, 0.0, 0.0]), 0.1)


def test_a_failed_warm_start_falls_back_to_a_cold_one():
    # through the learner: with discount 0.6 the 13th warm-started dual once ran log(eta) off to
    # 1e3 and hung; every iteration must now meet the bound
    task = ScalarLQ(steps=30, noise=0.0)
    learner = StepREPS(task.controller, np.zeros(task.controller.n_params), CorrelatedActionNoise(1, std=1.0),
                       epsilon=0.5, n_episodes=50, discount=0.6)
    rng = np.random.default_rng(0)
    for _ in range(16):
        learner.tell(task.run(learner.ask(rng), 50, rng))
        assert abs(learner.last_kl - 0.5) < 1e-6
