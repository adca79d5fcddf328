"""Controllers (deterministic, flat parameters: linear, MLP and the recurrent Jordan network) and
the explorers that make them stochastic policies with log-likelihood scores. They know nothing of
tasks or learning."""

from policysearch.policies.controllers import LinearController, MLPController
from policysearch.policies.explorers import (
    EXPLORERS,
    CorrelatedActionNoise,
    GaussianActionNoise,
    HeldActionNoise,
    StateDependentExploration,
)
from policysearch.policies.recurrent import JordanController
from policysearch.policies.stochastic import StochasticPolicy, episode_scores

__all__ = ["EXPLORERS", "CorrelatedActionNoise", "GaussianActionNoise", "HeldActionNoise", "JordanController", "LinearController",
           "MLPController", "StateDependentExploration", "StochasticPolicy", "episode_scores"]
