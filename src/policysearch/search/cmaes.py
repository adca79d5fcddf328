"""CMA-ES, the (mu/mu_W, lambda) evolution strategy with covariance matrix adaptation ([Han16]).

Written to be read beside [Han16], N. Hansen, *The CMA Evolution Strategy: A Tutorial*,
arXiv:1604.00772: the equation numbers are those of its Appendix A (algorithm summary,
eq. 38-47) and Table 1 (default parameters, eq. 48-58). By default the tutorial's Table 1
weights are used, including the negative ones of active CMA (eq. 46, 50-53), as pycma does;
``active=False`` keeps only the positive weights, ``w_i = 0`` for ``i > mu`` (classic,
non-active CMA-ES). Returns are maximised: samples are ranked by descending return, where the
tutorial ranks by ascending f. Measured evaluation counts against pycma: ``docs/optimizers.md``.

Per generation, with ``C = B diag(D^2) B^T``:

    y_k = B D z_k,  x_k = m + sigma y_k                                        (eq. 38-40)
    <y>_w = sum_{i<=mu} w_i y_{i:lambda},  m <- m + c_m sigma <y>_w             (eq. 41-42)
    p_sigma <- (1 - c_sigma) p_sigma + sqrt(c_sigma (2 - c_sigma) mu_eff) C^{-1/2} <y>_w  (43)
    sigma <- sigma exp(c_sigma / d_sigma (|p_sigma| / E|N(0,I)| - 1))          (eq. 44)
    p_c <- (1 - c_c) p_c + h_sigma sqrt(c_c (2 - c_c) mu_eff) <y>_w            (eq. 45)
    C <- (1 + c_1 delta(h_sigma) - c_1 - c_mu sum_j w_j) C + c_1 p_c p_c^T
         + c_mu sum_i w°_i y_{i:lambda} y_{i:lambda}^T                                 (eq. 46-47)

``B`` and ``D`` are refreshed lazily (see ``eigen_interval``), as the tutorial suggests, so
sampling and ``C^{-1/2}`` may use a decomposition a few generations old.

Stopping rules ([Han16] Appendix B.3, pycma's) and IPOP/BIPOP restarts inside ask/tell live in
``policysearch.search.cmaes_restarts`` (``CMAES.stop()``, config fields ``tol*``, ``restarts``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from policysearch._validation import check_int, check_mean_std, check_positive
from policysearch.errors import NonFiniteError
from policysearch.search.base import (
    check_finite_state,
    check_nonfinite_policy,
    checked_tell,
    resolve_config,
    restore_progress,
    saved_state,
)
from policysearch.search.cmaes_restarts import StoppingAndRestarts, check_restart_config
from policysearch.search.stopping import RestartConfig

# Eigenvalues of C below this fraction of the largest are round-off (eigh is accurate to about
# eps * |C|); they are raised to it so that C stays positive definite.
EIGENVALUE_FLOOR = np.finfo(float).eps


def _check_unit(name: str, value, low_open: bool = True) -> None:
    if value is None:
        return
    ok = isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool)
    if ok:
        ok = (0.0 < value <= 1.0) if low_open else (0.0 <= value <= 1.0)
    if not ok:
        interval = "(0, 1]" if low_open else "[0, 1]"
        raise ValueError(f"{name} must be None or a number in {interval}, got {value!r}")


@dataclass(frozen=True)
class CMAESConfig(RestartConfig):
    """Hyperparameters; ``None`` means the tutorial's default for the dimension ``n`` (Table 1)."""

    population_size: int | None = None  # eq. 48: lambda = 4 + floor(3 ln n)
    mu: int | None = None  # eq. 48: mu = floor(lambda / 2) parents
    c_sigma: float | None = None  # eq. 55: (mu_eff + 2) / (n + mu_eff + 5)
    d_sigma: float | None = None  # eq. 55: 1 + 2 max(0, sqrt((mu_eff - 1)/(n + 1)) - 1) + c_sigma
    c_c: float | None = None  # eq. 56: (4 + mu_eff/n) / (n + 4 + 2 mu_eff/n)
    c_1: float | None = None  # eq. 57: 2 / ((n + 1.3)^2 + mu_eff)
    c_mu: float | None = None  # eq. 58: min(1 - c_1, 2 (mu_eff - 2 + 1/mu_eff) / ((n + 2)^2 + mu_eff))
    active: bool = True  # tutorial Table 1 (and pycma) default: negative weights, eq. 46/53; False: positive only
    eigen_interval: int | None = None  # tutorial: decompose C every max(1, floor(1/(10 n (c_1 + c_mu)))) generations
    nonfinite: str = "raise"  # or "penalty": NaN/inf returns replaced (see search.base)
    penalty: float | None = None  # for nonfinite="penalty"; None = worst finite return of the batch
    # The stopping rules' fields (tolfun, tolx, ..., max_evaluations: over all restarts) and the
    # restarts' (restarts, max_restarts: IPOP's restarts or BIPOP's large runs, restart_box) come
    # from RestartConfig (search.stopping); the rules on by default, as in pycma.
    stop_rules: bool = True  # False: no rule but max_evaluations (restarts still need and use them)
    RESTART_STRATEGIES: ClassVar[tuple] = ("ipop", "bipop")

    def __post_init__(self) -> None:
        super().__post_init__()  # the stopping-rule and restart fields (search.stopping)
        check_restart_config(self)
        check_int("population_size", self.population_size, 2, allow_none=True)
        check_int("mu", self.mu, 1, allow_none=True)
        check_int("eigen_interval", self.eigen_interval, 1, allow_none=True)
        if self.population_size is not None and self.mu is not None and self.mu > self.population_size // 2:
            raise ValueError(f"mu must be <= population_size // 2 = {self.population_size // 2}, got {self.mu}")
        _check_unit("c_sigma", self.c_sigma)
        _check_unit("c_c", self.c_c)
        _check_unit("c_1", self.c_1, low_open=False)
        _check_unit("c_mu", self.c_mu, low_open=False)
        if self.d_sigma is not None:
            check_positive("d_sigma", self.d_sigma)
        if self.c_1 is not None and self.c_mu is not None and self.c_1 + self.c_mu > 1:
            raise ValueError(f"c_1 + c_mu must be <= 1, got {self.c_1} + {self.c_mu}")
        if not isinstance(self.active, (bool, np.bool_)):
            raise ValueError(f"active must be True or False, got {self.active!r}")
        check_nonfinite_policy(self.nonfinite, self.penalty)


class CMAES(StoppingAndRestarts):
    """Ask/tell CMA-ES; maximises returns.

    Args:
        mean: initial mean ``m`` ``(n,)``.
        std: initial exploration std. A scalar gives ``sigma0 = std`` and ``C = I``. A vector
            ``(n,)`` gives ``sigma0`` = its geometric mean and ``C = diag((std / sigma0)^2)``,
            so the initial covariance is ``sigma0^2 C = diag(std^2)`` with ``det C = 1``.
        config: hyperparameters (``CMAESConfig``); keyword overrides are accepted too.

    ``stop()`` gives the stopping rules that ended the search (module docstring), ``{}`` while it
    goes on; ``runs`` lists the runs a restart strategy ended (population size, generations,
    evaluations, stop), ``evaluations`` counts every told sample. ``iteration`` and
    ``population_size`` are those of the current run.
    """

    def __init__(self, mean, std, config: CMAESConfig | None = None, **overrides) -> None:
        self.config = cfg = resolve_config(CMAESConfig, config, overrides)
        m, std_vector = check_mean_std(mean, std)
        scalar_std = np.ndim(std) == 0  # a scalar gives C = I exactly (no geometric-mean round trip)
        n = self.dim = m.shape[0]
        lam = cfg.population_size or 4 + int(math.floor(3 * math.log(n)))  # eq. 48
        self._set_population(lam, cfg.mu or lam // 2)

        # Dynamic state (tutorial "Initialization").
        self._mean = m
        if scalar_std:
            self.sigma = float(std_vector[0])
            self.C = np.eye(n)
        else:
            self.sigma = float(np.exp(np.mean(np.log(std_vector))))
            self.C = np.diag((std_vector / self.sigma) ** 2)
        self.p_sigma = np.zeros(n)
        self.p_c = np.zeros(n)
        self.B = np.eye(n)
        self.D = np.sqrt(np.diag(self.C)).copy()  # C is diagonal here: B = I, D = sqrt(diag C)
        self.eigen_iteration = 0  # generation at which B, D were last computed from C
        self.iteration = 0
        self._asked: np.ndarray | None = None
        # The bookkeeping of the stopping rules and restarts (evaluations over all runs, runs, stop,
        # histories), and what every restart starts from; sigma0 is sigma exactly, not a geometric mean.
        self._init_stopping(std_vector)
        self.sigma0, self.C0 = self.sigma, self.C.copy()
        self._init_restarts()  # x0, population_size0
        self._bipop = {"small_evaluations": 0, "large_evaluations": 0, "large_runs": 0, "regime": "small",
                       "max_iterations": None}  # the first run counts as small (cma.fmin)

    def _set_population(self, lam: int, mu: int) -> None:
        """Table 1 (eq. 48-58) for ``lambda`` samples and ``mu`` parents; negative weights unless
        config.active is False (classic CMA-ES)."""
        cfg, n = self.config, self.dim
        self.population_size = lam
        if mu > lam // 2:  # beyond floor(lambda/2) the weights ln((lambda+1)/2) - ln i are <= 0
            raise ValueError(f"mu must be <= population_size // 2 = {lam // 2}, got {mu}")
        self.mu = mu
        raw = math.log((lam + 1) / 2) - np.log(np.arange(1, lam + 1))  # w'_i, eq. 49
        positive = raw[:mu] / raw[:mu].sum()
        self.mu_eff = mu_eff = float(1.0 / np.sum(positive**2))  # eq. 50 (positive weights sum to 1)
        self.c_sigma = cfg.c_sigma if cfg.c_sigma is not None else (mu_eff + 2) / (n + mu_eff + 5)
        self.d_sigma = (
            cfg.d_sigma
            if cfg.d_sigma is not None
            else 1 + 2 * max(0.0, math.sqrt((mu_eff - 1) / (n + 1)) - 1) + self.c_sigma
        )
        self.c_c = cfg.c_c if cfg.c_c is not None else (4 + mu_eff / n) / (n + 4 + 2 * mu_eff / n)
        self.c_1 = cfg.c_1 if cfg.c_1 is not None else 2 / ((n + 1.3) ** 2 + mu_eff)
        self.c_mu = (
            cfg.c_mu
            if cfg.c_mu is not None
            else min(1 - self.c_1, 2 * (mu_eff - 2 + 1 / mu_eff) / ((n + 2) ** 2 + mu_eff))
        )
        if self.c_1 + self.c_mu > 1:
            raise ValueError(f"c_1 + c_mu must be <= 1, got {self.c_1} + {self.c_mu}")
        negative = np.zeros(lam - mu)  # active=False (classic CMA-ES): w_i = 0 for i > mu
        if cfg.active and self.c_mu > 0:
            tail = np.minimum(raw[mu:], 0.0)
            if tail.sum() < 0:
                mu_eff_minus = tail.sum() ** 2 / np.sum(tail**2)
                alpha = min(  # eq. 50-53: the smallest of the three bounds on the negative mass
                    1 + self.c_1 / self.c_mu,  # alpha_mu^-
                    1 + 2 * mu_eff_minus / (mu_eff + 2),  # alpha_mueff^-
                    (1 - self.c_1 - self.c_mu) / (n * self.c_mu),  # alpha_posdef^-: keeps C positive definite
                )
                negative = alpha * tail / np.abs(tail.sum())
        self.weights = np.concatenate([positive, negative])  # (lambda,), best first
        rate = self.c_1 + self.c_mu  # C changes by about this fraction per generation
        self.eigen_interval = cfg.eigen_interval or (max(1, int(1 / (10 * n * rate))) if rate > 0 else 1)
        self.chi_n = math.sqrt(n) * (1 - 1 / (4 * n) + 1 / (21 * n**2))  # E|N(0,I)|, the tutorial's approximation
        self._set_history_constants(lam)

    @property
    def mean(self) -> np.ndarray:
        """Current mean ``m`` ``(n,)`` (a copy)."""
        return self._mean.copy()

    @property
    def cov(self) -> np.ndarray:
        """Covariance of the search distribution ``sigma^2 C``, ``(n, n)``."""
        return self.sigma**2 * self.C

    @property
    def std(self) -> np.ndarray:
        """Marginal standard deviations ``sigma sqrt(diag C)``, ``(n,)``."""
        return self.sigma * np.sqrt(np.diag(self.C))

    def ask(self, rng: np.random.Generator) -> np.ndarray:
        """Draw ``(population_size, n)`` samples ``x_k = m + sigma B D z_k`` (eq. 38-40); a pending
        restart first starts the next run, drawing from ``rng`` too (BIPOP's U, the box start)."""
        if self._restart_pending:
            self._restart(rng)
        z = rng.standard_normal((self.population_size, self.dim))
        y = (z * self.D) @ self.B.T
        with np.errstate(over="ignore", invalid="ignore"):
            samples = self._mean + self.sigma * y
        check_finite_state("CMAES", samples=samples)  # sigma so large that m + sigma y overflows
        self._asked = samples
        return samples.copy()

    def tell(self, thetas, returns) -> None:
        """Update ``m, sigma, C`` and the paths from the returns ``(N,)`` of the asked ``thetas (N, n)``."""
        thetas, returns = checked_tell(self._asked, thetas, returns, self.config)
        n, w, mu_eff = self.dim, self.weights, self.mu_eff
        c_s, c_c, c_1, c_mu = self.c_sigma, self.c_c, self.c_1, self.c_mu
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            order = np.argsort(-returns, kind="stable")  # maximisation: best (largest) return first
            k = self.population_size if self.config.active else self.mu  # samples with non-zero weight
            y = (thetas[order[:k]] - self._mean) / self.sigma  # y_{i:lambda}, (k, n)
            y_w = w[: self.mu] @ y[: self.mu]  # eq. 41
            mean = self._mean + self.sigma * y_w  # eq. 42, c_m = 1 (eq. 54)

            # C^{-1/2} <y>_w = B D^{-1} B^T <y>_w with the current (possibly stale) B, D.
            c_inv_sqrt_y = self.B @ ((self.B.T @ y_w) / self.D)
            p_sigma = (1 - c_s) * self.p_sigma + math.sqrt(c_s * (2 - c_s) * mu_eff) * c_inv_sqrt_y  # eq. 43
            norm_ps = float(np.linalg.norm(p_sigma))
            sigma = self.sigma * float(np.exp((c_s / self.d_sigma) * (norm_ps / self.chi_n - 1)))  # eq. 44

            # h_sigma (defined with eq. 45) stalls p_c while |p_sigma| is large, i.e. sigma grows fast;
            # the square root corrects for p_sigma starting at 0, g + 1 = generations done after this one.
            g1 = self.iteration + 1
            h_sigma = norm_ps / math.sqrt(1 - (1 - c_s) ** (2 * g1)) < (1.4 + 2 / (n + 1)) * self.chi_n
            p_c = (1 - c_c) * self.p_c + (h_sigma * math.sqrt(c_c * (2 - c_c) * mu_eff)) * y_w  # eq. 45

            delta_h = (1 - h_sigma) * c_c * (2 - c_c)  # delta(h_sigma) <= 1
            w_circ = w[:k].copy()
            if self.config.active:  # eq. 46: negative weights rescaled by n / |C^{-1/2} y|^2
                mahalanobis2 = np.add.reduce(((y[self.mu :] @ self.B) / self.D) ** 2, axis=1)  # np.sum, unwrapped
                w_circ[self.mu :] *= n / np.maximum(mahalanobis2, np.finfo(float).tiny)
            rank_mu = (y.T * w_circ) @ y  # sum_i w°_i y_i y_i^T
            decay = 1 + c_1 * delta_h - c_1 - c_mu * w.sum()  # sum_j w_j = 1 without negative weights
            C = decay * self.C + c_1 * np.outer(p_c, p_c) + c_mu * rank_mu  # eq. 47
            C = 0.5 * (C + C.T)  # round-off in the matmul breaks exact symmetry
        check_finite_state("CMAES", mean=mean, sigma=np.array(sigma), C=C, p_sigma=p_sigma, p_c=p_c)
        if sigma <= 0:
            raise NonFiniteError("CMAES diverged: sigma underflowed to 0")
        self._mean, self.sigma, self.C, self.p_sigma, self.p_c = mean, sigma, C, p_sigma, p_c
        self.iteration += 1
        self._asked = None
        if self.iteration - self.eigen_iteration >= self.eigen_interval:
            self._decompose()
        self._after_generation(-returns, int(order[0]))

    def _decompose(self) -> None:
        """``C = B diag(D^2) B^T``; eigenvalues below ``EIGENVALUE_FLOOR * max`` are raised (keeps C PD)."""
        eigenvalues, B = np.linalg.eigh(self.C)
        floor = max(EIGENVALUE_FLOOR * float(eigenvalues[-1]), np.finfo(float).tiny)
        if eigenvalues[0] < floor:
            eigenvalues = np.maximum(eigenvalues, floor)
            C = (B * eigenvalues) @ B.T
            self.C = 0.5 * (C + C.T)
        self.B, self.D = B, np.sqrt(eigenvalues)
        self.eigen_iteration = self.iteration

    def state_dict(self) -> dict:
        return saved_state(
            self, mean=self._mean, sigma=self.sigma, C=self.C, p_sigma=self.p_sigma, p_c=self.p_c, B=self.B, D=self.D,
            eigen_iteration=self.eigen_iteration, asked=self._asked,
            population_size=self.population_size, x0=self.x0, C0=self.C0,
            population_size0=self.population_size0, **self._stopping_state(),
            bipop=dict(self._bipop),
        )

    @classmethod
    def from_state_dict(cls, state: dict) -> "CMAES":
        """The optimizer ``state_dict()`` saved; a state of older code (no stopping-rule history)
        restarts its histories empty and takes the saved sigma as sigma0."""
        mean = np.array(state["mean"], dtype=float)
        opt = cls(mean, 1.0, CMAESConfig(**state["config"]))
        lam = int(state.get("population_size", opt.population_size))
        if lam != opt.population_size:  # a restart changed it
            opt._set_population(lam, lam // 2)
        opt.sigma = float(state["sigma"])
        for key in ("C", "p_sigma", "p_c", "B", "D"):
            setattr(opt, key, np.array(state[key], dtype=float))
        opt.eigen_iteration = int(state["eigen_iteration"])
        restore_progress(opt, state, "asked")
        if "x0" not in state:
            opt.x0, opt.sigma0, opt.C0 = mean.copy(), opt.sigma, opt.C.copy()
            return opt
        opt.x0, opt.C0 = np.array(state["x0"], dtype=float), np.array(state["C0"], dtype=float)
        opt.population_size0 = int(state["population_size0"])
        opt._restore_stopping(state)  # sigma0, evaluations, the histories, stop, runs
        opt._bipop = dict(state["bipop"])
        return opt
