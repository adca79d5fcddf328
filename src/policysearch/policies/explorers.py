"""Explorers: what makes a deterministic controller ``f(s; theta)`` a stochastic policy, by
perturbing its actions, with the log-likelihood scores that step-based learners need.

* ``GaussianActionNoise``: ``a_t = f(s_t) + eps_t``, ``eps_t ~ N(0, sigma^2)`` i.i.d. ([RS10] eq. 2, 7-9);
* ``HeldActionNoise``: the same, but ``eps`` is redrawn with probability ``p`` per step and
  held otherwise ([RS10] Fig. 6);
* ``StateDependentExploration``: ``a = f(s) + Theta_hat s`` with ``Theta_hat_ji ~ N(0, sigma_hat_ji^2)``
  drawn once per episode (SDE, [RFS08]; [RS10] eq. 24-27);
* ``CorrelatedActionNoise``: i.i.d. noise with a full covariance that a learner sets (step-based REPS).

Each explorer returns the per-step score with respect to the mean action, ``d log pi / d f``
``(N, T, A)``, which ``StochasticPolicy.scores`` chains through ``controller.jacobian``
(``(M, A, P)``) into ``grad_theta log pi``, and the episode-summed score with respect to its own
parameters, which are always the *logs* of its standard deviations (so additive updates keep them
positive).

Held noise and SDE share one draw across several steps. Their per-step Gaussian scores ([RS10]
eq. 7-9, 24-27), summed over the episode as if the steps were independent, are not the score of
the episode's actions: with SDE on a T-step bandit the REINFORCE estimate is ``1 + (T - 1) / O``
times the true gradient. Both explorers therefore also offer ``score="exact"``, the gradient of
the log-likelihood of the episode's actions (a degenerate Gaussian on the span the one draw can
reach). It is SDE's default; held noise keeps PyBrain's every-step score by default.

To add an explorer: a class with ``n_actions``, ``params``/``set_params`` (log-stds), ``std``,
``begin(rng, n_episodes)``, ``perturb(rng, mean_actions, obs, t)``, ``score(obs, actions,
mean_actions, alive, weights)`` and ``state_dict``/``from_state_dict``, registered in ``EXPLORERS``
(and by name in ``experiments/registry.py``); every step-based learner can then use it.
"""

from __future__ import annotations

import numbers

import numpy as np

from policysearch._validation import check_choice, check_int, check_std

VARIANCE_FLOOR = 1e-12  # guard sigma_j^2(s) >= 1e-12 (a zero state means zero exploration)
PYBRAIN_NORMAL_STD = 1.0  # PyBrain NormalExplorer(sigma=0.): expln(0) = 1
PYBRAIN_SDE_STD = float(np.exp(-2.0))  # PyBrain StateDependentExplorer(sigma=-2.): expln(-2) = e^-2 ~ 0.135
EXACT_RANK_RTOL = 1e-10  # exact SDE score: state directions below this share of the largest singular value are unseen
HELD_SCORES = ("every-step", "resampling", "exact")
SDE_SCORES = ("exact", "per-step")


def _positive_std(std, shape: tuple[int, ...]) -> np.ndarray:
    if len(shape) == 2:
        try:
            per_action = np.shape(std) == shape[:1]
        except ValueError:  # ragged nested lists: check_std names the problem
            per_action = False
        if per_action:  # one std per action, shared by all inputs (PyBrain's SDE shape)
            return np.array(np.broadcast_to(check_std(std, shape[:1])[:, None], shape))
    return check_std(std, shape, broadcast=True)


def _check_rows(name: str, value, width: int, n: int | None = None) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != width or (n is not None and arr.shape[0] != n):
        rows = "N" if n is None else str(n)
        raise ValueError(f"{name} must have shape ({rows}, {width}), got {arr.shape}")
    return arr


def _weights(alive, weights) -> np.ndarray:
    alive = np.asarray(alive, dtype=bool)
    return alive.astype(float) if weights is None else np.where(alive, np.asarray(weights, dtype=float), 0.0)


class GaussianActionNoise:
    """``a_t = f(s_t) + sigma * z_t``, ``z_t ~ N(0, I)`` i.i.d. per step ([RS10] eq. 2).

    Args:
        n_actions: action dimension ``A``.
        std: initial ``sigma``, scalar or ``(A,)``; ``params`` is ``log sigma (A,)``.
    """

    def __init__(self, n_actions: int = 1, std=PYBRAIN_NORMAL_STD) -> None:
        check_int("n_actions", n_actions, 1)
        self.n_actions = int(n_actions)
        self.set_params(np.log(_positive_std(std, (self.n_actions,))))

    @property
    def n_params(self) -> int:
        return self._log_std.size

    @property
    def params(self) -> np.ndarray:
        return self._log_std.ravel().copy()

    def set_params(self, params) -> None:
        params = np.asarray(params, dtype=float)
        shape = getattr(self, "_log_std", params).shape
        if params.size != int(np.prod(shape)) or not np.all(np.isfinite(params)):
            raise ValueError(f"exploration params must be {int(np.prod(shape))} finite log-stds, got {params!r}")
        self._log_std = params.reshape(shape).copy()

    @property
    def std(self) -> np.ndarray:
        return np.exp(self._log_std)

    def begin(self, rng: np.random.Generator, n_episodes: int) -> None:
        """Start ``n_episodes`` episodes (i.i.d. noise needs no per-episode draws)."""

    def perturb(self, rng: np.random.Generator, mean_actions, obs, t: int) -> np.ndarray:
        """Explorative actions ``(N, A)`` around the controller outputs ``mean_actions (N, A)``."""
        mean_actions = _check_rows("mean_actions", mean_actions, self.n_actions)
        return mean_actions + self.std * rng.standard_normal(mean_actions.shape)

    def score(self, obs, actions, mean_actions, alive, weights=None) -> tuple[np.ndarray, np.ndarray]:
        """Scores of the actions ``(N, T, A)``; ``weights (N, T)`` (default: ``alive``) scale each step.

        Returns ``d log pi_t / d f_t`` per step ``(N, T, A)`` and ``sum_t w_t d log pi_t / d log sigma``
        ``(N, A)``: eq. 7-9 of [RS10], ``((a - f)^2 - sigma^2) / sigma^3`` times ``sigma`` for log sigma.
        """
        w = self._step_weights(alive, weights)
        diff, var = np.asarray(actions) - np.asarray(mean_actions), self.std**2
        score_mean = w[..., None] * diff / var
        score_log_std = np.einsum("nt,nta->na", w, diff**2 / var - 1.0)
        return score_mean, score_log_std

    def _step_weights(self, alive, weights) -> np.ndarray:
        return _weights(alive, weights)

    def _kwargs(self) -> dict:
        return {"n_actions": self.n_actions}

    def state_dict(self) -> dict:
        return {"type": type(self).__name__, "kwargs": self._kwargs(), "params": self.params}

    @classmethod
    def from_state_dict(cls, state: dict):
        explorer = cls(**state["kwargs"])
        explorer.set_params(np.asarray(state["params"], dtype=float))
        return explorer


class HeldActionNoise(GaussianActionNoise):
    """Gaussian action noise redrawn with probability ``p`` per step, else held ([RS10] Fig. 6).

    ``score`` chooses which log-likelihood the learner differentiates:

    * ``"every-step"`` (the default): every step contributes the Gaussian score ([RS10] eq. 7-9) of
      its held noise, as if each step had drawn it afresh. It is what PyBrain's REINFORCE with a
      noise-holding explorer computes, which the pole-balancing preset reproduces, so it stays the
      default (the preset's numbers are unchanged);
    * ``"resampling"``: only the steps that drew fresh noise contribute
      (``score_only_at_resampling=True`` is the older spelling and still works);
    * ``"exact"``: the score of the episode's actions. A segment of ``L`` held steps is one draw
      ``eps``, so each step's mean score is ``(a_t - f_t) / (sigma^2 L)`` and each segment adds
      ``(eps / sigma)^2 - 1`` to the log-sigma score once. Only ``alive`` counts (see
      ``score``). Exact for mean changes that are constant over a segment; a controller whose
      output changes within a segment moves the held actions in a way no likelihood ratio sees
      (on the i.i.d.-context bandit of the tests the theta estimate is ``E[#segments] / T`` times
      the true gradient, the log-sigma estimate is unbiased).

    ``p = 1`` with ``"every-step"`` or ``"resampling"`` is ``GaussianActionNoise`` draw for draw,
    and with ``"exact"`` the same scores.
    """

    def __init__(self, n_actions: int = 1, std=PYBRAIN_NORMAL_STD, p: float = 0.25,
                 score_only_at_resampling: bool = False, score: str | None = None) -> None:
        # default p = 0.25: [RS10] Fig. 6, as fast as 0.125 and the faster of the tried {1, .5, .25, .125}
        if isinstance(p, bool) or not isinstance(p, numbers.Real) or not 0.0 < float(p) <= 1.0:
            raise ValueError(f"p (perturbation probability) must be a number in (0, 1], got {p!r}")
        if not isinstance(score_only_at_resampling, (bool, np.bool_)):
            raise ValueError(f"score_only_at_resampling must be True or False, got {score_only_at_resampling!r}")
        if score is None:  # None: the older boolean decides (old checkpoints carry only that)
            score = "resampling" if score_only_at_resampling else "every-step"
        check_choice("score", score, HELD_SCORES)
        if score_only_at_resampling and score != "resampling":
            raise ValueError(f"score_only_at_resampling=True means score='resampling', got score={score!r}")
        super().__init__(n_actions, std)
        self.p, self.score_kind = float(p), score
        self._held, self._resampled = None, []

    @property
    def score_only_at_resampling(self) -> bool:
        return self.score_kind == "resampling"

    def __getstate__(self) -> dict:
        # the held noise and resampling marks are one rollout's scratch, which the next rollout
        # restarts: left out (as state_dict leaves them out), they no longer make a pickled job
        # (each round of a processes run, both ways) ten times its size
        return {**self.__dict__, "_held": None, "_resampled": []}

    def begin(self, rng: np.random.Generator, n_episodes: int) -> None:
        self._held, self._resampled = None, []

    def perturb(self, rng: np.random.Generator, mean_actions, obs, t: int) -> np.ndarray:
        mean_actions = _check_rows("mean_actions", mean_actions, self.n_actions)
        n = mean_actions.shape[0]
        if t == 0 or self._held is None or self._held.shape != mean_actions.shape:
            self._held, self._resampled, fresh_rows = None, [], np.ones(n, dtype=bool)
        else:  # no uniform draw at p = 1, so the stream equals GaussianActionNoise's
            fresh_rows = np.ones(n, dtype=bool) if self.p == 1.0 else rng.random(n) < self.p
        fresh = rng.standard_normal(mean_actions.shape)
        self._held = fresh if self._held is None else np.where(fresh_rows[:, None], fresh, self._held)
        self._resampled.append(fresh_rows)
        return mean_actions + self.std * self._held

    def score(self, obs, actions, mean_actions, alive, weights=None) -> tuple[np.ndarray, np.ndarray]:
        """As ``GaussianActionNoise.score``, ``(N, T, A)`` and ``(N, A)``, with the steps weighted as
        ``score`` says. With ``"exact"`` the ``weights`` are ignored (a discount ``gamma^t`` has no
        meaning within one draw): only ``alive`` says which steps were taken.
        """
        return super().score(obs, actions, mean_actions, alive, weights)

    def _step_weights(self, alive, weights) -> np.ndarray:
        if self.score_kind == "every-step":
            return _weights(alive, weights)
        alive = np.asarray(alive, dtype=bool)
        n, steps = alive.shape
        if not self._resampled or self._resampled[0].shape[0] != n or len(self._resampled) > steps:
            raise ValueError(f"score={self.score_kind!r} needs score() right after a rollout of the same episodes")
        resampled = np.zeros((n, steps), dtype=bool)
        resampled[:, : len(self._resampled)] = np.stack(self._resampled, axis=1)
        if self.score_kind == "resampling":
            return _weights(alive, weights) * resampled
        if np.any(alive[:, len(self._resampled) :]):
            raise ValueError("score='exact' needs score() right after a rollout of the same episodes")
        # a segment starts where fresh noise was drawn; each of its L alive steps weighs 1/L
        segment = np.cumsum(resampled, axis=1) + steps * np.arange(n)[:, None]
        length = np.bincount(segment[alive], minlength=n * steps + steps + 1)[segment]
        return np.where(alive, 1.0 / np.maximum(length, 1), 0.0)

    def _kwargs(self) -> dict:
        return {"n_actions": self.n_actions, "p": self.p, "score": self.score_kind}


class StateDependentExploration(GaussianActionNoise):
    """SDE: ``a = f(s) + Theta_hat s`` with ``Theta_hat_ji ~ N(0, sigma_hat_ji^2)`` per episode ([RFS08]; [RS10] eq. 24).

    ``score`` chooses which log-likelihood the learner differentiates:

    * ``"exact"`` (the default): the episode's actions, the one draw ``Theta_hat`` seen through the
      episode's states (see ``score``). For a controller whose mean changes lie in the span of
      the SDE inputs (a linear controller on the same inputs) the chained score is PGPE's
      ``Theta_hat / sigma_hat^2`` and REINFORCE's estimate is unbiased. For other controllers the
      part of a mean change outside that span moves actions the earlier steps already determine,
      which no likelihood ratio sees;
    * ``"per-step"``: [RS10] eq. 25-27, each step's Gaussian score given its state, summed as if
      the steps were independent: it over-counts (``1 + (T - 1) / O`` times the gradient on the
      T-step bandit of the tests). With it REINFORCE+SDE on the cart-pole with the default learning
      rates blew its weights up to ``|w| ~ 100-760`` (max ``|w|`` 640-2600 in 80 updates, seeds 0-2;
      13-60 with ``"exact"``), so it is no longer the default.

    A state dict without ``score`` (saved before the option existed) loads as ``"per-step"``,
    the score it was computed with.

    Args:
        n_inputs: state (observation) dimension ``O``; add a constant input for a bias term.
        n_actions: action dimension ``A``.
        std: initial ``sigma_hat``: scalar, ``(A,)`` (one per action) or ``(A, O)``; ``params`` is
            ``log sigma_hat`` flattened row-major, ``(A * O,)``.
        score: ``"exact"`` or ``"per-step"``.
    """

    def __init__(self, n_inputs: int = 4, n_actions: int = 1, std=PYBRAIN_SDE_STD, score: str = "exact") -> None:
        check_int("n_inputs", n_inputs, 1)
        check_int("n_actions", n_actions, 1)
        self.score_kind = check_choice("score", score, SDE_SCORES)
        self.n_inputs, self.n_actions = int(n_inputs), int(n_actions)
        self.set_params(np.log(_positive_std(std, (self.n_actions, self.n_inputs))))
        self._theta_hat = None

    def begin(self, rng: np.random.Generator, n_episodes: int) -> None:
        """Draw one exploration matrix per episode, ``(N, A, O)`` ([RS10] eq. 24)."""
        self._theta_hat = self.std * rng.standard_normal((n_episodes, self.n_actions, self.n_inputs))

    def perturb(self, rng: np.random.Generator, mean_actions, obs, t: int) -> np.ndarray:
        if self._theta_hat is None:
            raise ValueError("StateDependentExploration.perturb() before begin(): draw the episodes' matrices first")
        n = self._theta_hat.shape[0]
        mean_actions = _check_rows("mean_actions", mean_actions, self.n_actions, n)
        obs = _check_rows("obs", obs, self.n_inputs, n)
        return mean_actions + np.einsum("nao,no->na", self._theta_hat, obs)

    def score(self, obs, actions, mean_actions, alive, weights=None) -> tuple[np.ndarray, np.ndarray]:
        """Scores of the actions ``(N, T, A)``: per step w.r.t. the mean actions ``(N, T, A)`` (zero on
        steps not taken) and w.r.t. ``log sigma_hat`` per episode ``(N, A * O)``.

        ``"per-step"``: as ``GaussianActionNoise.score`` with ``sigma_j^2(s) = sum_i (s_i sigma_hat_ji)^2``
        ([RS10] eq. 25); the exploration part is ``sum_t w_t ((a_j - f_j)^2 - sigma_j^2) / sigma_j^4
        s_i^2 sigma_hat_ji`` ([RS10] eq. 27) times ``sigma_hat_ji`` (log parameterisation).

        ``"exact"``: with ``S (T_n, O)`` the episode's alive states, ``d_j = a_j - f_j = S theta_hat_j``
        is ``N(0, C_j)``, ``C_j = S diag(sigma_hat_j^2) S^T``, on the span of ``S``. The mean score is
        ``C_j^+ d_j``, for ``S`` of full column rank ``s_t^T (S^T S)^-1 theta*_j / sigma_hat_j^2`` with
        ``theta*_j = (S^T S)^-1 S^T d_j`` the draw read back; the exploration score is that of the one
        draw, ``theta*_ji^2 / sigma_hat_ji^2 - 1``. Where ``S`` lacks rank (fewer steps than inputs, an
        input that stays 0) only the directions ``S`` sees count, so an unseen ``sigma_hat_ji`` scores
        0. ``weights`` are ignored (one draw per episode; a discount ``gamma^t`` has no meaning):
        only ``alive`` says which steps were taken.
        """
        if self.score_kind == "exact":
            return self._exact_score(obs, actions, mean_actions, alive)
        w = _weights(alive, weights)
        s2 = np.asarray(obs, dtype=float) ** 2
        diff = np.asarray(actions) - np.asarray(mean_actions)
        sigma_hat = self.std
        var = np.maximum(s2 @ (sigma_hat**2).T, VARIANCE_FLOOR)  # (N, T, A)
        score_mean = w[..., None] * diff / var
        coef = w[..., None] * (diff**2 - var) / var**2
        score_sigma_hat = np.einsum("nta,nto->nao", coef, s2) * sigma_hat  # eq. 27
        return score_mean, (score_sigma_hat * sigma_hat).reshape(len(w), -1)

    def _exact_score(self, obs, actions, mean_actions, alive) -> tuple[np.ndarray, np.ndarray]:
        alive = np.asarray(alive, dtype=bool)
        states = np.where(alive[..., None], np.asarray(obs, dtype=float), 0.0)  # S, (N, T, O)
        diff = np.where(alive[..., None], np.asarray(actions, dtype=float) - np.asarray(mean_actions, dtype=float), 0.0)
        # S = U diag(sv) V^T: y = V_r^T theta_hat_j = sv^-1 U^T d_j are the draw's coordinates S sees
        u, sv, vt = np.linalg.svd(states, full_matrices=False)  # (N, T, K), (N, K), (N, K, O)
        seen = sv > EXACT_RANK_RTOL * sv[:, :1]
        inv_sv = np.where(seen, 1.0 / np.where(seen, sv, 1.0), 0.0)
        y = inv_sv[..., None] * np.einsum("ntk,nta->nka", u, diff)  # (N, K, A)
        # Cov y_j = M_j = B_j^T B_j, B_j = diag(sigma_hat_j) V_r; M^-1 = B^+ B^+T (pinv keeps B's conditioning)
        basis = np.swapaxes(vt * seen[..., None], 1, 2)  # V_r, unseen columns 0: (N, O, K)
        b_pinv = np.linalg.pinv(self.std[None, :, :, None] * basis[:, None])  # (N, A, K, O)
        m_inv = b_pinv @ np.swapaxes(b_pinv, 2, 3)  # (N, A, K, K)
        z = np.einsum("nakl,nla->nak", m_inv, y)
        score_mean = np.einsum("ntk,nk,nak->nta", u, inv_sv, z)  # C_j^+ d_j = U sv^-1 M_j^-1 y_j
        # d/d log sigma_hat of -1/2 y^T M^-1 y - 1/2 log det M; full rank: theta*^2 / sigma_hat^2 - 1
        back = np.einsum("nok,nak->nao", basis, z)  # V_r M^-1 y, = theta* / sigma_hat^2 at full rank
        diag = np.einsum("nok,nakl,nol->nao", basis, m_inv, basis)  # (V_r M^-1 V_r^T)_ii
        score_log_std = self.std**2 * (back**2 - diag)
        return score_mean, score_log_std.reshape(len(alive), -1)

    def _kwargs(self) -> dict:
        return {"n_inputs": self.n_inputs, "n_actions": self.n_actions, "score": self.score_kind}

    @classmethod
    def from_state_dict(cls, state: dict):
        # saved before `score` existed: computed with the per-step score, so resume with it
        return super().from_state_dict({**state, "kwargs": {"score": "per-step", **state["kwargs"]}})


class CorrelatedActionNoise:
    """``a_t = f(s_t) + L z_t``, ``z_t ~ N(0, I)`` i.i.d. per step, ``L L^T = Sigma`` (full covariance).

    The explorer of linear-Gaussian policies ``N(a | K phi(s) + k, Sigma)`` whose covariance a
    learner sets by weighted maximum likelihood (step-based REPS, [PMA10]; [TH] §3.2) rather than
    by gradient steps: it has no parameters of its own (``n_params = 0``) and ``set_covariance``
    replaces ``Sigma``.

    Args:
        n_actions: action dimension ``A``.
        std: initial ``Sigma = diag(std^2)``, scalar or ``(A,)``; or give ``covariance (A, A)``.
    """

    def __init__(self, n_actions: int = 1, std=PYBRAIN_NORMAL_STD, covariance=None) -> None:
        check_int("n_actions", n_actions, 1)
        self.n_actions = int(n_actions)
        if covariance is None:
            covariance = np.diag(_positive_std(std, (self.n_actions,)) ** 2)
        self.set_covariance(covariance)

    n_params = 0

    @property
    def params(self) -> np.ndarray:
        return np.zeros(0)

    def set_params(self, params) -> None:
        if np.size(params):
            raise ValueError("CorrelatedActionNoise has no gradient parameters; use set_covariance")

    def set_covariance(self, covariance) -> None:
        """Replace ``Sigma``: a symmetric positive-definite ``(A, A)`` matrix."""
        cov = np.asarray(covariance, dtype=float)
        if cov.shape != (self.n_actions, self.n_actions) or not np.all(np.isfinite(cov)):
            raise ValueError(f"covariance must be a finite ({self.n_actions}, {self.n_actions}) matrix, got {cov.shape}")
        cov = 0.5 * (cov + cov.T)
        try:
            self._chol = np.linalg.cholesky(cov)
        except np.linalg.LinAlgError:
            raise ValueError("covariance must be positive definite") from None
        self.covariance = cov

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.diag(self.covariance))

    def begin(self, rng: np.random.Generator, n_episodes: int) -> None:
        """Start ``n_episodes`` episodes (i.i.d. noise needs no per-episode draws)."""

    def perturb(self, rng: np.random.Generator, mean_actions, obs, t: int) -> np.ndarray:
        """Explorative actions ``(N, A)`` around the controller outputs ``mean_actions (N, A)``."""
        mean_actions = _check_rows("mean_actions", mean_actions, self.n_actions)
        # einsum, not BLAS: the bits must not depend on the number of BLAS threads
        return mean_actions + np.einsum("na,ba->nb", rng.standard_normal(mean_actions.shape), self._chol)

    def score(self, obs, actions, mean_actions, alive, weights=None) -> tuple[np.ndarray, np.ndarray]:
        """``d log pi_t / d f_t = Sigma^-1 (a_t - f_t)`` per step ``(N, T, A)``, and an empty ``(N, 0)``."""
        w = _weights(alive, weights)
        diff = np.asarray(actions) - np.asarray(mean_actions)
        precision_diff = np.einsum("...a,ba->...b", diff, np.linalg.inv(self.covariance))
        return w[..., None] * precision_diff, np.zeros((len(w), 0))

    def state_dict(self) -> dict:
        return {"type": type(self).__name__, "kwargs": {"n_actions": self.n_actions}, "covariance": self.covariance}

    @classmethod
    def from_state_dict(cls, state: dict):
        return cls(**state["kwargs"], covariance=np.asarray(state["covariance"], dtype=float))


EXPLORERS = {cls.__name__: cls for cls in (GaussianActionNoise, HeldActionNoise, StateDependentExploration,
                                           CorrelatedActionNoise)}
