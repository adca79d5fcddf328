"""Movement primitives: pure functions of their parameters."""

from policysearch.primitives.dmp import DMP, FORMULATIONS, DMPTrajectory, fit_weights
from policysearch.primitives.rhythmic import RhythmicDMP, fit_rhythmic_weights

__all__ = ["DMP", "DMPTrajectory", "FORMULATIONS", "RhythmicDMP", "fit_rhythmic_weights", "fit_weights"]
