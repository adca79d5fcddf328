"""Movement primitives: pure functions of their parameters."""

from policysearch.primitives.dmp import DMP, FORMULATIONS, DMPTrajectory, fit_weights

__all__ = ["DMP", "DMPTrajectory", "FORMULATIONS", "fit_weights"]
