"""The exact scores of the explorers that share one draw across steps (``score="exact"``): SDE's
Theta_hat drawn once per episode, held noise's eps held over a segment."""

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from test_step_based import (
    SIGMA,
    TARGET,
    THETA,
    Bandit,
    _episodes,
    _explorative_episodes,
    _fd,
    _json_round_trip,
    _Linear,
    _Tanh,
    rollout,
)

from policysearch.experiments.registry import make_optimizer
from policysearch.policies.controllers import LinearController
from policysearch.policies.explorers import EXPLORERS, HeldActionNoise, StateDependentExploration
from policysearch.policies.stochastic import episode_scores
from policysearch.search.step_based import StepREINFORCE

LOG_2PI = np.log(2 * np.pi)
SIGMA_HAT = np.array([[0.3, 0.8, 0.1], [1.2, 0.05, 0.6]])


def _all_alive(ep):
    return _episodes(ep.observations, ep.actions, ep.rewards, np.ones(ep.alive.shape, bool), ep.returns)


def _mean_actions(ctrl, theta, ep):
    return ctrl(theta, ep.observations.reshape(-1, ctrl.n_inputs)).reshape(ep.actions.shape)


def _gradient_and_se(learner, ep, scores=None):
    """REINFORCE's estimate and the standard error of each component."""
    scores = episode_scores(learner.controller, learner.mean, learner.explorer, ep) if scores is None else scores
    terms = scores * (ep.returns - ep.returns.mean())[:, None]
    return terms.mean(0), terms.std(0) / np.sqrt(len(terms))


def _bandit_gradient(mean_length, n_std):
    """``grad J`` of the bandit (theta, then log-std): ``J = -E[L] (|theta - w|^2 + sum sigma^2)``."""
    return np.append(-2 * mean_length * (THETA - TARGET), np.full(n_std, -2 * mean_length * SIGMA**2))


class HeldContextBandit(Bandit):
    """``Bandit`` whose context ``o ~ N(0, I)`` is drawn once per episode and held for all T steps."""

    def run(self, policy, n, rng):
        obs = np.repeat(rng.standard_normal((n, 1, self.target.size)), self.steps, axis=1)
        actions, rewards = np.zeros((n, self.steps, 1)), np.zeros((n, self.steps))
        for t in range(self.steps):
            a = policy(obs[:, t], t)
            actions[:, t], rewards[:, t] = a, -((a[:, 0] - obs[:, t] @ self.target) ** 2)
        return _episodes(obs, actions, rewards, np.ones((n, self.steps), bool), rewards.sum(1))


# ---- SDE: finite differences of the episode's density -----------------------------------------
def test_exact_sde_scores_match_finite_differences_of_the_draw_density():
    # full column rank S: the actions are the one draw theta*_j = lstsq(S, a_j - f_j) ~ N(0, sigma_hat_j^2)
    ctrl, params = _Tanh(3, 2), np.random.default_rng(2).standard_normal(6) * 0.5
    explorer = StateDependentExploration(3, 2, SIGMA_HAT)
    assert explorer.score_kind == "exact"  # the default
    ep = _all_alive(_explorative_episodes(ctrl, params, explorer, n=3, steps=7, seed=3))

    def loglik(theta, log_std):
        diff = ep.actions - _mean_actions(ctrl, theta, ep)
        out = np.zeros(3)
        for n in range(3):
            draw = np.linalg.lstsq(ep.observations[n], diff[n], rcond=None)[0].T  # (A, O)
            out[n] = np.sum(-0.5 * draw**2 * np.exp(-2 * log_std.reshape(2, 3)) - log_std.reshape(2, 3) - 0.5 * LOG_2PI)
        return out

    scores = episode_scores(ctrl, params, explorer, ep)
    np.testing.assert_allclose(scores[:, :6], _fd(lambda th: loglik(th, explorer.params), params), rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(scores[:, 6:], _fd(lambda ls: loglik(params, ls), explorer.params), rtol=1e-6, atol=1e-8)


def _degenerate_loglik(obs, actions, mean_actions, alive, log_std):
    """``sum_j log N(d_j | 0, C_j)`` on the span of ``S`` (pseudo-inverse and pseudo-determinant), ``(N,)``."""
    n_actions = actions.shape[-1]
    sigma2 = np.exp(2 * log_std.reshape(n_actions, -1))
    out = np.zeros(len(obs))
    for n in range(len(obs)):
        states, diff = obs[n][alive[n]], (actions[n] - mean_actions[n])[alive[n]]
        for j in range(n_actions):
            lam, vec = np.linalg.eigh(states @ np.diag(sigma2[j]) @ states.T)
            keep = lam > 1e-12 * max(lam.max(), 1e-300)
            proj = vec[:, keep].T @ diff[:, j]
            out[n] += np.sum(-0.5 * proj**2 / lam[keep] - 0.5 * np.log(lam[keep]) - 0.5 * LOG_2PI)
    return out


@settings(max_examples=25, deadline=None)
@given(
    n_inputs=st.integers(1, 4),
    steps=st.integers(1, 6),
    dead_input=st.booleans(),
    seed=st.integers(0, 2**16),
)
def test_exact_sde_scores_match_finite_differences_on_any_span(n_inputs, steps, dead_input, seed):
    # fewer alive steps than inputs, or an input that stays 0: S lacks column rank; the score is
    # still the gradient of the (degenerate) density of the episode's actions, C_j^+ d_j
    rng = np.random.default_rng(seed)
    ctrl, params = _Tanh(n_inputs, 2), rng.standard_normal(2 * n_inputs) * 0.5
    explorer = StateDependentExploration(n_inputs, 2, rng.uniform(0.3, 1.5, (2, n_inputs)))
    obs = rng.standard_normal((3, steps, n_inputs))
    if dead_input:
        obs[..., -1] = 0.0
    explorer.begin(rng, 3)
    actions = np.stack([explorer.perturb(rng, ctrl(params, obs[:, t]), obs[:, t], t) for t in range(steps)], 1)
    alive = np.arange(steps) < np.array([steps, 2, 1])[:, None]
    ep = _episodes(obs, actions, np.zeros((3, steps)), alive, np.zeros(3))
    for n in range(3):  # finite differences lose their digits on nearly singular S (the scores do not)
        singular = np.linalg.svd(obs[n, alive[n]], compute_uv=False)
        seen = singular[singular > 1e-10 * max(singular.max(), 1e-300)]
        assume(seen.size == 0 or seen.min() > 1e-2 * seen.max())

    def loglik(theta, log_std):
        return _degenerate_loglik(obs, actions, _mean_actions(ctrl, theta, ep), alive, log_std)

    scores = episode_scores(ctrl, params, explorer, ep)
    assert np.all(np.isfinite(scores))
    p = params.size
    np.testing.assert_allclose(scores[:, :p], _fd(lambda th: loglik(th, explorer.params), params), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(scores[:, p:], _fd(lambda ls: loglik(params, ls), explorer.params), rtol=1e-5, atol=1e-6)


def test_exact_sde_chains_to_the_pgpe_score_for_a_linear_controller():
    # f = W s on the SDE's inputs: a = (W + Theta_hat) s, parameter-space exploration, whose score
    # is Theta_hat / sigma_hat^2 for W and Theta_hat^2 / sigma_hat^2 - 1 for log sigma_hat (PGPE)
    ctrl, params = LinearController(3, 2, bias=False), np.random.default_rng(4).standard_normal(6)
    explorer = StateDependentExploration(3, 2, SIGMA_HAT)
    ep = _all_alive(_explorative_episodes(ctrl, params, explorer, n=3, steps=9, seed=5))
    theta_hat = explorer._theta_hat  # (N, A, O), this batch's draws
    scores = episode_scores(ctrl, params, explorer, ep)
    np.testing.assert_allclose(scores[:, :6], (theta_hat / SIGMA_HAT**2).reshape(3, -1), rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(scores[:, 6:], ((theta_hat / SIGMA_HAT) ** 2 - 1).reshape(3, -1), rtol=1e-10,
                               atol=1e-10)
    per_step = episode_scores(ctrl, params, StateDependentExploration(3, 2, SIGMA_HAT, score="per-step"), ep)
    assert not np.allclose(per_step[:, :6], scores[:, :6], rtol=0.05)  # [RS10] eq. 27 is another score


def test_exact_sde_scores_only_what_the_states_show():
    # an input that stays 0 hides its column of Theta_hat: those log sigma_hat score 0 (not -1),
    # and the rest is the score of an SDE without that input; steps not taken score 0; weights
    # (a discount) do not enter
    ctrl, params = _Tanh(3, 2), np.random.default_rng(6).standard_normal(6) * 0.5
    explorer = StateDependentExploration(3, 2, SIGMA_HAT)
    ep = _explorative_episodes(ctrl, params, explorer, n=3, steps=6, seed=7)  # lengths 6, 2, 1
    obs = ep.observations.copy()
    obs[..., 2] = 0.0
    mean = np.where(ep.alive[..., None], _mean_actions(ctrl, params, ep), 0.0)
    actions = mean + np.einsum("nao,nto->nta", explorer._theta_hat, obs)
    s_mean, s_log_std = explorer.score(obs, actions, mean, ep.alive)
    assert s_mean.shape == (3, 6, 2) and s_log_std.shape == (3, 6)
    np.testing.assert_array_equal(s_mean[~ep.alive], 0.0)
    np.testing.assert_allclose(s_log_std.reshape(3, 2, 3)[:, :, 2], 0.0, atol=1e-12)
    two = StateDependentExploration(2, 2, SIGMA_HAT[:, :2])
    t_mean, t_log_std = two.score(obs[..., :2], actions, mean, ep.alive)
    np.testing.assert_allclose(s_mean, t_mean, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(s_log_std.reshape(3, 2, 3)[:, :, :2], t_log_std.reshape(3, 2, 2), rtol=1e-10,
                               atol=1e-10)
    discounted = explorer.score(obs, actions, mean, ep.alive, 0.5 ** np.arange(6)[None].repeat(3, 0))
    np.testing.assert_array_equal(discounted[0], s_mean)
    np.testing.assert_array_equal(discounted[1], s_log_std)
    zero = explorer.score(np.zeros((2, 3, 3)), np.ones((2, 3, 2)), np.ones((2, 3, 2)), np.ones((2, 3), bool))
    assert all(np.array_equal(z, np.zeros_like(z)) for z in zero)  # nothing seen, nothing scored


@pytest.mark.parametrize("random_length", [False, True])
def test_exact_sde_reinforce_gradient_is_unbiased_on_the_bandit(random_length):
    # the per-step score over-counts by 1 + (T - 1) / O = 3 here (tests/test_step_based.py);
    # random lengths 1..5 include one-step episodes, fewer steps than the O = 2 inputs
    task = Bandit(TARGET, steps=5, random_length=random_length)
    learner = StepREINFORCE(_Linear(2), THETA, StateDependentExploration(2, 1, SIGMA), n_episodes=40_000,
                            baseline="mean", learn_exploration=True)
    ep = rollout(learner, task, np.random.default_rng(6))
    g, se = _gradient_and_se(learner, ep)
    expected = _bandit_gradient(task.mean_length, 2)
    assert np.all(np.abs(g - expected) < 4 * se), (g / expected, se)
    if not random_length:  # and it tells factor 1 from the per-step factor 3
        assert np.all(np.abs(g[:2] - 3 * expected[:2]) > 4 * se[:2])


# ---- held noise ------------------------------------------------------------------------------
def _segments(noise_rows, alive_row):
    """Start and end (exclusive) of the held segments of one episode's alive steps."""
    steps = int(alive_row.sum())
    changed = np.any(np.abs(np.diff(noise_rows[:steps], axis=0)) > 1e-12, axis=1)
    starts = np.flatnonzero(np.r_[True, changed])
    return list(zip(starts, np.r_[starts[1:], steps]))


def test_exact_held_scores_weigh_each_step_by_one_over_its_segment_length():
    ctrl, params = _Tanh(3, 2), np.random.default_rng(8).standard_normal(6) * 0.5
    std = np.array([0.4, 1.3])
    explorer = HeldActionNoise(2, std, p=0.3, score="exact")
    ep = _explorative_episodes(ctrl, params, explorer, n=3, steps=30, seed=9)  # lengths 30, 2, 1
    noise = ep.actions - _mean_actions(ctrl, params, ep)
    segments = [_segments(noise[n], ep.alive[n]) for n in range(3)]
    assert any(b - a > 2 for a, b in segments[0])

    expected_mean, expected_log_std = np.zeros((3, 30, 2)), np.zeros((3, 2))
    for n, segs in enumerate(segments):
        for a, b in segs:  # one draw eps per segment: d / (sigma^2 L) per step, (eps / sigma)^2 - 1 once
            expected_mean[n, a:b] = noise[n, a:b] / (std**2 * (b - a))
            expected_log_std[n] += noise[n, a] ** 2 / std**2 - 1
    s_mean, s_log_std = explorer.score(ep.observations, ep.actions, _mean_actions(ctrl, params, ep), ep.alive)
    np.testing.assert_allclose(s_mean, expected_mean, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(s_log_std, expected_log_std, rtol=1e-12, atol=1e-12)

    def loglik(theta, log_std):  # log N(segment mean of d | 0, sigma^2) per segment
        diff = ep.actions - _mean_actions(ctrl, theta, ep)
        return np.array([sum(np.sum(-0.5 * diff[n, a:b].mean(0) ** 2 * np.exp(-2 * log_std) - log_std - 0.5 * LOG_2PI)
                             for a, b in segs) for n, segs in enumerate(segments)])

    scores = episode_scores(ctrl, params, explorer, ep)
    np.testing.assert_allclose(scores[:, :6], _fd(lambda th: loglik(th, explorer.params), params), rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(scores[:, 6:], _fd(lambda ls: loglik(params, ls), explorer.params), rtol=1e-6, atol=1e-8)
    every_step = episode_scores(ctrl, params, HeldActionNoise(2, std, p=0.3), ep)
    assert not np.allclose(every_step, scores, rtol=0.05)


def test_exact_held_scores_with_p_one_are_the_every_step_scores():
    ctrl, params = _Tanh(3, 2), np.random.default_rng(10).standard_normal(6) * 0.5
    exact, every = HeldActionNoise(2, [0.4, 1.3], p=1, score="exact"), HeldActionNoise(2, [0.4, 1.3], p=1)
    ep = _explorative_episodes(ctrl, params, exact, n=3, steps=8, seed=11)
    same = _explorative_episodes(ctrl, params, every, n=3, steps=8, seed=11)
    np.testing.assert_array_equal(same.actions, ep.actions)
    np.testing.assert_allclose(episode_scores(ctrl, params, exact, ep), episode_scores(ctrl, params, every, ep),
                               rtol=1e-14, atol=1e-14)


@pytest.mark.parametrize("task_cls", [HeldContextBandit, Bandit])
def test_exact_held_reinforce_gradient_on_the_bandit(task_cls):
    # p = 0.2, T = 5: segments of 1-5 steps, E[#segments] = 1 + (T - 1) p = 1.8.
    # Held context (the mean action is constant over a segment): exact is unbiased, every-step
    # over-counts (about E[L] = 3.6 times). i.i.d. contexts: the mean changes within a segment,
    # which no likelihood ratio sees; exact's log-sigma estimate stays unbiased, its theta
    # estimate is E[#segments] / T = 0.36 times the gradient (one cross term per segment).
    p, steps = 0.2, 5
    task = task_cls(TARGET, steps=steps)
    learner = StepREINFORCE(_Linear(2), THETA, HeldActionNoise(1, SIGMA, p=p, score="exact"), n_episodes=40_000,
                            baseline="mean", learn_exploration=True)
    ep = rollout(learner, task, np.random.default_rng(6))
    g, se = _gradient_and_se(learner, ep)
    expected = _bandit_gradient(steps, 1)
    every_step, every_se = _gradient_and_se(
        learner, ep, episode_scores(learner.controller, THETA, HeldActionNoise(1, SIGMA, p=p), ep)
    )
    if task_cls is HeldContextBandit:
        assert np.all(np.abs(g - expected) < 4 * se), (g / expected, se)
        assert np.all(np.abs(every_step - expected) > 4 * every_se), every_step / expected
    else:
        expected[:2] *= (1 + (steps - 1) * p) / steps
        assert np.all(np.abs(g - expected) < 4 * se), (g / expected, se)
        assert np.abs(every_step[2] - expected[2]) > 4 * every_se[2]  # every-step's log-sigma over-counts


# ---- options, state, errors ------------------------------------------------------------------
EXPLORER_CASES = [
    lambda: StateDependentExploration(3, 2, SIGMA_HAT),
    lambda: StateDependentExploration(3, 2, SIGMA_HAT, score="per-step"),
    lambda: HeldActionNoise(2, [0.4, 1.3], p=0.3),
    lambda: HeldActionNoise(2, [0.4, 1.3], p=0.3, score="resampling"),
    lambda: HeldActionNoise(2, [0.4, 1.3], p=0.3, score="exact"),
]


@pytest.mark.parametrize("make", EXPLORER_CASES)
def test_state_dict_round_trips_the_score_option(make):
    ctrl, params = _Tanh(3, 2), np.random.default_rng(12).standard_normal(6) * 0.5
    explorer = make()
    state = _json_round_trip(explorer.state_dict())
    assert state["kwargs"]["score"] == explorer.score_kind
    loaded = EXPLORERS[state["type"]].from_state_dict(state)
    assert type(loaded) is type(explorer) and loaded.score_kind == explorer.score_kind
    assert loaded.state_dict()["kwargs"] == state["kwargs"]
    np.testing.assert_array_equal(loaded.std, explorer.std)
    ep = _explorative_episodes(ctrl, params, explorer, seed=13)
    again = _explorative_episodes(ctrl, params, loaded, seed=13)
    np.testing.assert_array_equal(again.actions, ep.actions)
    np.testing.assert_array_equal(episode_scores(ctrl, params, loaded, ep), episode_scores(ctrl, params, explorer, ep))


def test_old_state_dicts_load_with_the_score_they_were_computed_with():
    log_std = [np.log(0.3)]
    for flag, score in ((True, "resampling"), (False, "every-step")):
        old = {"type": "HeldActionNoise", "kwargs": {"n_actions": 1, "p": 0.5, "score_only_at_resampling": flag},
               "params": log_std}
        held = HeldActionNoise.from_state_dict(old)
        assert held.score_kind == score and held.score_only_at_resampling is flag and held.p == 0.5
        assert held.state_dict()["kwargs"] == {"n_actions": 1, "p": 0.5, "score": score}
    old_sde = {"type": "StateDependentExploration", "kwargs": {"n_inputs": 2, "n_actions": 1}, "params": [-2.0, -1.0]}
    sde = StateDependentExploration.from_state_dict(old_sde)
    assert sde.score_kind == "per-step"  # saved before the option: [RS10] eq. 27, as it was computed
    np.testing.assert_array_equal(sde.params, [-2.0, -1.0])
    learner = StepREINFORCE(_Linear(2), THETA, HeldActionNoise(1, SIGMA, p=0.5, score="exact"))
    resumed = StepREINFORCE.from_state_dict(_json_round_trip(learner.state_dict()), _Linear(2))
    assert resumed.explorer.score_kind == "exact"


def test_unknown_or_contradictory_score_fails_naming_the_allowed_ones():
    with pytest.raises(ValueError, match="score must be one of 'exact', 'per-step'; got 'pgpe'"):
        StateDependentExploration(2, 1, score="pgpe")
    with pytest.raises(ValueError, match="score must be one of 'every-step', 'resampling', 'exact'; got True"):
        HeldActionNoise(1, score=True)
    with pytest.raises(ValueError, match="score_only_at_resampling=True means score='resampling', got score='exact'"):
        HeldActionNoise(1, score_only_at_resampling=True, score="exact")
    assert HeldActionNoise(1, score_only_at_resampling=True, score="resampling").score_kind == "resampling"
    held = HeldActionNoise(1, score="exact")
    with pytest.raises(ValueError, match="score='exact' needs score\\(\\) right after a rollout"):
        held.score(np.zeros((2, 3, 1)), np.zeros((2, 3, 1)), np.zeros((2, 3, 1)), np.ones((2, 3), bool))


def test_registry_passes_the_score_option_and_keeps_the_defaults():
    from policysearch.tasks.cartpole import CartPoleBalance

    def explorer(options):
        return make_optimizer("reinforce", options, 4, 0.0, None, CartPoleBalance(), exploration_std=0.2).explorer

    assert explorer({"exploration": "sde"}).score_kind == "exact"
    assert explorer({"exploration": "sde", "exploration_options": {"score": "per-step"}}).score_kind == "per-step"
    assert explorer({"exploration": "held", "exploration_options": {"p": 0.25}}).score_kind == "every-step"
    assert explorer({"exploration": "held", "exploration_options": {"score": "exact"}}).score_kind == "exact"
