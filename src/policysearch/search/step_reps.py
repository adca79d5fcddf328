"""Step-based (infinite-horizon) REPS ([PMA10]; [TH] §3.2 algorithm box) over a linear-Gaussian policy.

From transitions ``(s_i, a_i, r_i, s'_i)`` pooled over episodes, REPS bounds the relative entropy
between the new and the old state-action distribution by ``epsilon`` while keeping the state
distribution stationary under the features ``phi(s)``. Its dual ([PMA10] eq. 8) is

    g(eta, v) = eta epsilon + eta log( (1/N) sum_i exp(delta_v(i) / eta) ),
    delta_v(i) = r_i + v^T (phi(s'_i) - phi(s_i))                      (sample Bellman error),

minimised over ``eta > 0`` and ``v`` (``v^T phi`` acts as a value function). The transitions are
re-weighted by ``w_i ∝ exp(delta_v(i) / eta)`` and the policy ``a ~ N(K phi_pi(s) + k, Sigma)``
is fitted to them by weighted maximum likelihood ([TH] eq. 2.14-2.15 with state features: weighted
least squares for ``[K k]``, the weighted residual covariance for ``Sigma``).

Episodic data are not stationary: episodes end. As in ``sparisi/mips`` (``RUN_REPSavg``), the
next state's features are mixed with the mean start features, ``(1 - p) phi(s') + p mean phi(s_0)``,
with the reset probability ``p = 1 / T`` (``T`` the horizon), and a transition that ends an
episode (a failure, or the time limit when the task does not report the last state) moves to
``mean phi(s_0)``. A discount ``gamma < 1`` is a restart with probability ``1 - gamma``, so it
enters the same mixture. Rewards are divided by their standard deviation and features
standardised before the dual, which gets a small L2 term ``kappa/2 ||v||^2``; each iteration
starts from the previous solution.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_limits

from policysearch._validation import as_float_array, check_choice, check_int, check_positive
from policysearch.errors import NonFiniteError
from policysearch.policies.controllers import LinearController
from policysearch.policies.explorers import CorrelatedActionNoise
from policysearch.policies.stochastic import StochasticPolicy
from policysearch.search.base import resolve_config
from policysearch.search.baselines import normalize_returns
from policysearch.search.lbfgsb import lbfgsb
from policysearch.search.step_based import learner_state
from policysearch.search.reps import kl_and_weights, logsumexp, root_in_log_eta
from policysearch.tasks.base import check_episodes

VALUE_FEATURES = ("linear", "squares", "quadratic")
_TRANSITION_FIELDS = ("observations", "actions", "rewards", "next_observations", "ends", "start_observations")


def value_features(observations, kind: str = "quadratic") -> np.ndarray:
    """Value features ``(M, F)`` of observations ``(M, O)``, no constant (it cancels in ``phi(s') - phi(s)``).

    ``"linear"``: ``s``; ``"squares"``: ``[s, s**2]``; ``"quadratic"``: ``s`` and every product
    ``s_i s_j`` with ``i <= j`` (``F = O + O (O + 1) / 2``).
    """
    check_choice("value_features", kind, VALUE_FEATURES)
    obs = np.asarray(observations, dtype=float)
    if kind == "linear":
        return obs
    if kind == "squares":
        return np.hstack([obs, obs**2])
    i, j = np.triu_indices(obs.shape[1])
    return np.hstack([obs, obs[:, i] * obs[:, j]])


@dataclass(frozen=True)
class Transitions:
    """The steps of a batch of episodes as transitions; ``M`` steps, ``N`` episodes."""

    observations: np.ndarray  # (M, O) state before the action
    actions: np.ndarray  # (M, A)
    rewards: np.ndarray  # (M,)
    next_observations: np.ndarray  # (M, O) the next state (0 where ``ends``)
    ends: np.ndarray  # (M,) bool: the episode ended here (failure, or an unreported last state)
    start_observations: np.ndarray  # (N, O) each episode's first state

    @classmethod
    def from_episodes(cls, episodes) -> "Transitions":
        """Every step taken in ``Episodes``; the last step of a survived episode continues to
        ``episodes.info["final_observations"] (N, O)`` when the task reports it."""
        obs, actions, rewards, alive = check_episodes(episodes)
        n, horizon = alive.shape
        taken = np.argwhere(alive)  # (M, 2) in (episode, step) order
        ep, t = taken[:, 0], taken[:, 1]
        following = np.zeros_like(alive)
        following[:, :-1] = alive[:, 1:]
        has_next = following[ep, t]
        next_obs = np.zeros((len(ep), obs.shape[2]))
        next_obs[has_next] = obs[ep[has_next], t[has_next] + 1]
        final = np.asarray(episodes.info.get("final_observations", np.full((n, obs.shape[2]), np.nan)), dtype=float)
        if final.shape != (n, obs.shape[2]):
            raise ValueError(f"info['final_observations'] must have shape ({n}, {obs.shape[2]}), got {final.shape}")
        last = ~has_next & np.asarray(episodes.truncated)[ep] & np.all(np.isfinite(final[ep]), axis=1)
        next_obs[last] = final[ep[last]]
        return cls(obs[alive], actions[alive], rewards[alive], next_obs, ~has_next & ~last, obs[:, 0].copy())

    @classmethod
    def pooled(cls, batches: list["Transitions"]) -> "Transitions":
        return cls(*(np.concatenate([getattr(b, f) for b in batches]) for f in _TRANSITION_FIELDS))

    def as_dict(self) -> dict:
        return {f: getattr(self, f) for f in _TRANSITION_FIELDS}

    @classmethod
    def from_dict(cls, data: dict) -> "Transitions":
        return cls(*(np.asarray(data[f], dtype=bool if f == "ends" else float) for f in _TRANSITION_FIELDS))


def bellman_features(transitions: Transitions, kind: str, reset_probability: float, discount: float = 1.0):
    """``(phi(s) (M, F), phi_next (M, F))`` with the reset treatment of the module docstring."""
    phi = value_features(transitions.observations, kind)
    start = value_features(transitions.start_observations, kind).mean(axis=0)
    stay = (1.0 - reset_probability) * discount  # probability that s' follows s (else: a restart)
    phi_next = stay * value_features(transitions.next_observations, kind) + (1.0 - stay) * start
    phi_next[transitions.ends] = start
    return phi, phi_next


@dataclass(frozen=True)
class DualSolution:
    """The minimiser of the step-based REPS dual and the transition weights it gives."""

    weights: np.ndarray  # (M,) normalised, sum 1
    eta: float  # temperature (in the units of the rewards given to the dual)
    v: np.ndarray  # (F,) value-function weights
    kl: float  # KL(weights || uniform): epsilon unless eta == eta_min
    dual: float  # g(eta, v), including the L2 term


def step_reps_dual(features, next_features, rewards, epsilon: float, *, l2: float = 0.0, eta_min: float = 1e-8,
                   start: tuple[float, np.ndarray] | None = None) -> DualSolution:
    """Minimise ``g(eta, v) + l2/2 ||v||^2`` ([PMA10] eq. 8; gradient as [TH] §3.2) for one batch.

    Args:
        features, next_features: ``phi(s_i)`` and ``phi(s'_i)``, ``(M, F)``.
        rewards: ``(M,)``.
        epsilon: the relative-entropy bound (> 0).
        l2: ``kappa`` of the L2 term on ``v`` (>= 0).
        start: ``(eta, v)`` to start from (the previous iteration's); default ``(1, 0)``.

    The joint problem is solved by L-BFGS-B in ``(log eta, v)``; then ``eta`` is set so that the
    weights meet ``KL = epsilon`` exactly for that ``v`` (``g`` is convex in ``eta``).
    """
    phi, phi_next = np.asarray(features, dtype=float), np.asarray(next_features, dtype=float)
    r = np.asarray(rewards, dtype=float)
    if phi.ndim != 2 or phi_next.shape != phi.shape or r.shape != (phi.shape[0],) or r.size == 0:
        raise ValueError(f"features and next_features must be (M, F) and rewards (M,), got {phi.shape}, "
                         f"{phi_next.shape}, {r.shape}")
    if not (np.all(np.isfinite(phi)) and np.all(np.isfinite(phi_next)) and np.all(np.isfinite(r))):
        raise NonFiniteError("step-based REPS got non-finite rewards or features",
                             "check the task's rewards and observations")
    epsilon, eta_min = check_positive("epsilon", epsilon), check_positive("eta_min", eta_min)
    diff = phi_next - phi
    log_n = np.log(r.size)

    def value(x):
        t, v = x[0], x[1:]
        eta = float(np.exp(t))
        delta = r + np.einsum("mf,f->m", diff, v)
        top = float(delta.max())
        a = (delta - top) / eta
        log_mean_z = logsumexp(a) - log_n
        p = np.exp(a - logsumexp(a))
        g = eta * epsilon + top + eta * log_mean_z + 0.5 * l2 * float(v @ v)
        d_eta = epsilon + log_mean_z - float(p @ a)  # [TH] §3.2: eps + log mean Z + max/eta - sum p delta / eta
        return g, np.concatenate([[eta * d_eta], np.einsum("m,mf->f", p, diff) + l2 * v])

    cold = (0.0, np.zeros(phi.shape[1]))
    starts = [cold]
    if start is not None:
        eta0, v0 = float(start[0]), np.asarray(start[1], float)
        if np.isfinite(eta0) and eta0 > 0 and v0.shape == cold[1].shape and np.all(np.isfinite(v0)):
            starts.insert(0, (np.log(max(eta0, eta_min)), v0))
    bounds = [(np.log(eta_min), None)] + [(None, None)] * phi.shape[1]
    t_max = np.log(1e12)  # beyond this eta the weights are uniform to 1e-12: the optimiser ran away
    t, v = 0.0, cold[1]  # if every start fails: no value function, the rewards' own weights
    for t0, v0 in starts:  # a warm start that fails (L-BFGS-B stepping log eta off to 1e3) falls back to a cold one
        with threadpool_limits(limits=1, user_api="blas"):  # L-BFGS-B's steps differ in the last bits with BLAS threads
            with np.errstate(over="ignore", invalid="ignore"):
                x = lbfgsb(value, np.concatenate([[t0], v0]), bounds, ftol=1e-15, gtol=1e-11, maxiter=5000, maxcor=30)
        if np.all(np.isfinite(x)) and x[0] <= t_max:
            t, v = float(x[0]), x[1:]
            break
    delta = r + np.einsum("mf,f->m", diff, v)
    shifted = delta - delta.max()
    # g is convex in eta with g'(eta) = epsilon - KL: its root makes the bound hold exactly for this v
    eta = root_in_log_eta(lambda e: epsilon - kl_and_weights(shifted / e)[0], eta_min, start=float(np.exp(t)))
    kl, w = kl_and_weights(shifted / eta)
    return DualSolution(w, eta, v, kl, float(value(np.concatenate([[np.log(eta)], v]))[0]))


def weighted_linear_gaussian(policy_features, actions, weights, ridge: float = 0.0):
    """Weighted ML fit of ``a ~ N(X^T f, Sigma)``: ``X = (F^T D F + ridge I)^-1 F^T D A`` ([TH] eq. 2.14-2.15).

    ``policy_features (M, P)``, ``actions (M, A)``, ``weights (M,)`` (normalised). Returns
    ``(X (P, A), Sigma (A, A))``; ``ridge`` is relative to the mean diagonal of ``F^T D F``.
    """
    f, a, w = np.asarray(policy_features, float), np.asarray(actions, float), np.asarray(weights, float)
    # einsum, not BLAS, for the sums over M: their order, and so the bits, must not depend on BLAS threads
    gram = np.einsum("mi,m,mj->ij", f, w, f)
    lam = ridge * float(np.mean(np.diag(gram)))
    coef = np.linalg.solve(gram + lam * np.eye(f.shape[1]), np.einsum("mi,m,ma->ia", f, w, a))
    resid = a - np.einsum("mi,ia->ma", f, coef)
    cov = np.einsum("ma,m,mb->ab", resid, w, resid) / w.sum()
    return coef, 0.5 * (cov + cov.T)


def _standardize(phi, phi_next) -> tuple[np.ndarray, np.ndarray]:
    both = np.vstack([phi, phi_next])
    mean, scale = both.mean(axis=0), both.std(axis=0)
    keep = scale > 1e-12 * max(1.0, float(np.abs(both).max(initial=0.0)))
    scale = np.where(keep, scale, 1.0)
    return np.where(keep, (phi - mean) / scale, 0.0), np.where(keep, (phi_next - mean) / scale, 0.0)


@dataclass(frozen=True)
class StepREPSConfig:
    """Hyperparameters of ``StepREPS``."""

    epsilon: float = 0.1  # [TH] step-based: 0.1 chosen of {0.01, 0.1, 1}
    n_episodes: int = 50  # [TH]: 50 episodes per iteration (40 in its 2-D experiment)
    reuse_iterations: int = 0  # [TH]: only the current iteration's transitions were best; k pools the last k
    discount: float = 1.0  # 1: average reward ([PMA10]); gamma < 1 restarts with probability 1 - gamma
    reset_probability: float | None = None  # None: 1 / horizon, as sparisi/mips RUN_REPSavg
    value_features: str = "quadratic"  # "linear", "squares" ([s, s^2]) or "quadratic" (all products)
    standardize: bool = True  # rewards / std, features to zero mean and unit std before the dual
    l2: float = 1e-6  # kappa of kappa/2 ||v||^2: keeps v bounded when phi(s') - phi(s) is nearly collinear
    policy_ridge: float = 1e-8  # relative ridge of the weighted least squares for [K k]
    regularization: float = 1e-8  # relative lambda: lambda * tr(Sigma_old) / A added to diag(Sigma')
    eta_min: float = 1e-8  # bolero min_eta

    def __post_init__(self) -> None:
        check_positive("epsilon", self.epsilon)
        check_int("n_episodes", self.n_episodes, 2)
        check_int("reuse_iterations", self.reuse_iterations, 0)
        for name in ("discount",) + (("reset_probability",) if self.reset_probability is not None else ()):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be a number in [0, 1], got {value!r}")
        if self.discount == 0.0:
            raise ValueError("discount must be in (0, 1], got 0")
        check_choice("value_features", self.value_features, VALUE_FEATURES)
        if not isinstance(self.standardize, bool):
            raise ValueError(f"standardize must be True or False, got {self.standardize!r}")
        for name in ("l2", "policy_ridge", "regularization"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not value >= 0:
                raise ValueError(f"{name} must be a number >= 0, got {value!r}")
        check_positive("eta_min", self.eta_min)


class StepREPS:
    """Ask/tell step-based REPS (the ``StepLearner`` protocol) over a linear controller.

    The policy is ``a ~ N(K phi_pi(s) + k, Sigma)``: ``controller`` (a ``LinearController``;
    ``phi_pi(s) = s``, with ``k`` when it has a bias) gives the mean, a ``CorrelatedActionNoise``
    the covariance. ``tell`` re-weights the transitions of the last ``1 + reuse_iterations``
    batches by the dual's weights and refits both.

    Args:
        controller: ``LinearController``.
        initial_params: ``(controller.n_params,)``.
        explorer: ``CorrelatedActionNoise`` (a ``GaussianActionNoise`` is turned into one with its std).
        config: ``StepREPSConfig``; keyword overrides are accepted too.
    """

    Config = StepREPSConfig
    default_exploration = "correlated"

    def __init__(self, controller, initial_params, explorer, config: StepREPSConfig | None = None, **overrides) -> None:
        self.config = resolve_config(StepREPSConfig, config, overrides)
        if not isinstance(controller, LinearController):
            raise ValueError(f"StepREPS fits a linear-Gaussian policy: controller must be a LinearController, "
                             f"got {controller!r}")
        expected = f"{controller.n_params} finite numbers (controller.n_params)"
        params = as_float_array("initial_params", initial_params, expected)
        if params.shape != (controller.n_params,) or not np.all(np.isfinite(params)):
            raise ValueError(f"initial_params must be {expected}, got shape {params.shape}")
        if not isinstance(explorer, CorrelatedActionNoise):
            explorer = CorrelatedActionNoise(controller.n_outputs, std=explorer.std)
        if explorer.n_actions != controller.n_outputs:
            raise ValueError(f"explorer has {explorer.n_actions} actions, the controller {controller.n_outputs}")
        self.controller, self.explorer, self._params = controller, explorer, params
        self.n_episodes = self.config.n_episodes
        self.iteration = 0
        self._history: list[Transitions] = []  # the last reuse_iterations batches, newest first
        self._start: tuple[float, np.ndarray] | None = None  # warm start of the dual
        self.last_eta: float | None = None
        self.last_kl: float | None = None

    @property
    def mean(self) -> np.ndarray:
        """Controller parameters ``(P,)``: ``K`` row-major ``(A, O)``, then ``k``."""
        return self._params.copy()

    @property
    def std(self) -> np.ndarray:
        """Action standard deviations ``sqrt(diag Sigma)`` ``(A,)``."""
        return self.explorer.std.copy()

    def ask(self, rng: np.random.Generator) -> StochasticPolicy:
        """The policy for the next ``n_episodes`` episodes; it draws from ``rng``."""
        return StochasticPolicy(self.controller, self._params, self.explorer, self.n_episodes, rng)

    def _policy_features(self, observations: np.ndarray) -> np.ndarray:
        ones = np.ones((len(observations), 1))
        return np.hstack([observations, ones]) if self.controller.bias else observations

    def tell(self, episodes) -> None:
        """Update from the ``Episodes`` of the policy ``ask`` gave (``n_episodes`` of them)."""
        check_episodes(episodes, self.n_episodes)
        cfg = self.config
        batch = Transitions.from_episodes(episodes)
        data = Transitions.pooled([batch] + self._history)
        reset = cfg.reset_probability if cfg.reset_probability is not None else 1.0 / episodes.alive.shape[1]
        phi, phi_next = bellman_features(data, cfg.value_features, reset, cfg.discount)
        rewards = data.rewards
        if cfg.standardize:
            phi, phi_next = _standardize(phi, phi_next)
            rewards = normalize_returns("standardize-returns", rewards)
        solution = step_reps_dual(phi, phi_next, rewards, cfg.epsilon, l2=cfg.l2, eta_min=cfg.eta_min, start=self._start)
        coef, cov = weighted_linear_gaussian(self._policy_features(data.observations), data.actions, solution.weights,
                                             cfg.policy_ridge)
        cov += cfg.regularization * np.trace(self.explorer.covariance) / cov.shape[0] * np.eye(cov.shape[0])
        n_obs = self.controller.n_inputs
        params = np.concatenate([coef[:n_obs].T.ravel(), coef[n_obs:].ravel()])  # LinearController layout
        if not (np.all(np.isfinite(params)) and np.all(np.isfinite(cov))):
            raise NonFiniteError("StepREPS produced non-finite policy parameters", "raise regularization or epsilon")
        self.explorer.set_covariance(cov)
        self._params = params
        if cfg.reuse_iterations > 0:
            self._history = [batch] + self._history[: cfg.reuse_iterations - 1]
        self._start = (solution.eta, solution.v)
        self.last_eta, self.last_kl, self.last_weights = solution.eta, solution.kl, solution.weights
        self.iteration += 1

    def state_dict(self) -> dict:
        return {
            **learner_state(self),
            "history": [t.as_dict() for t in self._history],
            "start": None if self._start is None else [self._start[0], self._start[1].copy()],
            "last_eta": self.last_eta,
            "last_kl": self.last_kl,
        }

    @classmethod
    def from_state_dict(cls, state: dict, controller) -> "StepREPS":
        """Rebuild from ``state_dict()`` (plain data allowed); the controller is passed in again."""
        explorer = CorrelatedActionNoise.from_state_dict(state["explorer"])
        learner = cls(controller, np.asarray(state["params"], dtype=float), explorer, StepREPSConfig(**state["config"]))
        learner.iteration = int(state["iteration"])
        learner._history = [Transitions.from_dict(t) for t in state["history"]]
        start = state["start"]
        learner._start = None if start is None else (float(start[0]), np.asarray(start[1], dtype=float))
        learner.last_eta, learner.last_kl = state["last_eta"], state["last_kl"]
        return learner
