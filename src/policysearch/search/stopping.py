"""Stopping rules for every episodic optimizer (the mixin ``StoppingRules`` and its config fields
``StoppingConfig``), as pycma defines them ([Han16] Appendix B.3 "termination criteria"; pycma
4.6's names and default thresholds, its ``CMAEvolutionStrategy.stop()``).

After each ``tell``, ``stop()`` returns the rules that hold, ``{}`` while none does. f = -return
throughout; n the dimension, lambda the samples told per generation, sigma0 the initial std (the
geometric mean of a vector):

    tolfun          range of the recent best f (the last 10 + 30 n / lambda generations) and range
                    of this generation's f both < tolfun (1e-11); with one sample a generation, a
                    full history of them
    tolfunhist      at least 10 recent best f recorded and their range < tolfunhist (1e-12)
    tolx            every marginal std < tolx sigma0 (1e-11 sigma0; CMA-ES: and |sigma p_c,i|)
    tolstagnation   over the last tolstagnation (100 + 100 n^1.5 / lambda) generations the medians of
                    the best and of the median f of its recent half are no better than of its older half
    tolconditioncov condition number of the covariance > 1e14 (a full one: exactly every 10th
                    generation, its diagonal's bound in between)
    noeffectcoord   m_i + 0.2 std_i == m_i for some coordinate i
    noeffectaxis    (CMA-ES only: it keeps the eigendecomposition) m + 0.1 sigma D_i b_i == m
    maxfevals       evaluations >= max_evaluations, when given

The rules are on by default for CMA-ES (as pycma) and off (``stop_rules=False``) for the others,
whose literature runs a fixed budget: the reproductions' learning curves keep their length.
``max_evaluations`` applies either way, and ``restarts`` turn the rules on. A stopped optimizer still asks and tells; the runner ends
the repetition (``experiments.jobs.mark_done``).

Restarts (``RestartConfig``: CMA-ES, xNES and SNES, the evolution strategies with a population
size to grow): with ``restarts="ipop"`` (Auger & Hansen 2005, "A restart CMA evolution strategy
with increasing population size"), a run that a rule ends while restarts are left is recorded in
``runs``, ``stop()`` stays ``{}``, and the next ``ask`` starts a fresh run: the initial mean (or a
point uniform in ``restart_box``), the initial spread, and twice the last population size. The
budget (``max_evaluations``, the runner's rollouts) and the generator are shared, so a restarted
search is reproducible and resumes bit for bit. CMA-ES adds BIPOP (``search.cmaes_restarts``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from policysearch._validation import check_int

EPS = float(np.finfo(float).eps)


@dataclass(frozen=True)
class StoppingConfig:
    """The stopping-rule fields every episodic optimizer's config inherits (module docstring); a
    tolerance of 0 turns its rule off."""

    stop_rules: bool = False  # True: the rules below end the search (CMA-ES: True, as pycma; restarts imply it)
    tolfun: float = 1e-11
    tolfunhist: float = 1e-12
    tolx: float = 1e-11  # relative to sigma0 ([Han16] B.3: TolX is a multiple of sigma0)
    tolstagnation: int | None = None  # generations; None: 100 + 100 n^1.5 / lambda (pycma)
    tolconditioncov: float = 1e14
    noeffect: bool = True  # the noeffectcoord (and CMA-ES's noeffectaxis) rules
    max_evaluations: int | None = None  # None: no limit

    def __post_init__(self) -> None:
        check_stopping_fields(self)


@dataclass(frozen=True)
class RestartConfig(StoppingConfig):
    """The stopping-rule fields and the restart fields of an optimizer that restarts (module docstring)."""

    RESTART_STRATEGIES: ClassVar[tuple] = ("ipop",)
    restarts: str | None = None  # None: no restarts; "ipop"
    max_restarts: int = 9  # restarts at most (cma.fmin's maxrestarts)
    restart_box: tuple | None = None  # (low, high): each restart's mean uniform in [low, high]^n; None: initial mean

    def __post_init__(self) -> None:
        super().__post_init__()
        check_restart_fields(self)


def check_restart_fields(cfg) -> None:
    """Validate the ``RestartConfig`` fields (ValueError naming the expected form)."""
    check_int("max_restarts", cfg.max_restarts, 0)
    strategies = type(cfg).RESTART_STRATEGIES
    if cfg.restarts not in (None, *strategies):
        names = [repr(s) for s in strategies]
        choices = f"{', '.join(names[:-1])} or {names[-1]}" if len(names) > 1 else f"or {names[0]}"
        raise ValueError(f"restarts must be unset (no restarts){',' if len(names) > 1 else ''} {choices}, "
                         f"got {cfg.restarts!r}")
    box = cfg.restart_box
    if box is not None:
        expected = "restart_box must be unset or [low, high], two finite numbers with low < high"
        if not isinstance(box, (list, tuple)) or len(box) != 2 or not all(
                isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) for v in box):
            raise ValueError(f"{expected}, got {box!r}")
        low, high = float(box[0]), float(box[1])
        if not (math.isfinite(low) and math.isfinite(high) and low < high):
            raise ValueError(f"{expected}, got {box!r}")
        if cfg.restarts is None:
            raise ValueError("restart_box needs restarts (it is where restarts start)")
        object.__setattr__(cfg, "restart_box", (low, high))  # TOML and JSON give a list


def check_stopping_fields(cfg) -> None:
    """Validate the ``StoppingConfig`` fields (ValueError naming the expected form)."""
    for name in ("stop_rules", "noeffect"):
        if not isinstance(getattr(cfg, name), (bool, np.bool_)):
            raise ValueError(f"{name} must be True or False, got {getattr(cfg, name)!r}")
    for name in ("tolfun", "tolfunhist", "tolx", "tolconditioncov"):
        value = getattr(cfg, name)
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) or not (
                0 <= value < math.inf):
            raise ValueError(f"{name} must be a finite number >= 0 (0 turns the rule off), got {value!r}")
    check_int("tolstagnation", cfg.tolstagnation, 0, allow_none=True)
    check_int("max_evaluations", cfg.max_evaluations, 1, allow_none=True)


SMALL = 100  # arrays up to this length: Python's min/max on a list (numpy's reductions cost ~3 us a call)
CONDITION_INTERVAL = 10  # generations between exact condition numbers of a full covariance


def extremes(values: np.ndarray) -> tuple[float, float]:
    """``(min, max)`` of a 1-D array, as floats."""
    if values.shape[0] <= SMALL:
        listed = values.tolist()
        return min(listed), max(listed)
    return float(np.minimum.reduce(values)), float(np.maximum.reduce(values))


def full_condition_exceeds(opt, limit: float, smallest: float, largest: float, factor) -> bool:
    """``_condition_exceeds`` of a full covariance ``A A^T``: at least (largest / smallest)^2 (its
    diagonal's ratio bounds it from below), exactly ``(s_max / s_min)^2`` from the singular values
    of the factor ``factor()`` ``(d, d)`` every CONDITION_INTERVAL generations (pycma, too, reads
    a lazily refreshed eigendecomposition)."""
    if largest > math.sqrt(limit) * smallest:
        return True
    if opt.iteration % CONDITION_INTERVAL:
        return False
    singular = np.linalg.svd(factor(), compute_uv=False)
    return bool(singular[0] > math.sqrt(limit) * singular[-1])


class StoppingRules:
    """The stopping rules of an optimizer (module docstring). Its class has ``config`` (with the
    ``StoppingConfig`` fields), ``iteration``, ``mean`` and ``std``; its ``__init__`` calls
    ``_init_stopping(std)``, its ``tell`` ends with ``_told(returns)`` and its
    state carries ``_stopping_state()`` (``_restore_stopping`` reads it back). A full covariance
    overrides ``_condition_exceeds``."""

    def _init_stopping(self, std: np.ndarray) -> None:
        self.sigma0 = float(np.exp(np.mean(np.log(std))))  # tolx's scale
        self.evaluations = 0
        self._stop: dict = {}
        self._history_population = 0  # lambda the history constants were set for
        self.runs: list[dict] = []  # runs ended by a stopping rule and followed by a restart
        self._restart_pending = False
        self._new_run_history()

    def _search_dim(self) -> int:
        """n: the optimizer's ``dim`` where it has one (CMA-ES, NES), else the mean's length."""
        dim = getattr(self, "dim", None)
        return dim if dim is not None else self.mean.shape[0]

    def stop(self) -> dict:
        """The stopping rules that ended the search, ``{rule: value}`` (as pycma's ``es.stop()``);
        ``{}`` while it goes on."""
        return dict(self._stop)

    @property
    def stopping_enabled(self) -> bool:
        """Can ``stop()`` become non-empty (rules on, or an evaluation limit)?"""
        return bool(self._rules_on() or self.config.max_evaluations is not None)

    def _rules_on(self) -> bool:
        """``stop_rules``, or restarts (a rule ends each of their runs)."""
        cfg = self.config
        return bool(cfg.stop_rules or getattr(cfg, "restarts", None) is not None)

    def _set_history_constants(self, lam: int) -> None:
        """pycma's defaults that depend on lambda: the recent-best history length and tolstagnation."""
        n, cfg = self._search_dim(), self.config
        self._history_population = lam
        self.history_length = int(10 + 30 * n / lam)
        self.stagnation_generations = (cfg.tolstagnation if cfg.tolstagnation is not None
                                       else int(100 + 100 * n**1.5 / lam))
        self._medians_stagnant = None  # its span depends on tolstagnation

    def _new_run_history(self) -> None:
        """The f-value histories the stopping rules read, empty at the start of each run."""
        self.run_evaluations = 0
        self._recent_best: list[float] = []  # best f of the last history_length generations, newest first
        self._best_sampled: list[float] = []  # every 5th generation's best f, newest first (pycma's histbest)
        self._median_sampled: list[float] = []  # and its median f (histmedian)
        self._best_f = math.inf  # best f of this run, and the run's evaluations when it was found
        self._best_at = 0
        self._medians_stagnant: bool | None = None  # the median test of _stagnated on the sampled histories

    def _told(self, returns: np.ndarray) -> None:
        """The end of ``tell``, with the (finite) returns ``(N,)`` it used: ``_after_generation``.
        Without rules or limit only the evaluations are counted."""
        if not self.stopping_enabled:
            self.evaluations += returns.shape[0]
            return
        self._after_generation(-returns, None)

    def _after_generation(self, f: np.ndarray, best: int | None) -> None:
        """Record the generation's f-values ``(N,)`` (``best``: index of the best, None: the first
        smallest f) and test the rules."""
        reasons = self._stopping_rules(self._record_generation(f, best))
        if not reasons:
            return
        if not self._restart_left(reasons):
            self._stop = reasons
            return
        self.runs.append(self._run_record(reasons))
        self._restart_pending = True

    # ---- restarts -------------------------------------------------------------------------------
    def _restart_left(self, reasons: dict) -> bool:
        """May the run these rules ended be followed by a restart (IPOP: fewer than max_restarts so far)?"""
        cfg = self.config
        return getattr(cfg, "restarts", None) is not None and "maxfevals" not in reasons and (
            len(self.runs) < cfg.max_restarts)

    def _run_record(self, reasons: dict) -> dict:
        return {"population_size": self.population_size, "iterations": self.iteration,
                "evaluations": self.run_evaluations, "regime": "ipop", "stop": reasons}

    def _init_restarts(self) -> None:
        """Where IPOP's runs start (an optimizer with ``_mean``, ``population_size`` and
        ``_reset_spread``): the initial mean ``x0`` and population size ``population_size0``."""
        self.x0, self.population_size0 = self._mean.copy(), self.population_size

    def _ipop_restart(self, rng: np.random.Generator) -> None:
        """Start the next IPOP run: its mean (``_restart_mean``), twice the last population size
        (Auger & Hansen 2005), the initial spread (``_reset_spread``)."""
        self._mean = self._restart_mean(rng)
        self.population_size = self.population_size0 * 2 ** len(self.runs)
        self._reset_spread()

    def _restart_state(self) -> dict:
        return {"population_size": self.population_size, "x0": self.x0}

    def _restore_restart(self, state: dict) -> bool:
        """Read ``_restart_state()`` back; False for a state of older code (no restarts)."""
        if "x0" not in state:
            return False
        self.population_size, self.x0 = int(state["population_size"]), np.array(state["x0"], dtype=float)
        return True

    def _restart_mean(self, rng: np.random.Generator) -> np.ndarray:
        """Start the next run's bookkeeping (generations, histories); its mean: the initial mean
        ``x0``, or uniform in ``restart_box`` (drawn from ``rng``)."""
        box = self.config.restart_box
        self.iteration = 0
        self._restart_pending = False
        self._new_run_history()
        return self.x0.copy() if box is None else rng.uniform(box[0], box[1], self.x0.shape[0])

    def _record_generation(self, f: np.ndarray, best: int | None) -> list:
        """Add the generation to the histories; returns its f-values as a list."""
        values = f.tolist()
        n = len(values)
        if n != self._history_population:
            self._set_history_constants(n)
        self.evaluations += n
        if best is None:
            top = min(values)
            best = values.index(top)  # the first best, as np.argmax of the returns
        else:
            top = values[best]
        if top < self._best_f:  # pycma's best.evals: the evaluation that found the best so far
            self._best_f, self._best_at = top, self.run_evaluations + best + 1
        self.run_evaluations += n
        self._recent_best.insert(0, top)
        del self._recent_best[self.history_length:]
        if self.iteration % 5 == 0:  # pycma samples the long histories every 5th generation
            ordered = sorted(values)  # np.median's value, bit for bit, without its 15 us of wrappers
            self._best_sampled.insert(0, top)
            self._median_sampled.insert(0, ordered[n // 2] if n % 2 else (ordered[n // 2 - 1] + ordered[n // 2]) / 2)
            del self._best_sampled[20_000:], self._median_sampled[20_000:]
            self._medians_stagnant = None  # the histories changed
        return values

    # ---- the rules ------------------------------------------------------------------------------
    def _iteration_limit(self) -> int | None:
        """A run's generation limit (CMA-ES's BIPOP small runs), None: none."""
        return None

    def _extra_tolx_spread(self) -> float:
        """A spread besides the marginal stds that tolx needs below its bound (CMA-ES: sigma p_c)."""
        return 0.0

    def _condition_exceeds(self, limit: float, smallest: float, largest: float) -> bool:
        """Condition number of the covariance > ``limit``, given the smallest and largest marginal
        std; a diagonal covariance: (largest / smallest)^2."""
        return largest > math.sqrt(limit) * smallest

    def _noeffect_rules(self, out: dict, std: np.ndarray, smallest: float) -> None:
        """noeffectcoord (module docstring) into ``out``."""
        m = self.mean
        low, high = extremes(m)
        # x + d == x needs |d| <= eps |x| (half an ulp): a cheap necessary test skips the exact one
        if 0.2 * smallest <= 2 * EPS * max(-low, high):
            coords = np.flatnonzero(m == m + 0.2 * std)
            if coords.size:
                out["noeffectcoord"] = [int(c) for c in coords]

    def _stopping_rules(self, f: list) -> dict:
        """``{rule: value}`` of the rules that hold after this generation, whose f-values are ``f``
        (module docstring)."""
        cfg, out = self.config, {}
        if cfg.max_evaluations is not None and self.evaluations >= cfg.max_evaluations:
            out["maxfevals"] = self.evaluations
        limit = self._iteration_limit()
        if limit is not None and self.iteration >= limit:
            out["maxiter"] = limit
        if not self._rules_on():
            return out
        recent = self._recent_best
        # one sample a generation (PoWER) has no spread of its own: the whole history must be flat
        flat_now = bool(cfg.tolfun) and (len(f) > 1 or len(recent) == self.history_length) and (
            max(f) - min(f) < cfg.tolfun)
        long_enough = bool(cfg.tolfunhist) and len(recent) > 9
        # the history's range is at least its newest step: a pass over it only where it can decide
        if (flat_now or long_enough) and (len(recent) < 2 or abs(recent[0] - recent[1]) < max(cfg.tolfun, cfg.tolfunhist)):
            history_range = max(recent) - min(recent)
            if flat_now and history_range < cfg.tolfun:
                out["tolfun"] = cfg.tolfun
            if long_enough and history_range < cfg.tolfunhist:
                out["tolfunhist"] = cfg.tolfunhist
        std = self.std
        smallest, largest = extremes(std)
        tolx = cfg.tolx * self.sigma0
        if cfg.tolx and largest < tolx and self._extra_tolx_spread() < tolx:
            out["tolx"] = largest
        if self._stagnated(len(f)):
            out["tolstagnation"] = self.stagnation_generations
        if cfg.tolconditioncov and self._condition_exceeds(cfg.tolconditioncov, smallest, largest):
            out["tolconditioncov"] = cfg.tolconditioncov
        if cfg.noeffect:
            self._noeffect_rules(out, std, smallest)
        return out

    def _stagnated(self, lam: int) -> bool:
        """pycma's tolstagnation: the medians of the sampled best and median f over the newest
        ``l`` samples are no better than over the ``l`` before them (each sample is 5 generations,
        ``l`` covers half of tolstagnation generations), no new best for half of them, and the
        run is long enough (more than ``n (5 + 100 / lambda)`` generations, over 100 samples)."""
        T = self.stagnation_generations
        if not T:
            return False
        best, median = self._best_sampled, self._median_sampled
        span = max(T / 5 / 2, len(best) / 10)
        if span > self.iteration:
            return False
        span = int(span)
        if not (self.iteration > self._search_dim() * (5 + 100 / lam) and (self.run_evaluations - self._best_at) / lam > T / 2
                and len(best) > 100 and 2 * span < len(best)):
            return False
        if self._medians_stagnant is None:  # the histories (and so span) change every 5th generation only
            self._medians_stagnant = bool(np.median(median[:span]) >= np.median(median[span:2 * span])
                                          and np.median(best[:span]) >= np.median(best[span:2 * span]))
        return self._medians_stagnant

    # ---- state ----------------------------------------------------------------------------------
    def _stopping_state(self) -> dict:
        """What ``state_dict`` saves of the rules' histories (plain data)."""
        return dict(sigma0=self.sigma0, evaluations=self.evaluations, run_evaluations=self.run_evaluations,
                    recent_best=np.array(self._recent_best), best_sampled=np.array(self._best_sampled),
                    median_sampled=np.array(self._median_sampled), best_f=self._best_f, best_at=self._best_at,
                    stop=dict(self._stop), runs=[dict(r) for r in self.runs], restart_pending=self._restart_pending)

    def _restore_stopping(self, state: dict) -> None:
        """Read ``_stopping_state()`` back from ``state``; a state of older code (no histories) keeps
        them empty."""
        if "evaluations" not in state:
            return
        self.sigma0 = float(state["sigma0"])
        self.evaluations, self.run_evaluations = int(state["evaluations"]), int(state["run_evaluations"])
        self._recent_best = [float(v) for v in np.asarray(state["recent_best"], dtype=float)]
        self._best_sampled = [float(v) for v in np.asarray(state["best_sampled"], dtype=float)]
        self._median_sampled = [float(v) for v in np.asarray(state["median_sampled"], dtype=float)]
        self._medians_stagnant = None
        self._best_f, self._best_at = float(state["best_f"]), int(state["best_at"])
        self._stop = dict(state["stop"])
        self.runs = [dict(r) for r in state.get("runs", [])]
        self._restart_pending = bool(state.get("restart_pending", False))
