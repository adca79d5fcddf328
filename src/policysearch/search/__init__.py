"""Search distributions and the ask/tell optimizers that update them: episodic optimizers
(``Optimizer``: ask parameter vectors, tell returns) and step-based learners (``StepLearner``:
ask a policy, tell its ``Episodes``)."""

from policysearch.search.base import Optimizer
from policysearch.search.cmaes import CMAES, CMAESConfig
from policysearch.search.finite_differences import FiniteDifferences, FiniteDifferencesConfig
from policysearch.search.gaussian import DiagonalGaussian, FullGaussian, weighted_ml
from policysearch.search.nes import SNES, XNES, SNESConfig, XNESConfig
from policysearch.search.pgpe import PGPE, PGPEConfig
from policysearch.search.policy_gradient import PolicyGradient, PolicyGradientConfig
from policysearch.search.contextual_reps import ContextualREPS, ContextualREPSConfig
from policysearch.search.reps import REPS, REPSConfig, reps_weights
from policysearch.search.shaping import rank_utilities
from policysearch.search.step_based import StepENAC, StepENACConfig, StepLearner, StepREINFORCE, StepREINFORCEConfig
from policysearch.search.weighted import PIBB, RWR, PIBBConfig, PoWER, PoWERConfig, RWRConfig

__all__ = [
    "StepENAC",
    "StepENACConfig",
    "StepLearner",
    "StepREINFORCE",
    "StepREINFORCEConfig",
    "CMAES",
    "CMAESConfig",
    "ContextualREPS",
    "ContextualREPSConfig",
    "PIBB",
    "PIBBConfig",
    "PoWER",
    "PoWERConfig",
    "REPS",
    "REPSConfig",
    "RWR",
    "RWRConfig",
    "DiagonalGaussian",
    "FiniteDifferences",
    "FiniteDifferencesConfig",
    "FullGaussian",
    "Optimizer",
    "PGPE",
    "PGPEConfig",
    "PolicyGradient",
    "PolicyGradientConfig",
    "SNES",
    "SNESConfig",
    "XNES",
    "XNESConfig",
    "rank_utilities",
    "reps_weights",
    "weighted_ml",
]
