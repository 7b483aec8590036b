"""The stereo-camera protocol and its validation.

The project's rig class (``capture.StereoRig``) satisfies :class:`StereoCameras`
structurally; ``identify`` never imports it.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from ._errors import IdentifyError

__all__ = ["CheckedCameras", "StereoCameras", "check_cameras"]


@runtime_checkable
class StereoCameras(Protocol):
    """A calibrated stereo pair (OpenCV ``stereoCalibrate`` convention).

    Attributes
    ----------
    K_left, K_right : (3, 3) array
        Intrinsic matrices [px].
    dist_left, dist_right : (k,) array
        OpenCV distortion coefficients (k in 4, 5, 8, 12, 14), or empty.
    R : (3, 3) array
        Rotation from the left to the right camera frame.
    T : (3,) array
        Translation [m]; a point ``x_left`` in the left camera frame is
        ``x_right = R @ x_left + T`` in the right one.
    image_size : (width, height)
        Image size [px] of both cameras.
    """

    K_left: np.ndarray
    dist_left: np.ndarray
    K_right: np.ndarray
    dist_right: np.ndarray
    R: np.ndarray
    T: np.ndarray
    image_size: tuple[int, int]


class CheckedCameras:
    """Validated float64 copy of a :class:`StereoCameras` (internal)."""

    __slots__ = ("K_left", "K_right", "R", "T", "dist_left", "dist_right", "height", "width")

    def __init__(self, cams: StereoCameras) -> None:
        try:
            self.K_left = _mat(cams.K_left, "K_left", (3, 3))
            self.K_right = _mat(cams.K_right, "K_right", (3, 3))
            self.R = _mat(cams.R, "R", (3, 3))
            self.T = _mat(cams.T, "T", (3,))
            self.dist_left = _dist(cams.dist_left, "dist_left")
            self.dist_right = _dist(cams.dist_right, "dist_right")
            size = tuple(int(v) for v in cams.image_size)
        except AttributeError as exc:
            raise IdentifyError(
                f"cams must satisfy StereoCameras (K_left, dist_left, K_right, dist_right, R, T, "
                f"image_size); received {type(cams).__name__} without {exc.name!r}"
            ) from None
        except (TypeError, ValueError) as exc:
            if isinstance(exc, IdentifyError):
                raise
            raise IdentifyError(f"cams.image_size must be (width, height) ints: {exc}") from None
        if len(size) != 2 or size[0] <= 0 or size[1] <= 0:
            raise IdentifyError(
                f"cams.image_size must be (width, height) > 0; received {cams.image_size!r}"
            )
        self.width, self.height = size
        if abs(np.linalg.det(self.R) - 1.0) > 1e-6:
            raise IdentifyError(
                f"cams.R must be a rotation (det 1); received det {np.linalg.det(self.R):.6g}"
            )

    def check_image_shape(self, shape: tuple[int, ...], what: str) -> None:
        """Raise :class:`IdentifyError` unless ``shape[:2] == (height, width)``."""
        if tuple(shape[:2]) != (self.height, self.width):
            raise IdentifyError(
                f"{what} has size (width, height) = ({shape[1]}, {shape[0]}) but the rig's "
                f"image_size is ({self.width}, {self.height})"
            )


def check_cameras(cams: StereoCameras) -> CheckedCameras:
    """Validate ``cams`` and return float64 copies of its parameters."""
    if isinstance(cams, CheckedCameras):
        return cams
    return CheckedCameras(cams)


def _mat(value: object, name: str, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != shape or not np.all(np.isfinite(arr)):
        raise IdentifyError(
            f"cams.{name} must be a finite array of shape {shape}; received shape {arr.shape}"
        )
    return arr


def _dist(value: object, name: str) -> np.ndarray:
    arr = np.asarray(value if value is not None else (), dtype=np.float64).ravel()
    if arr.size not in (0, 4, 5, 8, 12, 14) or not np.all(np.isfinite(arr)):
        raise IdentifyError(
            f"cams.{name} must hold 0, 4, 5, 8, 12 or 14 finite OpenCV distortion "
            f"coefficients; received {arr.size}"
        )
    return arr
