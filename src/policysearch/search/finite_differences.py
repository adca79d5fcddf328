"""Finite-difference gradient by linear regression ([RS10] eq. 10-13).

Per update draw ``N`` perturbations ``delta_i`` and evaluate ``J_i = R(theta + delta_i)``. Regress
the returns on the rows ``[delta_i^T, 1]`` (eq. 11-12)

    beta = (D^T D)^{-1} D^T J        (eq. 13, solved with lstsq, never an explicit inverse)

so ``beta[:d]`` is the gradient estimate and ``beta[d]`` the value ``J(theta)``; then
``theta <- theta + alpha beta[:d]`` (eq. 10).

PyBrain's ``FiniteDifferences`` (``fd.py``) differs in three places, each a config field:
``distribution="uniform"`` (``delta ~ U[-eps, eps]^d``), ``decay=0.999`` (``eps <- 0.999 eps``
after *each* perturbation, also within a batch) and ``bias_column=False`` (rows ``delta_i`` only,
which biases the gradient when ``J(theta) != 0``). ``FiniteDifferencesConfig.pybrain()`` sets
all three and PyBrain's batch of 10.

The constructor's ``std`` is the perturbation *scale*: the Gaussian std, or the half-width
``eps`` of the uniform box (whose standard deviation is ``eps / sqrt(3)``). The ``std`` property
is the scale the next perturbation will use.

Default batch ``N = 2 (d + 1)``: ``d + 1`` rows interpolate exactly (no residual degrees of
freedom), so curvature and evaluation noise enter the gradient unfiltered, and a square random
design is badly conditioned (condition number of order d, with a heavy tail); with twice the rows
a Gaussian design's condition number stays near ``(sqrt 2 + 1) / (sqrt 2 - 1) ~ 6`` and the
``d + 1`` residual degrees of freedom average the noise, for twice the evaluations
(``docs/optimizers.md``, which also records the measured known answers).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from policysearch._validation import check_choice, check_mean_std, check_positive
from policysearch.search.base import (
    check_finite_state,
    check_nonfinite_policy,
    checked_tell,
    resolve_config,
    restore_progress,
    saved_state,
)
from policysearch.search.stopping import StoppingConfig, StoppingRules

DISTRIBUTIONS = ("gaussian", "uniform")


@dataclass(frozen=True)
class FiniteDifferencesConfig(StoppingConfig):
    """Hyperparameters; defaults are the seed formula ([RS10] eq. 10-13) with PyBrain's step size."""

    learning_rate: float = 0.1  # PyBrain FiniteDifferences.learningRate (alpha)
    n_samples: int | None = None  # None = 2 (d + 1) (see module docstring); PyBrain batchSize = 10
    distribution: str = "gaussian"  # [RS10]: any non-degenerate design; PyBrain: "uniform"
    bias_column: bool = True  # [RS10] eq. 11: rows [delta, 1]; PyBrain: False
    decay: float = 1.0  # scale factor per perturbation; 1 = none; PyBrain gamma = 0.999
    normalize_gradient: bool = False  # step alpha * g / ||g|| instead of alpha * g
    nonfinite: str = "raise"  # or "penalty": NaN/inf returns replaced (see search.base)
    penalty: float | None = None  # for nonfinite="penalty"; None = worst finite return of the batch

    def __post_init__(self) -> None:
        super().__post_init__()  # the stopping-rule fields (search.stopping)
        check_positive("learning_rate", self.learning_rate)
        if self.n_samples is not None and (
            not isinstance(self.n_samples, (int, np.integer)) or isinstance(self.n_samples, bool) or self.n_samples < 1
        ):
            raise ValueError(f"n_samples must be None or an integer >= d + 1, got {self.n_samples!r}")
        check_choice("distribution", self.distribution, DISTRIBUTIONS)
        if not isinstance(self.bias_column, (bool, np.bool_)):
            raise ValueError(f"bias_column must be True or False, got {self.bias_column!r}")
        if not isinstance(self.normalize_gradient, (bool, np.bool_)):
            raise ValueError(f"normalize_gradient must be True or False, got {self.normalize_gradient!r}")
        if not (isinstance(self.decay, (int, float)) and 0 < self.decay <= 1):
            raise ValueError(f"decay must be a number in (0, 1], got {self.decay!r}")
        check_nonfinite_policy(self.nonfinite, self.penalty)

    @classmethod
    def pybrain(cls, **overrides) -> "FiniteDifferencesConfig":
        """PyBrain's variant (``fd.py``): uniform, decay 0.999 per perturbation, no bias, batch 10."""
        return replace(cls(distribution="uniform", decay=0.999, bias_column=False, n_samples=10), **overrides)


class FiniteDifferences(StoppingRules):
    """Ask/tell finite-difference gradient ascent; maximises returns.

    Args:
        mean: initial parameters ``theta`` ``(d,)``.
        std: perturbation scale, scalar or ``(d,)``; default 1.0 (PyBrain ``epsilon``).
        config: hyperparameters (``FiniteDifferencesConfig``); keyword overrides are accepted too.
    """

    def __init__(self, mean, std=1.0, config: FiniteDifferencesConfig | None = None, **overrides) -> None:
        self.config = resolve_config(FiniteDifferencesConfig, config, overrides)
        mean, scale = check_mean_std(mean, std)
        d = mean.shape[0]
        unknowns = d + 1 if self.config.bias_column else d  # columns of the design matrix
        self.population_size = 2 * (d + 1) if self.config.n_samples is None else int(self.config.n_samples)
        if self.population_size < unknowns:
            raise ValueError(
                f"n_samples must be >= {unknowns} (d{' + 1' if self.config.bias_column else ''}) "
                f"for a determined regression, got {self.population_size}"
            )
        self._mean, self._scale = mean, scale
        self.iteration = 0
        self.last_gradient: np.ndarray | None = None
        self.last_value: float | None = None  # beta[d], the regression's J(theta); None without bias column
        self._asked: np.ndarray | None = None
        self._deltas: np.ndarray | None = None
        self._init_stopping(scale)

    @property
    def mean(self) -> np.ndarray:
        """Current parameters ``theta`` ``(d,)`` (a copy)."""
        return self._mean.copy()

    @property
    def std(self) -> np.ndarray:
        """Current perturbation scale ``(d,)`` (Gaussian std or uniform half-width; a copy)."""
        return self._scale.copy()

    def ask(self, rng: np.random.Generator) -> np.ndarray:
        """``(N, d)`` rows ``theta + delta_i``; row ``i`` uses scale ``std * decay**i``."""
        n, d = self.population_size, self._mean.shape[0]
        unit = rng.standard_normal((n, d)) if self.config.distribution == "gaussian" else rng.uniform(-1.0, 1.0, (n, d))
        scales = self._scale * (self.config.decay ** np.arange(n))[:, None]
        self._deltas = unit * scales
        self._asked = self._mean + self._deltas
        return self._asked.copy()

    def gradient(self, deltas: np.ndarray, returns: np.ndarray) -> tuple[np.ndarray, float | None]:
        """Regress ``returns (N,)`` on ``deltas (N, d)`` ([RS10] eq. 13): ``(gradient (d,), J(theta))``."""
        d = deltas.shape[1]
        if not self.config.bias_column:  # PyBrain: rows delta_i only, beta = pinv(D) J
            return np.linalg.lstsq(deltas, returns, rcond=None)[0], None
        # Centring J changes only the bias coefficient (the ones column absorbs it) but makes
        # constant returns give an exactly zero gradient and keeps large offsets out of the solve.
        offset = float(np.mean(returns))
        design = np.hstack([deltas, np.ones((deltas.shape[0], 1))])
        beta = np.linalg.lstsq(design, returns - offset, rcond=None)[0]
        return beta[:d], float(beta[d]) + offset

    def tell(self, thetas, returns) -> None:
        """Step along the regression gradient from the returns ``(N,)`` of the asked ``thetas (N, d)``."""
        thetas, returns = checked_tell(self._asked, thetas, returns, self.config)
        cfg = self.config
        with np.errstate(over="ignore", invalid="ignore"):
            grad, value = self.gradient(self._deltas, returns)  # the drawn deltas, not thetas - theta (rounding)
            if cfg.normalize_gradient:
                norm = np.linalg.norm(grad)
                grad = grad / norm if np.isfinite(norm) and norm > 0 else grad
            mean = self._mean + cfg.learning_rate * grad  # eq. 10
            scale = self._scale * cfg.decay**self.population_size  # PyBrain: decay after each perturbation
        check_finite_state("FiniteDifferences", mean=mean, gradient=grad)
        self._mean, self._scale = mean, np.maximum(scale, np.finfo(float).tiny)
        self.last_gradient, self.last_value = grad, value
        self.iteration += 1
        self._asked = self._deltas = None
        self._told(returns)

    def state_dict(self) -> dict:
        return saved_state(self, mean=self._mean, std=self._scale, asked=self._asked, deltas=self._deltas,
                           **self._stopping_state())

    @classmethod
    def from_state_dict(cls, state: dict) -> "FiniteDifferences":
        opt = cls(state["mean"], state["std"], FiniteDifferencesConfig(**state["config"]))
        restore_progress(opt, state, "asked", "deltas")
        opt._restore_stopping(state)
        return opt
