"""What a fit returns: :class:`FitResult`, its statuses, and :class:`NoSolutionFound`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from fitting.errors import FitError

#: Statuses a :class:`FitResult` can carry.
STATUSES = ("ok", "not_enough_dots", "failed", "implausible", "predicted")
_NV = 26


class NoSolutionFound(FitError):
    """The fit did not produce a usable pose; ``result`` is the solver's last answer."""

    def __init__(self, message: str, result: FitResult) -> None:
        super().__init__(message)
        self.result = result


@dataclass(frozen=True)
class FitResult:
    """One frame's fitted hand.

    Attributes
    ----------
    q : (27,) float
        Configuration: wrist position in the camera frame [m], wrist quaternion (x, y, z,
        w), 20 joint angles [rad] in ``joint_names`` order. All NaN when there is no
        estimate at all (no dots and no prior).
    joint_names : tuple of str
        Names of ``q[7:]``.
    T_cam_wrist : (4, 4) float
        Wrist pose in the camera frame [m].
    model_ids : (N,) int
        The glove dot ids that were given, in input order.
    residuals_m : (N,) float
        Distance of each dot's model point from its target at ``q`` [m].
    outlier : (N,) bool
        Dots the fit rejects (distance above ``FitOptions.outlier_m``).
    cost : float
        Final objective (robust data term in units of σ² plus prior term).
    status : str
        "ok", "not_enough_dots", "failed", "implausible" or "predicted" (a tracker's
        prediction, no fit this frame).
    message : str
        Why the status is not "ok" (empty when it is).
    iterations : int
        Gauss–Newton iterations.
    converged : bool
        Whether the step became smaller than the tolerance.
    time_s : float
        Wall time of the fit [s].
    information : (26, 26) float
        Gauss–Newton information ``JᵀWJ`` of the data term alone at ``q`` [1/m², 1/rad²]
        (zeros when there was no fit).
    covariance : (26, 26) float or None
        Posterior covariance of the tangent error at ``q`` [m², rad²]: the inverse of the
        data information plus the prior's (the Kalman prediction's, or the weak pull
        toward the start without one). What a joint's or a fingertip's confidence is read
        from (:mod:`fitting.digits`). None when unknown.
    prior_information : (26, 26) float or None
        What the prior contributed to that posterior [1/m², 1/rad²] (the Kalman
        prediction's information, the weak pull, a coupling prior), so that
        ``inv(information + prior_information)`` is ``covariance``. None when unknown.
    """

    q: np.ndarray
    joint_names: tuple[str, ...]
    T_cam_wrist: np.ndarray
    model_ids: np.ndarray
    residuals_m: np.ndarray
    outlier: np.ndarray
    cost: float
    status: str
    message: str = ""
    iterations: int = 0
    converged: bool = False
    time_s: float = 0.0
    information: np.ndarray = field(default_factory=lambda: np.zeros((_NV, _NV)))
    covariance: np.ndarray | None = None
    prior_information: np.ndarray | None = None

    @property
    def ok(self) -> bool:
        """True when the status is "ok"."""
        return self.status == "ok"

    @property
    def angles(self) -> dict[str, float]:
        """Joint angles [rad] by name."""
        return dict(zip(self.joint_names, self.q[7:].tolist(), strict=True))

    @property
    def inlier_rms_m(self) -> float:
        """RMS distance of the inlier dots [m] (NaN if none)."""
        r = self.residuals_m[~self.outlier]
        return float(np.sqrt(np.mean(r**2))) if r.size else math.nan

    def raise_for_status(self) -> FitResult:
        """Return ``self`` if the status is "ok", else raise :class:`NoSolutionFound`."""
        if not self.ok:
            raise NoSolutionFound(f"fit status {self.status!r}: {self.message}", self)
        return self
