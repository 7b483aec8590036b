"""How identification errors affect the fitted pose: the ``dotglove study`` instrument.

The paper (method.md §6) leaves open whether an articulated hand fitted to imperfectly
identified dots still recovers the hand. This module measures it on a take with truth.

Injected errors
---------------
Every frame starts from the glove dots seen by both cameras with their TRUE labels, at
their true positions plus triangulation-like noise (isotropic ``noise_lateral_m`` plus
``noise_depth_m`` along the left camera's viewing ray, where stereo is weakest). A share
``rate`` of those dots is then corrupted in one of the ways of :data:`KINDS`, and the
labelled dots are fitted twice: frame by frame from scratch (:class:`fitting.HandFitter`,
no prior) and tracked with the Kalman prior (:class:`fitting.tracker.HandTracker`). Both
fits see exactly the same corrupted labels.

End to end
----------
With images, the take also goes through the real identification: eq. (1), eq. (2) (from
scratch every frame) and tracking-by-fitting (the pipeline's merged labels), each followed
by the same two fits, so that each method's measured label error and pose error sit on
the same axes as the injected ones.

Reproducibility: all randomness comes from :class:`numpy.random.Generator` objects seeded
from ``(seed, stream, kind, rate, frame)``, so a condition's numbers do not depend on which
other conditions run, or in which order.
"""

from dotglove.study.report import parse_percentages, plot_study, register, write_study
from dotglove.study.results import (
    DROP_KINDS,
    FILES,
    KINDS,
    METHODS,
    METRICS,
    WRONG_KINDS,
    Condition,
    ConditionResult,
    StudyError,
    StudyOptions,
    StudyResult,
)
from dotglove.study.run import clean_frames, run_study

__all__ = [
    "DROP_KINDS",
    "FILES",
    "KINDS",
    "METHODS",
    "METRICS",
    "WRONG_KINDS",
    "Condition",
    "ConditionResult",
    "StudyError",
    "StudyOptions",
    "StudyResult",
    "clean_frames",
    "parse_percentages",
    "plot_study",
    "register",
    "run_study",
    "write_study",
]
