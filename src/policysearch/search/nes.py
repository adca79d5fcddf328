"""Natural Evolution Strategies ([WSPS08]): xNES and SNES.

Both draw ``z_k ~ N(0, I)``, shape the returns into rank utilities ``u_k`` (``rank_utilities``,
[WSG14] Table 1, so any monotone transform of R gives the same run) and follow the natural
gradient in local (whitened) coordinates ``theta = mu + A z`` ([GSYS10]), where the Fisher
matrix is the identity and the plain gradient already is the natural one.

* xNES ([GSYS10] Alg. 1; [WSG14] Alg. 5): full covariance ``A A^T`` with ``A = sigma B``,
  ``det B = 1``.
* SNES ([SGS11]; [WSG14] Alg. 6): one std per coordinate.

Both have the stopping rules of ``search.stopping`` (``stop_rules=True``) and IPOP restarts
(``restarts="ipop"``): a run a rule ends restarts from the initial mean and spread with twice
the population, as IPOP-CMA-ES (Auger & Hansen 2005).

Measured evaluation counts against the literature: ``docs/optimizers.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from policysearch._validation import check_mean_std, check_positive
from policysearch.errors import NonFiniteError
from policysearch.search.base import (
    check_finite_state,
    check_nonfinite_policy,
    checked_tell,
    resolve_config,
    restore_progress,
    saved_state,
)
from policysearch.search.shaping import rank_utilities
from policysearch.search.stacking import OptimizerStack
from policysearch.search.stopping import RestartConfig, StoppingRules, full_condition_exceeds


def default_population_size(dim: int) -> int:
    """``lambda = 4 + floor(3 ln d)`` ([WSG14] Table 1)."""
    return 4 + int(np.floor(3.0 * np.log(dim)))


def _check_common(population_size, eta_mu, nonfinite, penalty) -> None:
    if population_size is not None and (
        isinstance(population_size, bool) or not isinstance(population_size, (int, np.integer)) or population_size < 2
    ):
        raise ValueError(
            f"population_size must be None (4 + floor(3 ln d)) or an integer >= 2, got {population_size!r}"
        )
    check_positive("eta_mu", eta_mu)
    check_nonfinite_policy(nonfinite, penalty)


def _expm_symmetric(matrix: np.ndarray) -> np.ndarray:
    """``expm`` of a symmetric ``(..., d, d)`` matrix via ``V diag(e^w) V^T``, re-symmetrised."""
    matrix = 0.5 * (matrix + np.swapaxes(matrix, -1, -2))
    w, v = np.linalg.eigh(matrix)
    out = (v * np.exp(w)[..., None, :]) @ np.swapaxes(v, -1, -2)
    return 0.5 * (out + np.swapaxes(out, -1, -2))


@dataclass(frozen=True)
class XNESConfig(RestartConfig):
    """xNES hyperparameters; ``None`` means the dimension-dependent default of [WSG14] Table 1."""

    population_size: int | None = None  # Table 1: 4 + floor(3 ln d)
    eta_mu: float = 1.0  # Table 1: eta_mu = 1
    eta_sigma: float | None = None  # Table 1: 3(3 + ln d) / (5 d sqrt d) (PyBrain xnes.py: 0.6(3 + ln d)/(d sqrt d))
    eta_B: float | None = None  # Table 1: same as eta_sigma
    nonfinite: str = "raise"  # or "penalty": NaN/inf returns replaced (see search.base)
    penalty: float | None = None  # for nonfinite="penalty"; None = worst finite return of the batch

    def __post_init__(self) -> None:
        super().__post_init__()  # the stopping-rule fields (search.stopping)
        _check_common(self.population_size, self.eta_mu, self.nonfinite, self.penalty)
        for name in ("eta_sigma", "eta_B"):
            if getattr(self, name) is not None:
                check_positive(name, getattr(self, name))


class XNES(StoppingRules):
    """Exponential NES with a full covariance ``(sigma B)(sigma B)^T``; maximises returns.

    Args:
        mean: initial mean ``(d,)``.
        std: scalar or ``(d,)``; the initial ``A = diag(std)``, i.e. ``sigma`` = geometric mean
            of ``std`` and ``B = diag(std) / sigma`` (so ``det B = 1``).
        config: ``XNESConfig``; keyword overrides are accepted too.
    """

    def __init__(self, mean, std, config: XNESConfig | None = None, **overrides) -> None:
        self.config = resolve_config(XNESConfig, config, overrides)
        self._mean, std = check_mean_std(mean, std)
        d = self._mean.shape[0]
        self.sigma = float(np.exp(np.mean(np.log(std))))
        self.B = np.diag(std / self.sigma)
        cfg = self.config
        rate = 3.0 * (3.0 + np.log(d)) / (5.0 * d * np.sqrt(d))
        self.population_size = cfg.population_size or default_population_size(d)
        self.eta_sigma = float(cfg.eta_sigma or rate)
        self.eta_B = float(cfg.eta_B or rate)
        self.iteration = 0
        self._init_stopping(std)
        self._init_restarts()
        self._initial_spread = (self.sigma, self.B.copy())
        self._asked: np.ndarray | None = None
        self._z: np.ndarray | None = None

    @property
    def dim(self) -> int:
        return self._mean.shape[0]

    @property
    def mean(self) -> np.ndarray:
        return self._mean.copy()

    @property
    def cov(self) -> np.ndarray:
        """``A A^T`` with ``A = sigma B``, ``(d, d)``."""
        a = self.sigma * self.B
        return a @ a.T

    @property
    def std(self) -> np.ndarray:
        """Marginal standard deviations ``sqrt(diag cov)``, ``(d,)``."""
        return self.sigma * np.sqrt(np.add.reduce(self.B**2, axis=1))  # np.sum without its wrapper

    def ask(self, rng: np.random.Generator) -> np.ndarray:
        """``(population_size, d)`` samples ``x_k = mu + sigma B z_k`` ([WSG14] Alg. 5); a pending
        restart first starts the next run."""
        if self._restart_pending:
            self._ipop_restart(rng)
        self._z = rng.standard_normal((self.population_size, self.dim))
        self._asked = self._mean + self.sigma * self._z @ self.B.T
        return self._asked.copy()

    def tell(self, thetas, returns) -> None:
        """Natural-gradient step from the returns ``(N,)`` of the asked ``thetas (N, d)``."""
        thetas, returns = checked_tell(self._asked, thetas, returns, self.config)
        z, d, eye = self._z, self.dim, np.eye(self.dim)
        u = rank_utilities(returns)  # [WSG14] Table 1
        # [WSG14] Alg. 5 ([GSYS10] Alg. 1): gradients in local coordinates
        g_delta = u @ z
        g_m = (z * u[:, None]).T @ z - u.sum() * eye  # sum_k u_k (z_k z_k^T - I)
        g_sigma = np.trace(g_m) / d
        g_b = g_m - g_sigma * eye
        # [WSG14] Alg. 5: the updates of mu, sigma and B
        with np.errstate(over="ignore", invalid="ignore"):
            mean = self._mean + self.config.eta_mu * self.sigma * (self.B @ g_delta)
            sigma = self.sigma * np.exp(0.5 * self.eta_sigma * g_sigma)
            b = self.B @ _expm_symmetric(0.5 * self.eta_B * g_b)
            # tr(G_B) = 0 keeps det B = 1 in exact arithmetic; undo rounding drift
            sign, logdet = np.linalg.slogdet(b)
            if sign > 0 and logdet != 0.0:
                b = b / np.exp(logdet / d)
        check_finite_state("XNES", mean=mean, sigma=np.array(sigma), B=b)
        if sign <= 0 or sigma <= 0:
            raise NonFiniteError("XNES collapsed: sigma underflowed to 0 or B became singular (stop earlier)")
        self._mean, self.sigma, self.B = mean, float(sigma), b
        self.iteration += 1
        self._asked = self._z = None
        self._told(returns)

    def _reset_spread(self) -> None:
        self.sigma, self.B = self._initial_spread[0], self._initial_spread[1].copy()

    def _condition_exceeds(self, limit: float, smallest: float, largest: float) -> bool:
        return full_condition_exceeds(self, limit, smallest, largest, lambda: self.B)  # cov = sigma^2 B B^T

    @staticmethod
    def stacked(optimizers: list) -> "XNESStack | None":
        """An ``XNESStack`` of ``optimizers`` (the runner's lock-step fast path, ``search.stacking``), or
        None (restarts, which change the population; configs, dimensions or populations that differ;
        samples pending)."""
        return XNESStack(optimizers) if _stackable(optimizers) else None

    def state_dict(self) -> dict:
        return saved_state(self, mean=self._mean, sigma=self.sigma, B=self.B, asked=self._asked, z=self._z,
                           initial_sigma=self._initial_spread[0], initial_B=self._initial_spread[1],
                           **self._restart_state(), **self._stopping_state())

    @classmethod
    def from_state_dict(cls, state: dict) -> "XNES":
        opt = cls(state["mean"], 1.0, XNESConfig(**state["config"]))
        opt.sigma = float(state["sigma"])
        opt.B = np.array(state["B"], dtype=float).reshape(opt.dim, opt.dim)
        restore_progress(opt, state, "asked", "z")
        opt._restore_stopping(state)
        if opt._restore_restart(state):
            opt._initial_spread = (float(state["initial_sigma"]),
                                   np.array(state["initial_B"], dtype=float).reshape(opt.dim, opt.dim))
        else:
            opt._initial_spread = (opt.sigma, opt.B.copy())
        return opt


def _stackable(optimizers: list) -> bool:
    """Can NES ``optimizers`` be stacked: at least two, of one config, dimension and population, none with
    samples pending, and no restarts (a restart changes the population)?"""
    first = optimizers[0]
    return len(optimizers) >= 2 and first.config.restarts is None and not any(
        o.config != first.config or o.dim != first.dim or o.population_size != first.population_size
        or o._asked is not None for o in optimizers)


class _NESStack(OptimizerStack):
    """What the NES stacks share: the last ask's ``z`` ``(len(rows), N, d)``, pending with its samples."""

    _z: np.ndarray | None = None

    def _pending_back(self, opt, position: int) -> None:
        super()._pending_back(opt, position)
        opt._z = self._z[position].copy()


class XNESStack(_NESStack):
    """``XNES`` repetitions as a stack (``search.stacking``): means ``(R, d)``, sigmas ``(R,)``, ``B (R, d, d)``;
    each step of ``XNES.tell`` batched (stacked BLAS products, ``eigh`` and ``slogdet`` give each slice's own bits)."""

    def __init__(self, optimizers: list) -> None:
        super().__init__(optimizers)
        opts = self.optimizers
        self.normals_shape = (opts[0].population_size, opts[0].dim)
        self.means, self.Bs = np.stack([o._mean for o in opts]), np.stack([o.B for o in opts])
        self.sigmas = np.array([o.sigma for o in opts])

    def _sample(self, rows, z: np.ndarray) -> np.ndarray:
        self._z = z  # XNES.ask: x_k = mu + sigma B z_k
        sigmas, Bs = self.gather(self.sigmas, rows), self.gather(self.Bs, rows)
        return self.gather(self.means, rows)[:, None, :] + (sigmas[:, None, None] * z) @ Bs.transpose(0, 2, 1)

    def _update(self, rows: list[int], positions, returns: np.ndarray):
        sel, opt = None if positions is None else rows, self.optimizers[0]
        means, sigmas, Bs = self.gather(self.means, sel), self.gather(self.sigmas, sel), self.gather(self.Bs, sel)
        z = self._z if positions is None else self._z[positions]
        d, eye = means.shape[1], np.eye(means.shape[1])
        u = rank_utilities(returns)  # (R, N)
        g_delta = (u[:, None, :] @ z)[:, 0, :]
        g_m = (z * u[:, :, None]).transpose(0, 2, 1) @ z - np.add.reduce(u, axis=1)[:, None, None] * eye
        g_sigma = np.trace(g_m, axis1=1, axis2=2) / d
        g_b = g_m - g_sigma[:, None, None] * eye
        with np.errstate(over="ignore", invalid="ignore"):
            new_means = means + (opt.config.eta_mu * sigmas)[:, None] * (Bs @ g_delta[:, :, None])[:, :, 0]
            new_sigmas = sigmas * np.exp(0.5 * opt.eta_sigma * g_sigma)
            new_Bs = Bs @ _expm_symmetric(0.5 * opt.eta_B * g_b)
            sign, logdet = np.linalg.slogdet(new_Bs)
            drift = (sign > 0) & (logdet != 0.0)
            new_Bs = np.where(drift[:, None, None], new_Bs / np.exp(logdet / d)[:, None, None], new_Bs)
        ok = self.finite_rows(returns, new_means, new_sigmas, new_Bs) & (sign > 0) & (new_sigmas > 0)
        self._store(rows, positions, ok, means=new_means, sigmas=new_sigmas, Bs=new_Bs)
        return ok

    def marginal_stds(self, rows) -> np.ndarray:
        """``XNES.std`` of each row: ``sigma sqrt(diag B B^T)``."""
        return self.gather(self.sigmas, rows)[:, None] * np.sqrt(np.add.reduce(self.gather(self.Bs, rows) ** 2, axis=2))

    def _write_back(self, row: int, opt, copy: bool = False) -> None:
        opt._mean = self.means[row].copy() if copy else self.means[row]
        opt.sigma, opt.B = float(self.sigmas[row]), self.Bs[row].copy() if copy else self.Bs[row]


@dataclass(frozen=True)
class SNESConfig(RestartConfig):
    """SNES hyperparameters; ``None`` means the dimension-dependent default of [WSG14] Table 1."""

    population_size: int | None = None  # Table 1: 4 + floor(3 ln d)
    eta_mu: float = 1.0  # Table 1: eta_mu = 1
    eta_sigma: float | None = None  # Table 1: (3 + ln d) / (5 sqrt d) (PyBrain snes.py: 0.6(3 + ln d)/(3 sqrt d))
    nonfinite: str = "raise"  # or "penalty": NaN/inf returns replaced (see search.base)
    penalty: float | None = None  # for nonfinite="penalty"; None = worst finite return of the batch

    def __post_init__(self) -> None:
        super().__post_init__()  # the stopping-rule fields (search.stopping)
        _check_common(self.population_size, self.eta_mu, self.nonfinite, self.penalty)
        if self.eta_sigma is not None:
            check_positive("eta_sigma", self.eta_sigma)


class SNES(StoppingRules):
    """Separable NES over ``N(mu, diag sigma^2)``; maximises returns.

    Args:
        mean: initial mean ``(d,)``.
        std: initial standard deviation, scalar or ``(d,)`` (the literature starts at 1).
        config: ``SNESConfig``; keyword overrides are accepted too.
    """

    def __init__(self, mean, std, config: SNESConfig | None = None, **overrides) -> None:
        self.config = resolve_config(SNESConfig, config, overrides)
        self._mean, self._std = check_mean_std(mean, std)
        d = self._mean.shape[0]
        self.population_size = self.config.population_size or default_population_size(d)
        self.eta_sigma = float(self.config.eta_sigma or (3.0 + np.log(d)) / (5.0 * np.sqrt(d)))
        self.iteration = 0
        self._init_stopping(self._std)
        self._init_restarts()
        self._initial_std = self._std.copy()
        self._asked: np.ndarray | None = None
        self._z: np.ndarray | None = None

    @property
    def dim(self) -> int:
        return self._mean.shape[0]

    @property
    def mean(self) -> np.ndarray:
        return self._mean.copy()

    @property
    def std(self) -> np.ndarray:
        return self._std.copy()

    def ask(self, rng: np.random.Generator) -> np.ndarray:
        """``(population_size, d)`` samples ``x_k = mu + sigma * z_k`` ([WSG14] Alg. 6); a pending
        restart first starts the next run."""
        if self._restart_pending:
            self._ipop_restart(rng)
        self._z = rng.standard_normal((self.population_size, self.dim))
        self._asked = self._mean + self._std * self._z
        return self._asked.copy()

    def tell(self, thetas, returns) -> None:
        """Natural-gradient step from the returns ``(N,)`` of the asked ``thetas (N, d)``."""
        thetas, returns = checked_tell(self._asked, thetas, returns, self.config)
        z = self._z
        u = rank_utilities(returns)  # [WSG14] Table 1
        # [WSG14] Alg. 6 ([SGS11])
        with np.errstate(over="ignore", invalid="ignore"):
            mean = self._mean + self.config.eta_mu * self._std * (u @ z)
            std = self._std * np.exp(0.5 * self.eta_sigma * (u @ (z**2 - 1.0)))
        check_finite_state("SNES", mean=mean, std=std)
        if np.any(std <= 0):
            raise NonFiniteError("SNES collapsed: a standard deviation underflowed to 0 (stop earlier)")
        self._mean, self._std = mean, std
        self.iteration += 1
        self._asked = self._z = None
        self._told(returns)

    def _reset_spread(self) -> None:
        self._std = self._initial_std.copy()

    @staticmethod
    def stacked(optimizers: list) -> "SNESStack | None":
        """An ``SNESStack`` of ``optimizers`` (``search.stacking``), or None (as ``XNES.stacked``)."""
        return SNESStack(optimizers) if _stackable(optimizers) else None

    def state_dict(self) -> dict:
        return saved_state(self, mean=self._mean, std=self._std, asked=self._asked, z=self._z,
                           initial_std=self._initial_std, **self._restart_state(), **self._stopping_state())

    @classmethod
    def from_state_dict(cls, state: dict) -> "SNES":
        opt = cls(state["mean"], state["std"], SNESConfig(**state["config"]))
        restore_progress(opt, state, "asked", "z")
        opt._restore_stopping(state)
        if opt._restore_restart(state):
            opt._initial_std = np.array(state["initial_std"], dtype=float)
        return opt


class SNESStack(_NESStack):
    """``SNES`` repetitions as a stack (``search.stacking``): means and stds ``(R, d)``."""

    def __init__(self, optimizers: list) -> None:
        super().__init__(optimizers)
        opts = self.optimizers
        self.normals_shape = (opts[0].population_size, opts[0].dim)
        self.means, self.stds = np.stack([o._mean for o in opts]), np.stack([o._std for o in opts])

    def _sample(self, rows, z: np.ndarray) -> np.ndarray:
        self._z = z  # SNES.ask: x_k = mu + sigma * z_k
        return self.gather(self.means, rows)[:, None, :] + self.gather(self.stds, rows)[:, None, :] * z

    def _update(self, rows: list[int], positions, returns: np.ndarray):
        sel, opt = None if positions is None else rows, self.optimizers[0]
        means, stds = self.gather(self.means, sel), self.gather(self.stds, sel)
        z = self._z if positions is None else self._z[positions]
        u = rank_utilities(returns)[:, None, :]  # (R, 1, N)
        with np.errstate(over="ignore", invalid="ignore"):
            new_means = means + opt.config.eta_mu * stds * (u @ z)[:, 0, :]
            new_stds = stds * np.exp(0.5 * opt.eta_sigma * (u @ (z**2 - 1.0))[:, 0, :])
        ok = self.finite_rows(returns, new_means, new_stds) & (new_stds > 0).all(axis=1)
        self._store(rows, positions, ok, means=new_means, stds=new_stds)
        return ok

    def _write_back(self, row: int, opt, copy: bool = False) -> None:
        opt._mean = self.means[row].copy() if copy else self.means[row]
        opt._std = self.stds[row].copy() if copy else self.stds[row]
