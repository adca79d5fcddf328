"""Search distributions and the ask/tell optimizers that update them: episodic optimizers
(``Optimizer``: ask parameter vectors, tell returns) and step-based learners (``StepLearner``:
ask a policy, tell its ``Episodes``).

The names are imported on first use (PEP 562): the optimizers' modules pull in scipy.linalg
and scipy.optimize (~0.8 s), which a run of one optimizer, or the CLI, need not pay for all.
"""

from __future__ import annotations

from policysearch._lazy import lazy_exports

_WHERE = {
    "CMAES": "policysearch.search.cmaes",
    "CMAESConfig": "policysearch.search.cmaes",
    "ContextualREPS": "policysearch.search.contextual_reps",
    "ContextualREPSConfig": "policysearch.search.contextual_reps",
    "DiagonalGaussian": "policysearch.search.gaussian",
    "FiniteDifferences": "policysearch.search.finite_differences",
    "FiniteDifferencesConfig": "policysearch.search.finite_differences",
    "FullGaussian": "policysearch.search.gaussian",
    "Optimizer": "policysearch.search.base",
    "PGPE": "policysearch.search.pgpe",
    "PGPEConfig": "policysearch.search.pgpe",
    "PIBB": "policysearch.search.weighted",
    "PIBBConfig": "policysearch.search.weighted",
    "PoWER": "policysearch.search.weighted",
    "PoWERConfig": "policysearch.search.weighted",
    "PolicyGradient": "policysearch.search.policy_gradient",
    "PolicyGradientConfig": "policysearch.search.policy_gradient",
    "REPS": "policysearch.search.reps",
    "REPSConfig": "policysearch.search.reps",
    "RWR": "policysearch.search.weighted",
    "RWRConfig": "policysearch.search.weighted",
    "SNES": "policysearch.search.nes",
    "SNESConfig": "policysearch.search.nes",
    "StepENAC": "policysearch.search.step_based",
    "StepENACConfig": "policysearch.search.step_based",
    "StepLearner": "policysearch.search.step_based",
    "StepREINFORCE": "policysearch.search.step_based",
    "StepREINFORCEConfig": "policysearch.search.step_based",
    "XNES": "policysearch.search.nes",
    "XNESConfig": "policysearch.search.nes",
    "rank_utilities": "policysearch.search.shaping",
    "reps_weights": "policysearch.search.reps",
    "weighted_ml": "policysearch.search.gaussian",
}

__all__ = sorted(_WHERE)
__getattr__, __dir__ = lazy_exports(__name__, _WHERE)
