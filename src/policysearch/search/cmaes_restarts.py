"""CMA-ES stopping rules and IPOP/BIPOP restarts, inside ask/tell (the mixin ``StoppingAndRestarts``
of ``policysearch.search.cmaes.CMAES``).

Stopping rules ([Han16] Appendix B.3 "termination criteria", with pycma 4.6's names and default
thresholds; pycma's ``CMAEvolutionStrategy.stop()``): after each ``tell``, ``stop()`` returns the
rules that hold, ``{}`` while none does. f = -return throughout (ranges and medians of f):

    tolfun          range of the recent best f (the last 10 + 30 n / lambda generations) and range
                    of this generation's f both < tolfun (1e-11)
    tolfunhist      at least 10 recent best f recorded and their range < tolfunhist (1e-12)
    tolx            sigma sqrt(C_ii) and |sigma p_c,i| < tolx sigma0 in every coordinate (1e-11 sigma0)
    tolstagnation   over the last tolstagnation (100 + 100 n^1.5 / lambda) generations the medians of
                    the best and of the median f of its recent half are no better than of its older half
    tolconditioncov condition number of C > 1e14
    noeffectaxis    m + 0.1 sigma D_i b_i == m for the principal axis i = generation mod n
    noeffectcoord   m_i + 0.2 sigma sqrt(C_ii) == m_i for some coordinate i
    maxfevals       evaluations (over all restarts) >= max_evaluations, when given

Restarts (``restarts="ipop"`` or ``"bipop"``) happen inside ask/tell: when a rule ends a run and
restarts are left, ``stop()`` stays ``{}`` and the next ``ask`` starts a new run with a fresh
distribution (mean: the initial mean, as ``cma.fmin`` does with an array ``x0``, or uniform in
``restart_box``; sigma0 and C as at the start; paths zero) and the next population size:
IPOP (Auger & Hansen 2005, "A restart CMA evolution strategy with increasing population size")
doubles lambda at each restart; BIPOP (Hansen 2009, "Benchmarking a BI-population CMA-ES on the
BBOB-2009 function testbed") interlaces those large-population runs with small-population runs
(``lambda_s = floor(lambda0 (2^k)^(U^2))`` after k large runs, ``sigma = sigma0 10^(-2 U')``,
at most half the evaluations of the large runs so far), a small run whenever the small runs so
far (the first run counted as one) used fewer evaluations than the large ones, as ``cma.fmin``
with ``bipop=True``. ``max_restarts`` counts IPOP's restarts and BIPOP's large ones.
"""

from __future__ import annotations

import math

import numpy as np

from policysearch._validation import check_int

RESTART_STRATEGIES = ("ipop", "bipop")
POPULATION_FACTOR = 2  # Auger & Hansen 2005 (and cma.fmin's incpopsize): lambda doubles per (large) restart
EPS = float(np.finfo(float).eps)


def check_stopping_config(cfg) -> None:
    """Validate ``CMAESConfig``'s stopping-rule and restart fields (ValueError naming the expected form)."""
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
    check_int("max_restarts", cfg.max_restarts, 0)
    if cfg.restarts not in (None, *RESTART_STRATEGIES):
        raise ValueError(f"restarts must be unset (no restarts), 'ipop' or 'bipop', got {cfg.restarts!r}")
    if cfg.restarts is not None and cfg.mu is not None:
        raise ValueError("mu cannot be combined with restarts: each restart's population uses mu = lambda // 2")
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
            raise ValueError("restart_box needs restarts='ipop' or 'bipop' (it is where restarts start)")
        object.__setattr__(cfg, "restart_box", (low, high))  # TOML and JSON give a list


class StoppingAndRestarts:
    """The stopping rules and restarts of ``CMAES`` (its attributes: ``config``, ``dim``, ``sigma``,
    ``C``, ``B``, ``D``, ``p_c``, ``_mean``, ``iteration``, ``population_size``, ``_set_population``)."""

    def stop(self) -> dict:
        """The stopping rules that ended the search, ``{rule: value}`` (as pycma's ``es.stop()``);
        ``{}`` while it goes on, also when a run ended and a restart follows at the next ``ask``."""
        return dict(self._stop)

    def _new_run_history(self) -> None:
        """The f-value histories the stopping rules read, empty at the start of each run."""
        self.run_evaluations = 0
        self._recent_best: list[float] = []  # best f of the last history_length generations, newest first
        self._best_sampled: list[float] = []  # every 5th generation's best f, newest first (pycma's histbest)
        self._median_sampled: list[float] = []  # and its median f (histmedian)
        self._best_f = math.inf  # best f of this run, and the run's evaluations when it was found
        self._best_at = 0

    # ---- stopping rules and restarts ------------------------------------------------------------
    def _after_generation(self, f: np.ndarray, best: int) -> None:
        """Record the generation's f-values ``(N,)`` (``best``: index of the best), test the
        stopping rules; a run they end is followed by a restart while restarts are left."""
        self.evaluations += f.shape[0]
        if f[best] < self._best_f:  # pycma's best.evals: the evaluation that found the best so far
            self._best_f, self._best_at = float(f[best]), self.run_evaluations + best + 1
        self.run_evaluations += f.shape[0]
        self._recent_best.insert(0, float(f[best]))
        del self._recent_best[self.history_length:]
        if self.iteration % 5 == 0:  # pycma samples the long histories every 5th generation
            self._best_sampled.insert(0, float(f[best]))
            self._median_sampled.insert(0, float(np.median(f)))
            del self._best_sampled[20_000:], self._median_sampled[20_000:]
        reasons = self._stopping_rules(f)
        if not reasons:
            return
        cfg = self.config
        left = cfg.restarts is not None and "maxfevals" not in reasons and (
            len(self.runs) < cfg.max_restarts if cfg.restarts == "ipop" else self._bipop["large_runs"] < cfg.max_restarts)
        if not left:
            self._stop = reasons
            return
        self.runs.append({"population_size": self.population_size, "iterations": self.iteration,
                          "evaluations": self.run_evaluations, "regime": self._bipop["regime"] if cfg.restarts == "bipop"
                          else "ipop", "stop": reasons})
        self._restart_pending = True

    def _stopping_rules(self, f: np.ndarray) -> dict:
        """``{rule: value}`` of the rules that hold after this generation (module docstring)."""
        cfg, n, out = self.config, self.dim, {}
        if cfg.max_evaluations is not None and self.evaluations >= cfg.max_evaluations:
            out["maxfevals"] = self.evaluations
        limit = self._bipop["max_iterations"]  # a BIPOP small run's share of the budget
        if limit is not None and self.iteration >= limit:
            out["maxiter"] = limit
        if not cfg.stop_rules:
            return out
        recent = self._recent_best
        history_range = max(recent) - min(recent)
        if cfg.tolfun and history_range < cfg.tolfun and float(np.ptp(f)) < cfg.tolfun:
            out["tolfun"] = cfg.tolfun
        if cfg.tolfunhist and len(recent) > 9 and history_range < cfg.tolfunhist:
            out["tolfunhist"] = cfg.tolfunhist
        std = self.sigma * np.sqrt(np.diag(self.C))
        smallest, largest = float(std.min()), float(std.max())
        tolx = cfg.tolx * self.sigma0
        if cfg.tolx and largest < tolx and float(np.abs(self.p_c).max()) * self.sigma < tolx:
            out["tolx"] = largest
        if self._stagnated():
            out["tolstagnation"] = self.stagnation_generations
        if cfg.tolconditioncov and self.D[-1] > math.sqrt(cfg.tolconditioncov) * self.D[0]:  # D ascending (eigh)
            out["tolconditioncov"] = cfg.tolconditioncov
        if cfg.noeffect:
            m = self._mean
            # x + d == x needs |d| <= eps |x| (half an ulp): a cheap necessary test skips the exact one
            reach = 2 * EPS * float(np.abs(m).max())
            i = self.iteration % n  # one principal axis per generation, as pycma
            step = 0.1 * self.sigma * self.D[i]
            if step <= math.sqrt(n) * reach and np.all(m == m + step * self.B[:, i]):  # some |b_ji| >= 1/sqrt(n)
                out["noeffectaxis"] = i
            if 0.2 * smallest <= reach:
                coords = np.flatnonzero(m == m + 0.2 * std)
                if coords.size:
                    out["noeffectcoord"] = [int(c) for c in coords]
        return out

    def _stagnated(self) -> bool:
        """pycma's tolstagnation: the medians of the sampled best and median f over the newest
        ``l`` samples are no better than over the ``l`` before them (each sample is 5 generations,
        ``l`` covers half of tolstagnation generations), no new best for half of them, and the
        run is long enough (more than ``n (5 + 100 / lambda)`` generations, over 100 samples)."""
        T = self.stagnation_generations
        if not T:
            return False
        best, median, lam = self._best_sampled, self._median_sampled, self.population_size
        span = max(T / 5 / 2, len(best) / 10)
        if span > self.iteration:
            return False
        span = int(span)
        return bool(self.iteration > self.dim * (5 + 100 / lam) and (self.run_evaluations - self._best_at) / lam > T / 2
                    and len(best) > 100 and 2 * span < len(best)
                    and np.median(median[:span]) >= np.median(median[span:2 * span])
                    and np.median(best[:span]) >= np.median(best[span:2 * span]))

    def _restart(self, rng: np.random.Generator) -> None:
        """Start the next run: IPOP doubles lambda; BIPOP picks the regime by the evaluations each
        used so far (Hansen 2009), as ``cma.fmin(restarts=..., bipop=True)``."""
        cfg, lam0, last = self.config, self.population_size0, self.runs[-1]
        sigma_factor, max_iterations = 1.0, None
        if cfg.restarts == "ipop":
            lam = lam0 * POPULATION_FACTOR ** len(self.runs)
        else:
            state = self._bipop
            state[f"{last['regime']}_evaluations"] += last["evaluations"]
            if state["small_evaluations"] < max(1, state["large_evaluations"]):
                state["regime"] = "small"
                sigma_factor = 0.01 ** rng.uniform()  # sigma0 10^(-2U): a local search
                lam = int(lam0 * (POPULATION_FACTOR ** state["large_runs"]) ** (rng.uniform() ** 2))
                default_max = 100 + 150 * (self.dim + 3) ** 2 // math.sqrt(lam0)  # pycma's maxiter default
                max_iterations = min(default_max, 0.5 * state["large_evaluations"] / lam)  # generations
            else:
                state["regime"] = "large"
                state["large_runs"] += 1
                lam = lam0 * POPULATION_FACTOR ** state["large_runs"]
            state["max_iterations"] = max_iterations
        self._set_population(lam, lam // 2)
        if cfg.restart_box is None:
            self._mean = self.x0.copy()
        else:
            self._mean = rng.uniform(cfg.restart_box[0], cfg.restart_box[1], self.dim)
        self.sigma = self.sigma0 * sigma_factor
        self.C = self.C0.copy()
        self.p_sigma, self.p_c = np.zeros(self.dim), np.zeros(self.dim)
        self.B, self.D = np.eye(self.dim), np.sqrt(np.diag(self.C)).copy()
        self.iteration = self.eigen_iteration = 0
        self._restart_pending = False
        self._new_run_history()
