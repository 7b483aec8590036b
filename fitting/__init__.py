"""Fit the articulated Pinocchio hand to labelled 3D dots, frame by frame.

:class:`HandFitter` solves one frame (robust least squares with joint limits, an optional
Gaussian prior, a rigid initialisation when there is none); :class:`HandTracker` adds a
constant-velocity Kalman filter whose prediction is the next frame's prior and warm start.
"""

from fitting.errors import FitError
from fitting.kinematics import SymbolicKinematics
from fitting.result import STATUSES, FitResult, NoSolutionFound
from fitting.solve import FitOptions, HandFitter, KalmanPrior
from fitting.tracker import HandTracker, TrackerOptions

__all__ = [
    "STATUSES",
    "FitError",
    "FitOptions",
    "FitResult",
    "HandFitter",
    "HandTracker",
    "KalmanPrior",
    "NoSolutionFound",
    "SymbolicKinematics",
    "TrackerOptions",
]
