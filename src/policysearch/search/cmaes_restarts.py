"""CMA-ES's stopping rules and IPOP/BIPOP restarts, inside ask/tell (the mixin ``StoppingAndRestarts``
of ``policysearch.search.cmaes.CMAES``).

The stopping rules are those of every optimizer (``policysearch.search.stopping``), on by default
as in pycma, with CMA-ES's own forms: tolx also needs ``|sigma p_c,i| < tolx sigma0``, the
condition number is that of C (``D``), and noeffectaxis tests the principal axis
``i = generation mod n``: ``m + 0.1 sigma D_i b_i == m``. A BIPOP small run also stops at its
share of the budget (``maxiter``).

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

from policysearch.search.stopping import EPS, StoppingRules, extremes

RESTART_STRATEGIES = ("ipop", "bipop")
POPULATION_FACTOR = 2  # Auger & Hansen 2005 (and cma.fmin's incpopsize): lambda doubles per (large) restart


def check_restart_config(cfg) -> None:
    """``CMAESConfig``'s own restart check, beside ``check_restart_fields`` (ValueError)."""
    if cfg.restarts is not None and cfg.mu is not None:
        raise ValueError("mu cannot be combined with restarts: each restart's population uses mu = lambda // 2")


class StoppingAndRestarts(StoppingRules):
    """The stopping rules and restarts of ``CMAES`` (its attributes: ``config``, ``dim``, ``sigma``,
    ``C``, ``B``, ``D``, ``p_c``, ``_mean``, ``iteration``, ``population_size``, ``_set_population``)."""

    @property
    def stopping_enabled(self) -> bool:
        return True  # the histories are kept and stop() reported even with stop_rules=False (restarts, maxiter)

    def _restart_left(self, reasons: dict) -> bool:
        cfg = self.config
        if cfg.restarts == "bipop":  # max_restarts counts BIPOP's large runs
            return "maxfevals" not in reasons and self._bipop["large_runs"] < cfg.max_restarts
        return super()._restart_left(reasons)

    def _run_record(self, reasons: dict) -> dict:
        record = super()._run_record(reasons)
        if self.config.restarts == "bipop":
            record["regime"] = self._bipop["regime"]
        return record

    def _iteration_limit(self) -> int | None:
        return self._bipop["max_iterations"]  # a BIPOP small run's share of the budget

    def _extra_tolx_spread(self) -> float:
        return float(np.abs(self.p_c).max()) * self.sigma

    def _condition_exceeds(self, limit: float, smallest: float, largest: float) -> bool:
        return bool(self.D[-1] > math.sqrt(limit) * self.D[0])  # D ascending (eigh)

    def _noeffect_rules(self, out: dict, std: np.ndarray, smallest: float) -> None:
        m, n = self._mean, self.dim
        low, high = extremes(m)
        # x + d == x needs |d| <= eps |x| (half an ulp): a cheap necessary test skips the exact one
        reach = 2 * EPS * max(-low, high)
        i = self.iteration % n  # one principal axis per generation, as pycma
        step = 0.1 * self.sigma * self.D[i]
        if step <= math.sqrt(n) * reach and np.all(m == m + step * self.B[:, i]):  # some |b_ji| >= 1/sqrt(n)
            out["noeffectaxis"] = i
        if 0.2 * smallest <= reach:
            coords = np.flatnonzero(m == m + 0.2 * std)
            if coords.size:
                out["noeffectcoord"] = [int(c) for c in coords]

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
        self._mean = self._restart_mean(rng)
        self.sigma = self.sigma0 * sigma_factor
        self.C = self.C0.copy()
        self.p_sigma, self.p_c = np.zeros(self.dim), np.zeros(self.dim)
        self.B, self.D = np.eye(self.dim), np.sqrt(np.diag(self.C)).copy()
        self.eigen_iteration = 0
