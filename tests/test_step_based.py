import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from policysearch.errors import NonFiniteError
from policysearch.policies.explorers import (
    PYBRAIN_SDE_STD,
    GaussianActionNoise,
    HeldActionNoise,
    StateDependentExploration,
)
from policysearch.policies.stochastic import episode_scores
from policysearch.search.step_based import StepENAC, StepENACConfig, StepREINFORCE, StepREINFORCEConfig
from policysearch.tasks.base import Episodes

LOG_2PI = np.log(2 * np.pi)


# ---- private test systems (independent of the cart-pole modules) --------------------------------
class _Linear:
    """a = W o, W row-major (A, O)."""

    def __init__(self, n_inputs, n_outputs=1):
        self.n_inputs, self.n_outputs, self.n_params = n_inputs, n_outputs, n_inputs * n_outputs

    def __call__(self, params, obs):
        return np.asarray(obs) @ np.asarray(params).reshape(self.n_outputs, self.n_inputs).T

    def jacobian(self, params, obs):
        obs = np.asarray(obs)
        jac = np.zeros((len(obs), self.n_outputs, self.n_params))
        for j in range(self.n_outputs):
            jac[:, j, j * self.n_inputs : (j + 1) * self.n_inputs] = obs
        return jac


class _Tanh(_Linear):
    """a = tanh(W o): a nonlinear controller, so the chain through the jacobian is exercised."""

    def __call__(self, params, obs):
        return np.tanh(super().__call__(params, obs))

    def jacobian(self, params, obs):
        return (1 - self(params, obs) ** 2)[:, :, None] * super().jacobian(params, obs)


def _episodes(observations, actions, rewards, alive, returns, terminated=None, truncated=None, info=None):
    """``Episodes`` of a test task whose episodes all run to their end (none fails)."""
    terminated = np.zeros(np.shape(rewards)[0], dtype=bool) if terminated is None else terminated
    truncated = ~terminated if truncated is None else truncated
    return Episodes(observations, actions, rewards, alive, terminated, truncated, returns, info or {})


def rollout(learner, task, rng):
    """The episodes of the policy the learner asks for."""
    policy = learner.ask(rng)
    return task.run(policy, policy.n_episodes, rng)


def iterate(learner, task, rng):
    """One ask/tell iteration, as the runner does it; the batch's returns."""
    episodes = rollout(learner, task, rng)
    learner.tell(episodes)
    return np.asarray(episodes.returns)


class Bandit:
    """T steps of i.i.d. contexts ``o ~ N(0, I_O)`` with reward ``-(a - w^T o)^2``.

    With ``random_length`` the episode ends after ``L ~ U{1..T}`` steps, drawn independently of the
    actions, and the entries after the end are NaN (a learner must ignore them). For ``a = theta^T o +
    sigma eps``: ``J = -E[L] (|theta - w|^2 + sigma^2)``, ``grad_theta J = -2 E[L] (theta - w)``,
    ``dJ/dlog sigma = -2 E[L] sigma^2``.
    """

    def __init__(self, target, steps=1, random_length=False):
        self.target, self.steps, self.random_length = np.asarray(target, float), steps, random_length

    @property
    def mean_length(self):
        return (self.steps + 1) / 2 if self.random_length else self.steps

    def run(self, policy, n, rng):
        steps = self.steps
        obs = rng.standard_normal((n, steps, self.target.size))
        lengths = rng.integers(1, steps + 1, n) if self.random_length else np.full(n, steps)
        alive = np.arange(steps) < lengths[:, None]
        actions, rewards = np.zeros((n, steps, 1)), np.zeros((n, steps))
        for t in range(steps):
            a = policy(obs[:, t], t)
            actions[:, t], rewards[:, t] = a, -((a[:, 0] - obs[:, t] @ self.target) ** 2)
        rewards = np.where(alive, rewards, 0.0)
        nan_after = lambda x: np.where(alive[..., None], x, np.nan)
        return _episodes(nan_after(obs), nan_after(actions), rewards, alive, rewards.sum(1))


class DriftingMass:
    """``x' = 0.9 x + a / 2 + 0.1``, reward ``-x'^2``, 20 steps, ``x_0 ~ U(-1, 1)``, observation ``(x, 1)``.

    ``theta = 0`` returns about -11; ``a = -1.8 x - 0.2`` (theta = (-1.8, -0.2)) zeroes x in one step,
    so the best return is the exploration noise's: about -0.45 for Gaussian noise with sigma = 0.3.
    """

    steps = 20

    def run(self, policy, n, rng):
        x = rng.uniform(-1, 1, n)
        obs, actions, rewards = np.zeros((n, self.steps, 2)), np.zeros((n, self.steps, 1)), np.zeros((n, self.steps))
        for t in range(self.steps):
            o = np.stack([x, np.ones(n)], axis=1)
            a = policy(o, t)
            obs[:, t], actions[:, t] = o, a
            x = 0.9 * x + 0.5 * a[:, 0] + 0.1
            rewards[:, t] = -(x**2)
        return _episodes(obs, actions, rewards, np.ones((n, self.steps), bool), rewards.sum(1))


def _explorative_episodes(controller, params, explorer, n=3, steps=4, seed=0):
    """Episodes with explorative actions around ``controller`` and a ragged ``alive`` mask."""
    rng = np.random.default_rng(seed)
    obs = rng.standard_normal((n, steps, controller.n_inputs))
    explorer.begin(rng, n)
    actions = np.stack([explorer.perturb(rng, controller(params, obs[:, t]), obs[:, t], t) for t in range(steps)], 1)
    alive = np.arange(steps) < np.array([steps, 2, 1][:n])[:, None]
    return _episodes(obs, actions, np.zeros((n, steps)), alive, np.zeros(n))


def _fd(fun, x, h=1e-6):
    out = []
    for k in range(x.size):
        e = np.zeros_like(x)
        e[k] = h
        out.append((fun(x + e) - fun(x - e)) / (2 * h))
    return np.stack(out, axis=-1)


# ---- score functions vs finite differences of the log-likelihood ------------------------------
def test_gaussian_scores_match_finite_differences():
    ctrl, params = _Tanh(3, 2), np.random.default_rng(1).standard_normal(6) * 0.5
    explorer = GaussianActionNoise(2, [0.4, 1.3])
    ep = _explorative_episodes(ctrl, params, explorer)
    weights = 0.9 ** np.arange(4)[None].repeat(3, 0)  # a discounted (eNAC) sum as well

    def loglik(theta, log_std, w):
        diff = ep.actions - ctrl(theta, ep.observations.reshape(-1, 3)).reshape(ep.actions.shape)
        var = np.exp(2 * log_std)
        per_step = (-0.5 * diff**2 / var - log_std - 0.5 * LOG_2PI).sum(-1)
        return (np.where(ep.alive, w, 0.0) * per_step).sum(1)  # (N,)

    for w, argument in ((np.ones((3, 4)), None), (weights, weights)):  # None: every step taken counts once
        scores = episode_scores(ctrl, params, explorer, ep, argument)
        np.testing.assert_allclose(
            scores[:, :6], _fd(lambda th, w=w: loglik(th, explorer.params, w), params), rtol=1e-6, atol=1e-8
        )
        np.testing.assert_allclose(
            scores[:, 6:], _fd(lambda ls, w=w: loglik(params, ls, w), explorer.params), rtol=1e-6, atol=1e-8
        )


def test_sde_scores_match_finite_differences_in_sigma_hat():
    # given s, a_j ~ N(f_j(s), sum_i (s_i sigma_hat_ji)^2) ([RS10] eq. 25); eq. 27 is d/d sigma_hat
    ctrl, params = _Tanh(3, 2), np.random.default_rng(2).standard_normal(6) * 0.5
    sigma_hat = np.array([[0.3, 0.8, 0.1], [1.2, 0.05, 0.6]])
    explorer = StateDependentExploration(3, 2, sigma_hat, score="per-step")
    ep = _explorative_episodes(ctrl, params, explorer, seed=3)

    def loglik(theta, s_hat):
        diff = ep.actions - ctrl(theta, ep.observations.reshape(-1, 3)).reshape(ep.actions.shape)
        var = (ep.observations**2) @ (s_hat.reshape(2, 3) ** 2).T
        per_step = (-0.5 * diff**2 / var - 0.5 * np.log(var) - 0.5 * LOG_2PI).sum(-1)
        return (ep.alive * per_step).sum(1)

    scores = episode_scores(ctrl, params, explorer, ep)
    np.testing.assert_allclose(scores[:, :6], _fd(lambda th: loglik(th, sigma_hat.ravel()), params), rtol=1e-6)
    by_sigma_hat = scores[:, 6:] / sigma_hat.ravel()  # the params are log sigma_hat
    np.testing.assert_allclose(by_sigma_hat, _fd(lambda s: loglik(params, s), sigma_hat.ravel()), rtol=1e-5, atol=1e-7)


def test_sde_draws_one_exploration_matrix_per_episode_and_guards_zero_states():
    explorer = StateDependentExploration(3, 1, 0.5)
    rng = np.random.default_rng(0)
    explorer.begin(rng, 2)
    obs = rng.standard_normal((6, 2, 3))
    noise = np.stack([explorer.perturb(rng, np.zeros((2, 1)), obs[t], t) for t in range(6)], 1)  # (2, 6, 1)
    for n in range(2):  # a - f = Theta_hat_n o exactly: one matrix for the whole episode
        matrix, residual, *_ = np.linalg.lstsq(obs[:, n], noise[n, :, 0], rcond=None)
        assert residual[0] < 1e-20
    assert not np.allclose(np.linalg.lstsq(obs[:, 0], noise[0, :, 0], rcond=None)[0], matrix)
    zero = explorer.perturb(rng, np.ones((2, 1)), np.zeros((2, 3)), 6)
    np.testing.assert_array_equal(zero, 1.0)  # zero state => zero exploration
    s_mean, s_expl = explorer.score(np.zeros((2, 1, 3)), zero[:, None], np.ones((2, 1, 1)), np.ones((2, 1), bool))
    assert np.all(np.isfinite(s_mean)) and np.all(np.isfinite(s_expl))


def test_held_noise_holds_and_scores_every_step_or_only_resampling_steps():
    ctrl, params = _Linear(2), np.array([0.3, -0.2])
    held = HeldActionNoise(1, 0.5, p=0.25)
    ep = _explorative_episodes(ctrl, params, held, n=3, steps=400, seed=4)
    ep = _episodes(ep.observations, ep.actions, ep.rewards, np.ones((3, 400), bool), ep.returns)
    noise = ep.actions[..., 0] - ctrl(params, ep.observations.reshape(-1, 2)).reshape(3, 400)
    changed = np.abs(np.diff(noise, axis=1)) > 1e-12
    assert 0.18 < changed.mean() < 0.32  # redrawn with probability p = 0.25 per step
    resampled = np.hstack([np.ones((3, 1), bool), changed])
    every_step = episode_scores(ctrl, params, held, ep)
    gaussian = episode_scores(ctrl, params, GaussianActionNoise(1, 0.5), ep)
    np.testing.assert_allclose(every_step, gaussian, rtol=1e-12)  # the [RS10] eq. 2, 7-9 score of the held noise
    only = HeldActionNoise(1, 0.5, p=0.25, score_only_at_resampling=True)
    same = _explorative_episodes(ctrl, params, only, n=3, steps=400, seed=4)  # same draws as `held`
    np.testing.assert_array_equal(same.actions, ep.actions)
    masked = _episodes(ep.observations, ep.actions, ep.rewards, resampled, ep.returns)
    gaussian_masked = episode_scores(ctrl, params, GaussianActionNoise(1, 0.5), masked)
    np.testing.assert_allclose(episode_scores(ctrl, params, only, ep), gaussian_masked, rtol=1e-12)
    assert not np.allclose(gaussian_masked, gaussian)


def test_a_pickled_learner_leaves_its_held_noise_out_and_goes_on_with_the_same_numbers():
    import pickle

    task = Bandit([1.0, -0.5], steps=30, random_length=True)

    def learner():
        return StepREINFORCE(_Linear(2), np.zeros(2), HeldActionNoise(1, 0.7, p=0.25, score="resampling"),
                             n_episodes=20, learn_exploration=True)

    rng, kept = np.random.default_rng(5), learner()
    expected = [iterate(kept, task, rng) for _ in range(6)]
    rng, copied = np.random.default_rng(5), learner()
    got = [iterate(copied, task, rng) for _ in range(3)]
    blob = pickle.dumps(copied)  # as a processes run hands a job to a worker, between iterations
    assert copied.explorer._resampled  # the last rollout's marks, one array per step
    copied = pickle.loads(blob)
    assert copied.explorer._held is None and copied.explorer._resampled == []
    got += [iterate(copied, task, rng) for _ in range(3)]
    np.testing.assert_array_equal(np.array(expected), np.array(got))
    np.testing.assert_array_equal(kept.mean, copied.mean)


@pytest.mark.parametrize("score_only", [False, True])
def test_held_noise_with_p_one_is_gaussian_noise_bit_for_bit(score_only):
    task = Bandit([1.0, -0.5], steps=5, random_length=True)

    def run(explorer):
        rng = np.random.default_rng(11)
        learner = StepREINFORCE(_Linear(2), np.zeros(2), explorer, n_episodes=20, learn_exploration=True)
        returns = [iterate(learner, task, rng) for _ in range(4)]
        return np.array(returns), learner.mean, learner.std

    for a, b in zip(
        run(GaussianActionNoise(1, 0.7)), run(HeldActionNoise(1, 0.7, p=1, score_only_at_resampling=score_only))
    ):
        np.testing.assert_array_equal(a, b)


# ---- gradient estimates with many episodes vs the analytic gradient ---------------------------
THETA, TARGET, SIGMA = np.array([0.5, -1.0]), np.array([1.0, -2.0]), 0.5


@pytest.mark.parametrize("baseline", ["none", "mean", "optimal"])
def test_reinforce_gradient_matches_the_analytic_gradient(baseline):
    task = Bandit(TARGET, steps=4, random_length=True)
    learner = StepREINFORCE(
        _Linear(2), THETA, GaussianActionNoise(1, SIGMA), n_episodes=20_000, baseline=baseline, learn_exploration=True
    )
    ep = rollout(learner, task, np.random.default_rng(5))
    g = learner.gradient(ep)
    scores = episode_scores(learner.controller, THETA, learner.explorer, ep)
    terms = scores * (ep.returns[:, None] - learner.baseline)
    se = terms.std(axis=0) / np.sqrt(len(terms))
    expected = np.append(-2 * task.mean_length * (THETA - TARGET), -2 * task.mean_length * SIGMA**2)
    np.testing.assert_allclose(g, terms.mean(0), rtol=1e-12)
    assert np.all(np.abs(g - expected) < 4 * se), (g, expected, se)
    if baseline != "none":  # the baseline pays: the same estimate without one is noisier
        assert np.all(se < np.abs(scores * ep.returns[:, None]).std(0) / np.sqrt(len(terms)))


def test_sde_reinforce_gradient_is_exact_for_one_step_and_overcounts_longer_episodes():
    # T = 1: the per-step likelihood is the episode's; J = -(|theta - w|^2 + sum_i sigma_hat_i^2).
    # T > 1: Theta_hat is shared by the steps, the per-step scores ([RS10] eq. 24-27) are summed as if
    # independent, and on this bandit (isotropic o, equal sigma_hat) the estimate is
    # (1 + (T - 1) / O) times the true theta gradient (cross terms E[o o^T / |o|^2] = I / O).
    for steps, factor in ((1, 1.0), (5, 3.0)):
        learner = StepREINFORCE(
            _Linear(2),
            THETA,
            StateDependentExploration(2, 1, SIGMA, score="per-step"),
            n_episodes=40_000,
            baseline="mean",
            learn_exploration=True,
        )
        ep = rollout(learner, Bandit(TARGET, steps=steps), np.random.default_rng(6))
        g = learner.gradient(ep)
        terms = (
            episode_scores(learner.controller, THETA, learner.explorer, ep) * (ep.returns - learner.baseline)[:, None]
        )
        se = terms.std(axis=0) / np.sqrt(len(terms))
        expected = factor * np.append(-2 * steps * (THETA - TARGET), np.full(2, -2 * steps * SIGMA**2))
        assert np.all(np.abs(g - expected) < 4 * se), (steps, g, expected, se)


@pytest.mark.parametrize("steps, random_length", [(1, False), (3, True)])
def test_enac_w_is_the_natural_gradient(steps, random_length):
    # [PS08] eNAC known answer (analytic), step-based analogue: psi = [sum_t grad log pi, 1] regressed on R gives
    # w = F^-1 g = [-2 sigma^2 (theta - w*), -sigma^2] (Fisher per step: o o^T / sigma^2 and 2 for log sigma);
    # the intercept is the average return -E[L] (|theta - w*|^2 + sigma^2). The random contexts add
    # return noise, so N = 1e5 (max error 4 % over 20 seeds) instead of N = 1e4 (median 5.4 %).
    task = Bandit(TARGET, steps=steps, random_length=random_length)
    learner = StepENAC(_Linear(2), THETA, GaussianActionNoise(1, SIGMA), n_episodes=100_000, learn_exploration=True)
    w = learner.gradient(rollout(learner, task, np.random.default_rng(7)))
    np.testing.assert_allclose(w, np.append(-2 * SIGMA**2 * (THETA - TARGET), -(SIGMA**2)), rtol=0.05)
    np.testing.assert_allclose(learner.baseline, -task.mean_length * (1.25 + SIGMA**2), rtol=0.05)


def test_optimal_baseline_formula_and_discounted_enac_regression():
    task = Bandit(TARGET, steps=4, random_length=True)
    reinforce = StepREINFORCE(
        _Linear(2), THETA, GaussianActionNoise(1, SIGMA), n_episodes=9, learn_exploration=True, gamma=0.8
    )
    ep = rollout(reinforce, task, np.random.default_rng(12))
    discount = 0.8 ** np.arange(4)
    returns = ep.rewards @ discount
    scores = episode_scores(reinforce.controller, THETA, reinforce.explorer, ep)  # REINFORCE: plain sum over t
    b = (scores**2 * returns[:, None]).sum(0) / (scores**2).sum(0)  # Peters & Schaal 2008, per component
    np.testing.assert_allclose(reinforce.gradient(ep), np.mean(scores * (returns[:, None] - b), 0), rtol=1e-12)
    np.testing.assert_allclose(reinforce.baseline, b, rtol=1e-12)

    enac = StepENAC(_Linear(2), THETA, GaussianActionNoise(1, SIGMA), n_episodes=9, learn_exploration=True, gamma=0.8)
    psi = np.hstack(
        [episode_scores(enac.controller, THETA, enac.explorer, ep, np.tile(discount, (9, 1))), np.ones((9, 1))]
    )
    coef = np.linalg.lstsq(psi, returns, rcond=None)[0]  # [PS08] eNAC with gamma^t inside psi and R
    np.testing.assert_allclose(enac.gradient(ep), coef[:-1], rtol=1e-10)
    np.testing.assert_allclose(enac.baseline, coef[-1], rtol=1e-10)


# ---- learning ---------------------------------------------------------------------------------
HELD, ONLY_AT_RESAMPLING = {"p": 0.5}, {"p": 0.5, "score_only_at_resampling": True}


@pytest.mark.parametrize(
    "learner_cls, make_explorer, options",
    [
        (StepREINFORCE, lambda: GaussianActionNoise(1, 0.3), {"learning_rate": 0.01}),
        (StepREINFORCE, lambda: HeldActionNoise(1, 0.3, **HELD), {"learning_rate": 1 / 300, "baseline": "mean"}),
        (StepREINFORCE, lambda: HeldActionNoise(1, 0.3, **ONLY_AT_RESAMPLING), {"learning_rate": 0.01}),
        (StepREINFORCE, lambda: StateDependentExploration(2, 1, 0.1), {"learning_rate": 1e-3, "baseline": "mean"}),
        (StepENAC, lambda: GaussianActionNoise(1, 0.3), {"learning_rate": 0.3}),
        (StepENAC, lambda: HeldActionNoise(1, 0.3, **HELD), {"learning_rate": 0.3}),
        (StepENAC, lambda: StateDependentExploration(2, 1, 0.1), {"learning_rate": 1.0}),
    ],
)
def test_learns_the_drifting_mass(learner_cls, make_explorer, options):
    # stated value: from about -11 (theta = 0) the mean batch return of the last 5 of 60 iterations
    # exceeds -1 in each of 3 seeds (worst of 10 seeds measured: -0.20 .. -0.90), and windowed means rise.
    # The held-noise (every step) and SDE scores sum correlated steps; with REINFORCE they need a
    # smaller rate, and the "optimal" baseline diverged on some seeds here, so they use the mean.
    for seed in range(3):
        rng = np.random.default_rng(seed)
        learner = learner_cls(_Linear(2), np.zeros(2), make_explorer(), **options)
        history = np.array([iterate(learner, DriftingMass(), rng).mean() for _ in range(60)])
        first, middle, last = history[:5].mean(), history[25:30].mean(), history[-5:].mean()
        assert history[0] < -5 and first < middle < last + 0.2 and last > -1.0, (seed, history[0], first, middle, last)
        assert learner.mean[0] < -0.3 and learner.mean[1] < 0  # feedback and offset of the right sign


def test_learned_exploration_shrinks_when_the_optimum_is_deterministic():
    rng = np.random.default_rng(8)
    learner = StepENAC(
        _Linear(2),
        TARGET.copy(),
        GaussianActionNoise(1, 1.0),
        learn_exploration=True,
        exploration_learning_rate=0.5,
        max_exploration_change=0.2,
    )
    for _ in range(15):
        iterate(learner, Bandit(TARGET, steps=3), rng)
    assert learner.std[0] < 0.3


# ---- state, errors, numerics --------------------------------------------------------------------
def _json_round_trip(state):
    def plain(x):
        if isinstance(x, dict):
            return {k: plain(v) for k, v in x.items()}
        return x.tolist() if isinstance(x, np.ndarray) else x

    return json.loads(json.dumps(plain(state)))


@pytest.mark.parametrize(
    "learner_cls, make_explorer",
    [
        (StepREINFORCE, lambda: HeldActionNoise(1, 0.6, p=0.5, score_only_at_resampling=True)),
        (StepENAC, lambda: StateDependentExploration(2, 1, [0.2])),
    ],
)
def test_resume_from_state_dict_is_bit_for_bit(learner_cls, make_explorer):
    task = Bandit(TARGET, steps=4, random_length=True)
    options = {"n_episodes": 12, "learn_exploration": True, "learning_rate": 0.02, "gamma": 0.9}

    def steps(learner, rng, k):
        return [iterate(learner, task, rng) for _ in range(k)]

    rng = np.random.default_rng(9)
    straight = learner_cls(_Linear(2), np.zeros(2), make_explorer(), **options)
    straight_returns = steps(straight, rng, 8)

    rng = np.random.default_rng(9)
    first = learner_cls(_Linear(2), np.zeros(2), make_explorer(), **options)
    steps(first, rng, 4)
    state, rng_state = _json_round_trip(first.state_dict()), rng.bit_generator.state
    resumed = learner_cls.from_state_dict(state, _Linear(2))
    rng2 = np.random.default_rng()
    rng2.bit_generator.state = rng_state
    np.testing.assert_array_equal(steps(resumed, rng2, 4), straight_returns[4:])
    np.testing.assert_array_equal(resumed.mean, straight.mean)
    np.testing.assert_array_equal(resumed.std, straight.std)
    assert resumed.iteration == 8 and resumed.config == straight.config


@pytest.mark.parametrize("p", [0, -0.5, 1.5, float("nan"), "0.5", True])
def test_perturbation_probability_outside_0_1_fails(p):
    with pytest.raises(ValueError, match=r"p \(perturbation probability\) must be a number in \(0, 1\]"):
        HeldActionNoise(1, 1.0, p=p)


@pytest.mark.parametrize(
    "make",
    [
        lambda: GaussianActionNoise(1, -1.0),
        lambda: GaussianActionNoise(2, [1.0, 0.0]),
        lambda: HeldActionNoise(1, -0.1),
        lambda: StateDependentExploration(2, 1, -PYBRAIN_SDE_STD),
        lambda: StateDependentExploration(2, 1, [[0.1, np.nan]]),
    ],
)
def test_non_positive_std_fails(make):
    with pytest.raises(ValueError, match="std must be a positive number or an array"):
        make()


def test_enac_needs_more_episodes_than_dim_psi():
    with pytest.raises(ValueError, match=r"n_episodes > dim\(psi\) = 3 .* got 3"):
        StepENAC(_Linear(2), np.zeros(2), GaussianActionNoise(1), n_episodes=3)
    with pytest.raises(ValueError, match=r"dim\(psi\) = 4 .*exploration params.* got 4"):
        StepENAC(_Linear(2), np.zeros(2), GaussianActionNoise(1), n_episodes=4, learn_exploration=True)
    learner = StepENAC(_Linear(2), np.zeros(2), GaussianActionNoise(1), n_episodes=4)
    few = rollout(learner, Bandit(TARGET), np.random.default_rng(0))
    few = _episodes(
        *(np.asarray(getattr(few, f))[:3] for f in ("observations", "actions", "rewards", "alive", "returns"))
    )
    with pytest.raises(ValueError, match=r"dim\(psi\) = 3 .* got 3"):
        learner.update(few)


@pytest.mark.parametrize(
    "options, message",
    [
        ({"learning_rate": 0.0}, "learning_rate"),
        ({"n_episodes": 1}, "n_episodes must be an integer >= 2"),
        ({"baseline": "median"}, "'none', 'mean', 'optimal'"),
        ({"gamma": 0.0}, r"gamma must be a number in \(0, 1\]"),
        ({"gamma": 1.5}, r"gamma must be a number in \(0, 1\]"),
        ({"normalize": "yes"}, "'none', 'gradient-norm', 'standardize-returns'"),
        ({"nonfinite": "ignore"}, "'raise', 'penalty'"),
        ({"exploration_std_min": 0.0}, "exploration_std_min"),
        ({"learn_exploration": "yes"}, "learn_exploration must be True or False"),
    ],
)
def test_invalid_hyperparameters_fail_at_construction(options, message):
    with pytest.raises(ValueError, match=message):
        StepREINFORCEConfig(**options)
    if "baseline" not in options:
        with pytest.raises(ValueError, match=message):
            StepENACConfig(**options)


def test_bad_learner_inputs():
    with pytest.raises(ValueError, match="initial_params must be 2 finite numbers"):
        StepREINFORCE(_Linear(2), np.zeros(3), GaussianActionNoise(1))
    with pytest.raises(ValueError, match="exploration_std_min"):
        StepREINFORCE(_Linear(2), np.zeros(2), GaussianActionNoise(1, 1e-3), exploration_std_min=0.01)
    with pytest.raises(TypeError, match="StepENACConfig"):
        StepENAC(_Linear(2), np.zeros(2), GaussianActionNoise(1), StepREINFORCEConfig())
    with pytest.raises(ValueError, match=r"mean_actions must have shape \(N, 2\)"):
        GaussianActionNoise(2).perturb(np.random.default_rng(0), np.zeros((3, 1)), None, 0)


class _BadTask:
    def __init__(self, change):
        self.change = change

    def run(self, policy, n, rng):
        ep = Bandit(TARGET, steps=3).run(policy, n, rng)
        return _episodes(**{**ep.__dict__, **self.change(ep)})


@pytest.mark.parametrize(
    "change, error, message",
    [
        (lambda ep: {"rewards": ep.rewards[:, :2]}, ValueError, r"rewards must have shape \(6, 3\)"),
        (lambda ep: {"actions": ep.actions[..., 0]}, ValueError, r"actions must have shape \(6, 3, A\)"),
        (lambda ep: {"observations": ep.observations[:5]}, ValueError, r"observations must have shape \(6, T, O\)"),
        (lambda ep: {"alive": ep.alive.astype(float)}, ValueError, "alive must be a bool array"),
        (lambda ep: {"rewards": np.where(np.arange(6)[:, None] == 1, np.nan, ep.rewards)}, NonFiniteError, "penalty"),
    ],
)
def test_bad_episodes_fail_clearly(change, error, message):
    learner = StepREINFORCE(_Linear(2), np.zeros(2), GaussianActionNoise(1), n_episodes=6)
    with pytest.raises(error, match=message):
        iterate(learner, _BadTask(change), np.random.default_rng(0))
    assert learner.iteration == 0


def test_penalty_option_replaces_nonfinite_returns():
    ep = Bandit(TARGET, steps=3).run(lambda o, t: o[:, :1] + 0.1, 5, np.random.default_rng(0))
    worst = ep.rewards.sum(1)[[0, 2, 3, 4]].min()
    bad = _episodes(
        ep.observations, ep.actions, np.where(np.arange(5)[:, None] == 1, np.inf, ep.rewards), ep.alive, ep.returns
    )
    fixed_rewards = ep.rewards.copy()
    fixed_rewards[1] = [worst, 0.0, 0.0]
    fixed = _episodes(ep.observations, ep.actions, fixed_rewards, ep.alive, ep.returns)
    with_penalty = StepREINFORCE(_Linear(2), THETA, GaussianActionNoise(1, 0.5), nonfinite="penalty", baseline="mean")
    reference = StepREINFORCE(_Linear(2), THETA, GaussianActionNoise(1, 0.5), baseline="mean")
    with_penalty.update(bad)
    reference.update(fixed)
    np.testing.assert_array_equal(with_penalty.mean, reference.mean)
    assert not np.array_equal(with_penalty.mean, THETA)


def test_divergence_is_reported_not_silent():
    learner = StepREINFORCE(_Linear(2), np.zeros(2), GaussianActionNoise(1), n_episodes=4, learning_rate=1e300)
    ep = Bandit(TARGET * 1e10, steps=2).run(
        lambda o, t: o[:, :1] + np.random.default_rng(1).standard_normal((len(o), 1)), 4, np.random.default_rng(0)
    )
    with pytest.raises(NonFiniteError, match="StepREINFORCE diverged"):
        learner.update(ep)


@settings(max_examples=40, deadline=None)
@given(
    exponent=st.integers(-12, 12),
    kind=st.sampled_from(["bandit", "constant", "outlier"]),
    algo=st.sampled_from(["reinforce-optimal", "reinforce-mean", "enac"]),
    sde=st.booleans(),
    seed=st.integers(0, 2**16),
)
def test_numerics_under_scaled_constant_and_outlier_returns(exponent, kind, algo, sde, seed):
    # smallest batches allowed on a 1-parameter controller with one learned log-std: N = 2 for
    # REINFORCE, N = dim(psi) + 1 = 4 for eNAC; raw gradients up to scale 1, standardised returns above
    scale = 10.0**exponent

    class Scaled:
        def run(self, policy, n, rng):
            ep = Bandit([1.0], steps=3, random_length=True).run(policy, n, rng)
            rewards = scale * ep.rewards
            if kind == "constant":  # every episode returns exactly `scale`
                rewards = np.zeros_like(rewards)
                rewards[:, 0] = scale
            if kind == "outlier":
                rewards[0, 0] -= 1e12 * scale
            return _episodes(ep.observations, ep.actions, rewards, ep.alive, rewards.sum(1))

    explorer = StateDependentExploration(1, 1, 0.5) if sde else GaussianActionNoise(1, 0.5)
    options = {
        "learn_exploration": True,
        "max_exploration_change": 0.5,
        "normalize": "standardize-returns" if exponent > 0 else "none",
    }
    if algo == "enac":
        learner = StepENAC(_Linear(1), np.zeros(1), explorer, n_episodes=4, learning_rate=0.01, **options)
    else:
        learner = StepREINFORCE(
            _Linear(1), np.zeros(1), explorer, n_episodes=2, learning_rate=0.01, baseline=algo.split("-")[1], **options
        )
    rng = np.random.default_rng(seed)
    for _ in range(5):
        iterate(learner, Scaled(), rng)
        assert np.all(np.isfinite(learner.mean)) and np.all(np.isfinite(learner.last_gradient))
        assert np.all(learner.std >= learner.config.exploration_std_min) and np.all(np.isfinite(learner.std))
        if kind == "constant":
            np.testing.assert_allclose(learner.last_gradient, 0.0, atol=1e-6)


# ---- cart-pole integration (needs policysearch.tasks.cartpole and primitives.controllers) ------
def test_cartpole_integration_enac_with_pybrain_defaults_balances():
    # PyBrain cart_enac.py settings: eNAC, alpha 0.1, 50 episodes per update, Gaussian noise
    # sigma = expln(0) = 1, linear controller without bias. Stated: from theta = 0 (return ~ -380)
    # the greedy controller after 40 updates (2000 episodes) balances >= 90 % of 200 fresh starts
    # (measured 95.5-100 % over seeds 0-7).
    from policysearch.policies.controllers import LinearController
    from policysearch.tasks.cartpole import CartPoleBalance

    task, controller = CartPoleBalance(), LinearController(4, 1, bias=False)
    rng = np.random.default_rng(0)
    learner = StepENAC(controller, np.zeros(4), GaussianActionNoise(1))
    history = [iterate(learner, task, rng).mean() for _ in range(40)]
    greedy = task.run(lambda obs, t: controller(learner.mean, obs), 200, rng)
    assert history[0] < -300 and np.mean(history[-5:]) > np.mean(history[:5]) + 100
    assert np.mean(greedy.returns >= -200) >= 0.9


def test_episodes_are_checked_once_and_the_checked_arrays_are_read_only():
    import pickle

    from policysearch.tasks.base import check_episodes

    alive = np.array([[True, True, False], [True, False, False]])
    obs = np.where(alive[..., None], 1.0, np.nan)  # garbage after the end is zeroed, not an error
    episodes = _episodes(obs, np.ones((2, 3, 1)), np.ones((2, 3)), alive, np.array([2.0, 1.0]))
    first = check_episodes(episodes)
    assert all(a is b for a, b in zip(check_episodes(episodes, 2), first))  # the same checked arrays
    assert np.array_equal(first[0], np.where(alive[..., None], 1.0, 0.0)) and np.array_equal(first[2][1], [1, 0, 0])
    with pytest.raises(ValueError, match="read-only"):
        first[0][0, 0, 0] = 5.0  # a caller cannot change what the next one sees
    with pytest.raises(ValueError, match=r"observations must have shape \(3, T, O\)"):
        check_episodes(episodes, 3)  # the count is checked on every call
    restored = pickle.loads(pickle.dumps(episodes))  # the cache is not part of the pickled state
    assert "_checked" not in restored.__dict__ and np.array_equal(check_episodes(restored)[0], first[0])
