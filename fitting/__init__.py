"""Fit the articulated Pinocchio hand to labelled 3D dots, frame by frame.

:class:`HandFitter` solves one frame (robust least squares with joint limits, an optional
Gaussian prior, a rigid initialisation when there is none); :class:`HandTracker` adds a
constant-velocity Kalman filter whose prediction is the next frame's prior and warm start.
:func:`calibrate_subject` (:mod:`fitting.subject`) estimates the wearer's hand and each
marker's offset from a calibration take; :class:`MarkerSet` is any set of points on links.
"""

from fitting.errors import FitError
from fitting.kinematics import ShapeKinematics, SymbolicKinematics
from fitting.markers import MarkerSet
from fitting.result import STATUSES, FitResult, NoSolutionFound
from fitting.solve import FitOptions, HandFitter, KalmanPrior
from fitting.subject import SubjectEstimate, SubjectOptions, calibrate_subject
from fitting.tracker import HandTracker, TrackerOptions

__all__ = [
    "STATUSES",
    "FitError",
    "FitOptions",
    "FitResult",
    "HandFitter",
    "HandTracker",
    "KalmanPrior",
    "MarkerSet",
    "NoSolutionFound",
    "ShapeKinematics",
    "SubjectEstimate",
    "SubjectOptions",
    "SymbolicKinematics",
    "TrackerOptions",
    "calibrate_subject",
]
