"""What the viewer draws: one frame's hand and dots, and the stereo rig.

The viewer takes plain arrays (it imports neither ``identify`` nor ``fitting`` nor ``synth``);
these two frozen dataclasses validate them once, at the boundary.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from handmodel import DIGITS
from handmodel.errors import DotGloveError

NQ = 27  # the hand's configuration size: wrist pose (7) + 20 joint angles
#: Per-digit statuses the viewer colours (those of :mod:`fitting.digits`).
DIGIT_STATUSES = ("tracked", "uncertain", "lost")


class ViewerError(DotGloveError, ValueError):
    """Data handed to the viewer is malformed, or the viewer's server failed."""


def _array(name: str, value: Any, shape: tuple[int | None, ...], dtype: type) -> np.ndarray:
    a = np.asarray(value, dtype=dtype)
    ok = a.ndim == len(shape) and all(
        s is None or s == n for s, n in zip(shape, a.shape, strict=True)
    )
    if not ok:
        want = str(tuple("N" if s is None else s for s in shape)).replace("'", "")
        raise ViewerError(f"{name} must have shape {want}, got {a.shape}")
    if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
        raise ViewerError(f"{name} contains NaN or infinite values")
    a = a.copy()
    a.setflags(write=False)
    return a


#: RGB in [0, 1] of a digit by status; tracked digits keep the hand's own colour.
DIGIT_COLOURS_RGB: dict[str, tuple[float, float, float]] = {
    "uncertain": (1.0, 0.55, 0.0),
    "lost": (0.85, 0.1, 0.1),
}


def _q(name: str, value: Any) -> np.ndarray:
    q = _array(name, value, (NQ,), float)
    if abs(np.linalg.norm(q[3:7]) - 1.0) > 1e-6:
        raise ViewerError(f"{name}: wrist quaternion must be unit length, got {q[3:7]}")
    return q


@dataclass(frozen=True, eq=False)
class FrameView:
    """One frame as the viewer shows it. All positions in the world (= left camera) frame.

    Attributes
    ----------
    q : (27,) array
        Fitted hand configuration (Pinocchio layout, wrist pose [m] then angles [rad]).
    dots_xyz_cam_m : (N, 3) array
        Detected, triangulated dots [m].
    dots_hue_deg : (N,) array
        Their measured hue [deg], 0..360 (paper scale: red 0, green 120, blue 240).
    model_xyz : (N, 3) array or None
        Position [m] of each dot's assigned model dot on the fitted hand; rows of
        unlabelled dots are ignored.
    labels : (N,) int array or None
        Assigned glove dot id per detected dot, -1 for unlabelled.
    correct : (N,) bool array or None
        Whether each label is right (known only on synthetic data).
    outlier : (N,) bool array or None
        Whether the fit rejected the dot as an outlier.
    q_truth : (27,) array or None
        Ground-truth configuration, drawn as a translucent ghost.
    digit_status : dict or None
        ``{digit: "tracked" | "uncertain" | "lost"}``; uncertain and lost digits are
        drawn in warning colours (:data:`DIGIT_COLOURS_RGB`).
    """

    q: np.ndarray
    dots_xyz_cam_m: np.ndarray
    dots_hue_deg: np.ndarray
    model_xyz: np.ndarray | None = None
    labels: np.ndarray | None = None
    correct: np.ndarray | None = None
    outlier: np.ndarray | None = None
    q_truth: np.ndarray | None = None
    digit_status: dict[str, str] | None = None

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "q", _q("q", self.q))
        xyz = _array("dots_xyz_cam_m", np.reshape(self.dots_xyz_cam_m, (-1, 3)), (None, 3), float)
        n = xyz.shape[0]
        s(self, "dots_xyz_cam_m", xyz)
        s(self, "dots_hue_deg", _array("dots_hue_deg", self.dots_hue_deg, (n,), float))
        if self.model_xyz is not None:
            model = np.reshape(self.model_xyz, (-1, 3))
            s(self, "model_xyz", _array("model_xyz", model, (n, 3), float))
        if self.labels is not None:
            labels = np.asarray(self.labels)
            if labels.dtype.kind not in "iu":
                raise ViewerError(f"labels must be integers, got dtype {labels.dtype}")
            s(self, "labels", _array("labels", labels, (n,), np.int64))
        for name in ("correct", "outlier"):
            value = getattr(self, name)
            if value is not None:
                s(self, name, _array(name, value, (n,), bool))
        if self.q_truth is not None:
            s(self, "q_truth", _q("q_truth", self.q_truth))
        if self.digit_status is not None:
            status = dict(self.digit_status)
            bad = {k: v for k, v in status.items() if k not in DIGITS or v not in DIGIT_STATUSES}
            if bad:
                raise ViewerError(
                    f"digit_status maps digits {DIGITS} to one of {DIGIT_STATUSES}; got {bad}"
                )
            s(self, "digit_status", status)

    @property
    def n_dots(self) -> int:
        """Number of detected dots N."""
        return int(self.dots_xyz_cam_m.shape[0])

    def labelled(self) -> np.ndarray:
        """(N,) bool: dots that carry a label (all of them when there are no labels)."""
        if self.labels is None:
            return np.ones(self.n_dots, dtype=bool)
        return self.labels >= 0


@dataclass(frozen=True, eq=False)
class StereoRig:
    """The two calibrated cameras, to draw as frusta.

    Attributes
    ----------
    K_left, K_right : (3, 3) arrays
        Intrinsics [px].
    R : (3, 3) array
        Rotation from the left to the right camera frame (OpenCV ``stereoCalibrate``):
        ``x_right = R @ x_left + T``.
    T : (3,) array
        Translation [m] of that map.
    image_size : (2,) ints
        ``(width, height)`` [px].
    """

    K_left: np.ndarray
    K_right: np.ndarray
    R: np.ndarray
    T: np.ndarray
    image_size: tuple[int, int]

    def __post_init__(self) -> None:
        s = object.__setattr__
        for name in ("K_left", "K_right", "R"):
            s(self, name, _array(name, getattr(self, name), (3, 3), float))
        s(self, "T", _array("T", np.reshape(self.T, (-1,)), (3,), float))
        if not np.allclose(self.R @ self.R.T, np.eye(3), atol=1e-6):
            raise ViewerError(f"R must be a rotation matrix, got {self.R.tolist()}")
        size = tuple(int(v) for v in np.reshape(self.image_size, (-1,)))
        if len(size) != 2 or min(size) <= 0:
            raise ViewerError(f"image_size must be (width, height) > 0, got {self.image_size}")
        s(self, "image_size", size)

    @classmethod
    def from_any(cls, rig: Any) -> StereoRig:
        """Accept a :class:`StereoRig` or any object with the same five attributes."""
        if isinstance(rig, StereoRig):
            return rig
        try:
            return cls(rig.K_left, rig.K_right, rig.R, rig.T, rig.image_size)
        except AttributeError as exc:
            raise ViewerError(
                f"a stereo rig needs K_left, K_right, R, T and image_size; {type(rig).__name__} "
                f"lacks one: {exc}"
            ) from exc
