"""PGPE: policy gradients with parameter-based exploration ([SOG10]; [RS10] §3.2).

Independent Gaussians ``theta_j ~ N(mu_j, sigma_j^2)``; each sampled vector is one evaluation.

Symmetric sampling with reward normalisation (``symmetric=True``, [SOG10], as PyBrain
``pgpe.py`` codes it, its default): per pair draw ``eps ~ N(0, diag sigma^2)`` and evaluate
``r+ = R(mu + eps)``, ``r- = R(mu - eps)``. With ``m`` the best return observed so far
(PyBrain ``bestEvaluation``) and ``b`` a moving-average baseline

    Delta mu    = alpha_mu (r+ - r-) / (2m - r+ - r-) eps
    c           = (rbar - b) / (m - b),  rbar = (r+ + r-) / 2
    Delta sigma = alpha_sigma c (eps^2 - sigma^2) / sigma     only if c > 0
    b          <- 0.9 b + 0.1 rbar       (with the old b in c)

The first update only sets ``b`` and changes nothing else (PyBrain ``pgpe.py``). Both
normalised factors lie in [-1, 1], so the steps do not depend on the scale or offset of the
returns.

``ask`` returns ``(2 n_pairs, d)`` rows ordered ``[mu+eps_1 .. mu+eps_n, mu-eps_1 .. mu-eps_n]``
(row ``k`` and row ``k + n`` are an antithetic pair). With ``n_pairs > 1`` the per-pair steps are
averaged, all pairs using the same old ``b`` and the ``m`` that includes the whole batch; ``b``
then moves towards the batch mean of ``rbar``. ``n_pairs = 1`` is exactly PyBrain's update.

Plain sampling (``symmetric=False``, [SOG10]'s update with step sizes proportional to
``sigma^2``): ``2 n_pairs`` independent draws (the same evaluations per update as the symmetric
variant), ``T = theta - mu``, ``S = (T^2 - sigma^2)/sigma``, ``Delta mu = alpha_mu mean(r_i T_i)``,
``Delta sigma = alpha_sigma mean(r_i S_i)`` with ``r_i = (R_i - b) / max(m - b, max_i |R_i - b|)``.
[SOG10]'s plain update has no normaliser; this one (our choice, ``docs/optimizers.md``) keeps
``r_i`` in [-1, 1] like the symmetric factors, so an outlier or a change of return scale cannot
blow up the step.

Normalised update (``update="normalized"``; the default ``"pybrain"`` is everything above, bit
for bit). PyBrain's update stalls on long runs and wastes batches: sigma moves only when a pair's
average beats the baseline, and that average cancels the linear term, so on a convex function
sigma shrinks (on Rosenbrock d = 10 to its floor within ~10,000 evaluations, issue 17); and
``n_pairs`` pairs move ``mu`` no further than one pair. This mode keeps the symmetric pairs and
PGPE's sigma gradient and takes the rest from later variants: the normalised steps of ClipUp
(Toklu, Liskowski & Srivastava, "ClipUp: a simple and powerful optimizer for distribution-based
policy evolution", PPSN 2020, arXiv:2008.02387, its algorithm box; PGPE with ClipUp as in
evotorch's ``PGPE``) and the cumulative step-size adaptation (CSA) of [Han16]:

* shaping: centred ranks ``u_i in [-1/2, 1/2]`` over the batch, ties sharing their mean rank
  (evotorch's default ranking for PGPE, after Salimans et al. 2017);
* mean: ``g = mean_k (u+_k - u-_k)/2 z_k``, ``z_k = eps_k / sigma``, the symmetric PGPE estimate
  in whitened coordinates (``sigma g`` is the natural gradient ``Sigma grad_mu`` of the shaped
  objective), and ``Delta mu = step_size sigma g/|g|``: ClipUp's normalised-gradient step (its
  algorithm with momentum 0, where the speed clip never binds) measured in units of sigma;
* sigma: PGPE's gradient on the shaped returns, ``sigma' = sigma + alpha_sigma mean_k ((u+_k +
  u-_k)/2)(eps_k^2 - sigma^2)/sigma`` (``sigma_learning_rate``, 0.1 as for PyBrain), times CSA of
  the overall scale ([Han16] eq. 43-44, in the squared-norm form): ``p <- (1 - c) p + sqrt(c (2 -
  c) d) g/|g|``, ``sigma' <- sigma' exp(c/(2 d_s) (|p|^2/d - 1))``. ``|p|^2/d`` has mean 1 under
  random ranks, grows while successive steps agree (sigma too small) and shrinks while they undo
  each other (too large). The whole change is capped at ``exp(+-max_std_change)`` per update
  (0.2: evotorch's ``stdev_max_change`` default, after Ha's estool, there a relative change), then
  the floor ``std_min`` applies. ``c = (n + 2)/(d + n + 5)`` ([Han16] Table 1's ``c_sigma`` with
  ``mu_eff = n_pairs``); ``d_s`` is half of Table 1's ``d_sigma``: the path's input has norm
  exactly ``sqrt(d)``, and the half measured 1.2-1.5x fewer evaluations on the sphere d = 10 and
  the same on Rosenbrock (``docs/optimizers.md``).

A batch is worth more than one pair because its direction ``g`` is better and CSA turns steadier
directions into a larger sigma and so longer steps; ``step_size`` itself is not scaled by the
batch. ClipUp's momentum (0.9) is left out: it correlates successive steps, which CSA reads as
"sigma too small" (measured: sigma diverges on the sphere). The first update already moves ``mu``;
``baseline`` stays None (``best`` is kept); ``learning_rate`` is unused. A batch whose returns all
tie changes nothing; one whose pairs tie (``g = 0``) takes no step, and the decaying path shrinks
sigma.

Initial sigma: the constructor's ``std``. PyBrain's default ``epsilon = 2.0`` (``pgpe.py``) is
the literature default, used only if the caller passes it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from policysearch._fastmath import mean
from policysearch._validation import check_choice, check_positive
from policysearch.search.base import (
    array_or_none,
    check_finite_state,
    check_nonfinite_policy,
    check_std_min,
    checked_tell,
    resolve_config,
    restore_progress,
    saved_state,
)
from policysearch.search.gaussian import DiagonalGaussian
from policysearch.search.stacking import OptimizerStack
from policysearch.search.stopping import StoppingConfig, StoppingRules

LITERATURE_INITIAL_STD = 2.0  # PyBrain pgpe.py PGPE.epsilon; the constructor's std wins
BASELINE_DECAY = 0.9  # PyBrain pgpe.py: b <- 0.9 b + 0.1 rbar
UPDATES = ("pybrain", "normalized")


@dataclass(frozen=True)
class PGPEConfig(StoppingConfig):
    """Hyperparameters; the defaults are PyBrain's ``PGPE`` (``pgpe.py``)."""

    learning_rate: float = 0.2  # PyBrain PGPE.learningRate (alpha_mu)
    sigma_learning_rate: float = 0.1  # PyBrain PGPE.sigmaLearningRate (alpha_sigma)
    n_pairs: int = 1  # PyBrain: one antithetic pair (2 evaluations) per update
    symmetric: bool = True  # PyBrain default; False = plain (non-symmetric) PGPE of [SOG10]
    weight_decay: float = 0.0  # PyBrain PGPE.wDecay: adds -mu * sigma * wDecay to the mu step
    std_min: float | None = None  # sigma floor; None = 1e-8 x initial std (a numerical guard; PyBrain has none)
    nonfinite: str = "raise"  # or "penalty": NaN/inf returns replaced (see search.base)
    penalty: float | None = None  # for nonfinite="penalty"; None = worst finite return of the batch
    update: str = "pybrain"  # or "normalized": ranked, step-size-normalised steps with CSA (module docstring)
    step_size: float = 1.0  # normalized: |Delta mu| in units of sigma (the whitened step); learning_rate unused
    max_std_change: float = 0.2  # normalized: |log(sigma_new / sigma_old)| <= this (evotorch's stdev_max_change)
    cumulation: float | None = None  # normalized: CSA's c; None = (n_pairs + 2)/(d + n_pairs + 5)
    damping: float | None = None  # normalized: CSA's d_s; None = half of [Han16] Table 1's d_sigma

    def __post_init__(self) -> None:
        super().__post_init__()  # the stopping-rule fields (search.stopping)
        check_positive("learning_rate", self.learning_rate)
        check_positive("sigma_learning_rate", self.sigma_learning_rate)
        if not isinstance(self.n_pairs, (int, np.integer)) or isinstance(self.n_pairs, bool) or self.n_pairs < 1:
            raise ValueError(f"n_pairs must be an integer >= 1, got {self.n_pairs!r}")
        if not isinstance(self.symmetric, (bool, np.bool_)):
            raise ValueError(f"symmetric must be True or False, got {self.symmetric!r}")
        if not np.isfinite(self.weight_decay) or self.weight_decay < 0:
            raise ValueError(f"weight_decay must be a finite number >= 0, got {self.weight_decay!r}")
        if self.std_min is not None:
            check_positive("std_min", self.std_min)
        check_nonfinite_policy(self.nonfinite, self.penalty)
        check_choice("update", self.update, UPDATES)
        check_positive("step_size", self.step_size)
        check_positive("max_std_change", self.max_std_change)
        if self.cumulation is not None and not 0 < self.cumulation <= 1:
            raise ValueError(f"cumulation must be None or in (0, 1], got {self.cumulation!r}")
        if self.damping is not None:
            check_positive("damping", self.damping)
        if self.update == "normalized" and (not self.symmetric or self.weight_decay != 0):
            raise ValueError('update="normalized" needs symmetric=True and weight_decay=0 (PyBrain-only options)')


def centred_ranks(returns: np.ndarray) -> np.ndarray:
    """Centred ranks ``(N,)`` in ``[-1/2, 1/2]``, the best return ``+1/2`` (evotorch's "centered" ranking);
    tied returns share their mean rank, so a constant batch gives zeros. ``N = 1`` gives ``[0]``."""
    returns = np.asarray(returns, dtype=float)
    n = returns.shape[0]
    below = np.sum(returns[None, :] < returns[:, None], axis=1)
    ties = np.sum(returns[None, :] == returns[:, None], axis=1) - 1
    return (below + ties / 2) / max(n - 1, 1) - 0.5 if n > 1 else np.zeros(n)


class PGPE(StoppingRules):
    """Ask/tell PGPE over a diagonal Gaussian; maximises returns.

    Args:
        mean: initial mean ``mu`` ``(d,)``.
        std: initial ``sigma``, scalar or ``(d,)``.
        config: hyperparameters (``PGPEConfig``); keyword overrides are accepted too.
    """

    def __init__(self, mean, std, config: PGPEConfig | None = None, **overrides) -> None:
        self.config = resolve_config(PGPEConfig, config, overrides)
        self.distribution = DiagonalGaussian(mean, std)
        floor = self.config.std_min
        self.std_min = 1e-8 * self.distribution.std if floor is None else np.full(self.distribution.dim, floor)
        check_std_min(self.distribution.std, self.std_min)
        self.population_size = 2 * self.config.n_pairs
        self.baseline: float | None = None  # b; None until the first update
        self.best: float | None = None  # m: best return told so far
        self.iteration = 0
        self.path = np.zeros(self.distribution.dim) if self.config.update == "normalized" else None  # CSA's p
        self._asked: np.ndarray | None = None
        self._eps: np.ndarray | None = None
        self._init_stopping(self.distribution.std)

    @property
    def mean(self) -> np.ndarray:
        """Current ``mu`` ``(d,)`` (a copy)."""
        return self.distribution.mean.copy()

    @property
    def std(self) -> np.ndarray:
        """Current ``sigma`` ``(d,)`` (a copy)."""
        return self.distribution.std.copy()

    def ask(self, rng: np.random.Generator) -> np.ndarray:
        """``(2 n_pairs, d)`` vectors: ``[mu + eps_1..n, mu - eps_1..n]`` if symmetric, else i.i.d."""
        n = self.config.n_pairs if self.config.symmetric else self.population_size
        mu, sigma = self.distribution.mean, self.distribution.std
        eps = sigma * rng.standard_normal((n, self.distribution.dim))
        self._eps = eps
        self._asked = np.concatenate((mu + eps, mu - eps)) if self.config.symmetric else mu + eps  # vstack, without its wrapper
        return self._asked.copy()

    def seed_groups(self, n: int) -> np.ndarray:
        """``(n,)`` pair index of each of ``n`` asked samples: ``mu + eps_i`` and ``mu - eps_i`` share
        index ``i`` (a runner with ``paired_seeds`` gives them one simulation seed); i.i.d. samples
        are their own groups."""
        if self.config.symmetric:
            return np.tile(np.arange(n // 2), 2)
        return np.arange(n)

    def tell(self, thetas, returns) -> None:
        """Update ``mu``, ``sigma`` and ``b`` from the returns ``(2 n_pairs,)`` of the asked ``thetas``."""
        thetas, returns = checked_tell(self._asked, thetas, returns, self.config)
        if self.config.update == "normalized":
            return self._tell_normalized(returns)
        cfg, mu, sigma, eps = self.config, self.distribution.mean, self.distribution.std, self._eps
        top = float(np.max(returns))
        m = top if self.best is None else max(self.best, top)
        mean_return = (returns[: cfg.n_pairs] + returns[cfg.n_pairs :]) / 2 if cfg.symmetric else returns
        new_mu, new_sigma = mu, sigma
        if self.baseline is None:  # PyBrain: the first update only sets the baseline
            new_baseline = mean(mean_return)
        else:
            b = self.baseline
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                if cfg.symmetric:
                    steps = _symmetric_steps(cfg.n_pairs, returns[None], np.array([m]), np.array([b]), eps[None],
                                             sigma[None])
                    mu_step, sigma_step = steps[0][0], steps[1][0]
                else:
                    mu_step, sigma_step = self._plain_steps(returns, m, b, eps, sigma)
                new_mu, new_sigma = _stepped(cfg, mu, sigma, mu_step, sigma_step, self.std_min)
            new_baseline = BASELINE_DECAY * b + (1 - BASELINE_DECAY) * mean(mean_return)
        self._accept(new_mu, new_sigma, new_baseline, m, returns)

    def _accept(self, new_mu, new_sigma, new_baseline: float, best: float, returns: np.ndarray) -> None:
        check_finite_state("PGPE", mean=new_mu, std=new_sigma, baseline=np.array(new_baseline))
        self.distribution = DiagonalGaussian._trusted(new_mu, new_sigma)  # finite, and sigma >= std_min > 0
        self.baseline, self.best = float(new_baseline), best
        self.iteration += 1
        self._asked = self._eps = None
        self._told(returns)

    @staticmethod
    def stacked(optimizers: list) -> "PGPEStack | None":
        """A ``PGPEStack`` of ``optimizers`` (the runner's lock-step fast path, ``search.stacking``) for
        PyBrain's symmetric update, or None (other updates, configs or dimensions that differ, one
        parameter, samples pending)."""
        first = optimizers[0]
        cfg, d = first.config, first.distribution.dim
        if len(optimizers) < 2 or cfg.update != "pybrain" or not cfg.symmetric or d < 2 or any(
                o.config != cfg or o.distribution.dim != d or o._asked is not None for o in optimizers):
            return None
        return PGPEStack(optimizers)

    def _tell_normalized(self, returns) -> None:
        """``update="normalized"`` (module docstring): centred ranks, a step of ``step_size`` sigma along
        the whitened symmetric gradient, PGPE's sigma gradient times CSA, capped and floored."""
        cfg, mu, sigma, eps = self.config, self.distribution.mean, self.distribution.std, self._eps
        n, d = cfg.n_pairs, self.distribution.dim
        u = centred_ranks(returns)
        plus, minus, z = u[:n], u[n:], eps / sigma
        g = np.mean(((plus - minus) / 2)[:, None] * z, axis=0)
        norm = float(np.linalg.norm(g))
        new_mu, new_sigma, new_path = mu, sigma, self.path
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            if np.any(u != 0):  # all returns tied: no information, nothing changes
                direction = g / norm if norm > 0 else np.zeros(d)  # 0: each pair tied (mu a centre of symmetry)
                new_mu = mu + cfg.step_size * sigma * direction
                sigma_step = np.mean(((plus + minus) / 2)[:, None] * (eps**2 - sigma**2) / sigma, axis=0)
                c, damping = self.csa_constants
                new_path = (1 - c) * self.path + np.sqrt(c * (2 - c) * d) * direction  # [Han16] eq. 43
                csa = np.exp(c / (2 * damping) * (new_path @ new_path / d - 1))  # [Han16] eq. 44, squared norm
                proposed = (sigma + cfg.sigma_learning_rate * sigma_step) * csa
                cap = np.exp(cfg.max_std_change)
                new_sigma = np.maximum(np.clip(proposed, sigma / cap, sigma * cap), self.std_min)
        check_finite_state("PGPE", mean=new_mu, std=new_sigma, path=new_path)
        self.distribution = DiagonalGaussian(new_mu, new_sigma)
        self.path = new_path
        top = float(np.max(returns))
        self.best = top if self.best is None else max(self.best, top)
        self.iteration += 1
        self._asked = self._eps = None
        self._told(returns)

    @property
    def csa_constants(self) -> tuple[float, float]:
        """``(c, d_s)`` of ``update="normalized"``: the config's, or [Han16] Table 1's ``c_sigma`` and half
        its ``d_sigma`` with ``mu_eff = n_pairs``."""
        n, d = self.config.n_pairs, self.distribution.dim
        c = (n + 2) / (d + n + 5) if self.config.cumulation is None else self.config.cumulation
        damping = 0.5 * (1 + 2 * max(0.0, np.sqrt((n - 1) / (d + 1)) - 1) + c)
        return c, damping if self.config.damping is None else self.config.damping

    def _plain_steps(self, returns, m, b, eps, sigma):
        """Plain PGPE ([SOG10]) with step sizes proportional to sigma^2 and normalised returns; ``(d,)`` each."""
        centred = returns - b
        scale = max(m - b, float(np.max(np.abs(centred))))
        r = centred / scale if scale > 0 else np.zeros_like(centred)
        mu_step = np.mean(r[:, None] * eps, axis=0)  # T_i = theta_i - mu = eps_i
        sigma_step = np.mean(r[:, None] * (eps**2 - sigma**2) / sigma, axis=0)  # S_i
        return mu_step, sigma_step

    def state_dict(self) -> dict:
        return saved_state(
            self, mean=self.distribution.mean, std=self.distribution.std, std_min=self.std_min,
            baseline=self.baseline, best=self.best, asked=self._asked, eps=self._eps, path=self.path,
            **self._stopping_state(),
        )

    @classmethod
    def from_state_dict(cls, state: dict) -> "PGPE":
        opt = cls(state["mean"], state["std"], PGPEConfig(**state["config"]))
        opt.std_min = np.array(state["std_min"], dtype=float)  # floor of the *initial* std, not the current
        opt.baseline = None if state["baseline"] is None else float(state["baseline"])
        opt.best = None if state["best"] is None else float(state["best"])
        opt.path = array_or_none(state.get("path"))  # absent from states saved before update="normalized"
        if opt.config.update == "normalized" and opt.path is None:
            raise ValueError('PGPE state with update="normalized" lacks its CSA path')
        restore_progress(opt, state, "asked", "eps")
        opt._restore_stopping(state)
        return opt


def _symmetric_steps(n: int, returns: np.ndarray, m: np.ndarray, b: np.ndarray, eps: np.ndarray, sigma: np.ndarray):
    """Per-pair mean and sigma steps of symmetric PGPE (PyBrain ``pgpe.py``), averaged over the pairs,
    for ``R`` optimizers at once: ``returns (R, 2n)`` (the ``mu + eps`` half first), best returns
    ``m (R,)``, baselines ``b (R,)``, ``eps (R, n, d)``, ``sigma (R, d)``; ``(R, d)`` each."""
    plus, minus = returns[:, :n], returns[:, n:]
    denom = 2 * m[:, None] - plus - minus  # >= |r+ - r-| because m >= r+, r-
    ok = (plus != minus) & (denom > 0)
    # np.clip's numbers (NaN and -0.0 kept) without its wrapper, ~5 us of a ~50 us update
    fakt = np.minimum(np.maximum(np.divide(plus - minus, denom, out=np.zeros(plus.shape), where=ok), -1.0), 1.0)
    spread = m - b  # >= 0: b is an average of returns <= m
    c = (plus + minus) / 2 - b[:, None]
    c = np.divide(c, spread[:, None], out=np.zeros(c.shape), where=(spread > 0)[:, None])  # where= broadcasts
    c = np.where(c > 0, np.minimum(c, 1.0), 0.0)  # sigma follows only improvements (PyBrain)
    mu_step = mean(fakt[:, :, None] * eps, axis=1)
    sigma_step = mean(c[:, :, None] * (eps**2 - sigma[:, None, :] ** 2) / sigma[:, None, :], axis=1)
    return mu_step, sigma_step


def _stepped(cfg: PGPEConfig, mu, sigma, mu_step, sigma_step, std_min):
    """PyBrain's update of ``mu`` and ``sigma`` ``(..., d)`` by the steps (with its wDecay), sigma floored at ``std_min``."""
    new_mu = mu + cfg.learning_rate * (mu_step - cfg.weight_decay * mu * sigma)  # PyBrain wDecay
    return new_mu, np.maximum(sigma + cfg.sigma_learning_rate * sigma_step, std_min)


class PGPEStack(OptimizerStack):
    """``PGPE`` repetitions (PyBrain's symmetric update) as a stack (``search.stacking``): ``mu``,
    ``sigma`` and the floors ``(R, d)``, baselines and best returns ``(R,)``."""

    def __init__(self, optimizers: list) -> None:
        super().__init__(optimizers)
        opts = self.optimizers
        self.normals_shape = (self.config.n_pairs, opts[0].distribution.dim)
        self.means = np.stack([o.distribution.mean for o in opts])
        self.stds = np.stack([o.distribution.std for o in opts])
        self.floors = np.stack([o.std_min for o in opts])
        self.started = np.array([o.baseline is not None for o in opts])  # after the first update (b and m set)
        self.baselines = np.array([0.0 if o.baseline is None else o.baseline for o in opts])
        self.bests = np.array([-np.inf if o.best is None else o.best for o in opts])
        self._eps: np.ndarray | None = None  # the last ask's eps (len(rows), n_pairs, d)

    def _sample(self, rows, z: np.ndarray) -> np.ndarray:
        mu = self.gather(self.means, rows)[:, None, :]
        self._eps = eps = self.gather(self.stds, rows)[:, None, :] * z
        return np.concatenate((mu + eps, mu - eps), axis=1)  # PGPE.ask's rows, each repetition's own

    def _update(self, rows: list[int], positions, returns: np.ndarray):
        sel, n = None if positions is None else rows, self.config.n_pairs
        mus, sigmas, started = self.gather(self.means, sel), self.gather(self.stds, sel), self.gather(self.started, sel)
        b = self.gather(self.baselines, sel)
        tops = np.maximum.reduce(returns, axis=1)
        best = np.where(started, np.maximum(self.gather(self.bests, sel), tops), tops)  # m, as tell's max(best, top)
        average = mean((returns[:, :n] + returns[:, n:]) / 2, axis=1)  # mean of rbar
        eps = self._eps if positions is None else self._eps[positions]
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            mu_steps, sigma_steps = _symmetric_steps(n, returns, best, b, eps, sigmas)
            floors = self.gather(self.floors, sel)
            new_mus, new_sigmas = _stepped(self.config, mus, sigmas, mu_steps, sigma_steps, floors)
            new_baselines = BASELINE_DECAY * b + (1 - BASELINE_DECAY) * average
        if not started.all():  # PyBrain: the first update only sets the baseline
            kept = started[:, None]
            new_mus, new_sigmas = np.where(kept, new_mus, mus), np.where(kept, new_sigmas, sigmas)
            new_baselines = np.where(started, new_baselines, average)
        ok = self.finite_rows(returns, new_mus, new_sigmas, new_baselines)  # tell's nonfinite policy, _accept's check
        self._store(rows, positions, ok, means=new_mus, stds=new_sigmas, baselines=new_baselines, bests=best,
                    started=np.ones(len(rows), dtype=bool))
        return ok

    def _write_back(self, row: int, opt, copy: bool = False) -> None:
        mu, sigma = self.means[row], self.stds[row]
        opt.distribution = DiagonalGaussian._trusted(mu.copy() if copy else mu, sigma.copy() if copy else sigma)
        if self.started[row]:  # b and m are set (before, None)
            opt.baseline, opt.best = float(self.baselines[row]), float(self.bests[row])

    def _pending_back(self, opt, position: int) -> None:
        super()._pending_back(opt, position)
        opt._eps = self._eps[position].copy()
