"""A calibrated stereo camera pair in OpenCV's conventions, and its YAML file.

Conventions (those of ``cv2.stereoCalibrate``): camera frames have x right, y down, z
forward; the world frame is the left camera's; a point maps to the right camera as
``x_right = R @ x_left + T`` with ``T`` in metres; distortion is OpenCV's 5-coefficient
model ``(k1, k2, p1, p2, k3)``; pixel (0, 0) is the centre of the top-left pixel.

File format: OpenCV FileStorage YAML with the keys a ``cv2.stereoCalibrate`` user already
writes: ``K1``, ``D1``, ``K2``, ``D2`` (intrinsics and distortion of left and right),
``R``, ``T`` and ``image_width``, ``image_height``. ``T`` is in metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from capture.errors import RigError

DEFAULT_SIZE = (640, 480)
DEFAULT_HFOV_DEG = 60.0
DEFAULT_BASELINE_M = 0.060
#: Shortest baseline a rig may have [m]: below it depth is noise (and 0 is a unit slip).
MIN_BASELINE_M = 0.001
MAX_IMAGE_SIDE_PX = 100_000


@dataclass(frozen=True, eq=False)
class StereoRig:
    """Intrinsics and extrinsics of a stereo pair.

    Attributes
    ----------
    K_left, K_right : (3, 3) float64
        Camera matrices [px].
    dist_left, dist_right : (5,) float64
        OpenCV distortion ``(k1, k2, p1, p2, k3)``.
    R : (3, 3) float64
        Rotation of the left camera frame into the right camera frame.
    T : (3,) float64
        Translation [m]: ``x_right = R @ x_left + T``.
    image_size : (int, int)
        ``(width, height)`` [px] of both cameras.
    """

    K_left: np.ndarray
    dist_left: np.ndarray
    K_right: np.ndarray
    dist_right: np.ndarray
    R: np.ndarray
    T: np.ndarray
    image_size: tuple[int, int]

    def __post_init__(self) -> None:
        for name, shape in (
            ("K_left", (3, 3)),
            ("dist_left", (5,)),
            ("K_right", (3, 3)),
            ("dist_right", (5,)),
            ("R", (3, 3)),
            ("T", (3,)),
        ):
            value = getattr(self, name)
            try:
                a = np.array(value, dtype=np.float64).reshape(-1)
            except (TypeError, ValueError) as exc:
                raise RigError(f"{name} must be numeric, got {value!r}") from exc
            if a.size != math.prod(shape):
                raise RigError(f"{name} must have shape {shape}, got {np.shape(value)}")
            if not np.all(np.isfinite(a)):
                raise RigError(f"{name} contains NaN or infinite values")
            a = a.reshape(shape)
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        for name in ("K_left", "K_right"):
            K = getattr(self, name)
            if K[0, 0] <= 0 or K[1, 1] <= 0:
                raise RigError(
                    f"{name} must have positive focal lengths, got fx={K[0, 0]}, fy={K[1, 1]}"
                )
            if not np.allclose(K[2], [0.0, 0.0, 1.0]):
                raise RigError(f"{name} must have a last row (0, 0, 1), got {K[2].tolist()}")
        if not np.allclose(self.R @ self.R.T, np.eye(3), atol=1e-6) or np.linalg.det(self.R) < 0:
            raise RigError(f"R must be a rotation matrix, got {self.R.tolist()}")
        if np.linalg.norm(self.T) < MIN_BASELINE_M:
            raise RigError(
                f"T is {self.T.tolist()} m: a baseline under {MIN_BASELINE_M * 1e3:g} mm cannot "
                "triangulate (is T in metres? a calibration of two views of one camera?)"
            )
        size = tuple(self.image_size)
        if len(size) != 2 or not all(
            isinstance(v, int | np.integer) and 0 < v <= MAX_IMAGE_SIDE_PX for v in size
        ):
            raise RigError(
                f"image_size must be two integers (width, height) in [1, {MAX_IMAGE_SIDE_PX}], "
                f"got {self.image_size!r}"
            )
        object.__setattr__(self, "image_size", (int(size[0]), int(size[1])))

    @classmethod
    def default(cls, image_size: tuple[int, int] = DEFAULT_SIZE) -> StereoRig:
        """The default head-mounted pair: 640×480, 60° horizontal field of view, 60 mm.

        Both cameras are identical, parallel (``R`` = identity), the right camera 60 mm to
        the right of the left one (``T = (-0.06, 0, 0)``), and without lens distortion, so
        that rendered images are exact pinhole images; pass ``dist_left``/``dist_right``
        to :meth:`with_distortion` for a distorted rig.

        Another ``image_size`` (e.g. ``(1280, 720)``) scales the focal length with the
        image height, so the vertical field of view (46.8°) and so the hand's place in the
        image stay those of the default and a wider image sees more to the sides: the
        same scene at a higher resolution.
        """
        size = tuple(image_size)
        if len(size) != 2 or not all(isinstance(v, int) and 16 <= v <= 16384 for v in size):
            raise RigError(f"image_size must be (width, height) in pixels, got {image_size!r}")
        w, h = size
        f = 0.5 * DEFAULT_SIZE[0] / math.tan(math.radians(DEFAULT_HFOV_DEG) / 2)
        f *= h / DEFAULT_SIZE[1]
        K = np.array([[f, 0.0, (w - 1) / 2], [0.0, f, (h - 1) / 2], [0.0, 0.0, 1.0]])
        return cls(
            K_left=K,
            dist_left=np.zeros(5),
            K_right=K,
            dist_right=np.zeros(5),
            R=np.eye(3),
            T=np.array([-DEFAULT_BASELINE_M, 0.0, 0.0]),
            image_size=(w, h),
        )

    def with_distortion(self, dist_left: np.ndarray, dist_right: np.ndarray) -> StereoRig:
        """The same rig with other distortion coefficients ``(k1, k2, p1, p2, k3)``."""
        return StereoRig(
            self.K_left, dist_left, self.K_right, dist_right, self.R, self.T, self.image_size
        )

    @property
    def baseline_m(self) -> float:
        """Distance between the camera centres [m]."""
        return float(np.linalg.norm(self.T))

    @property
    def has_distortion(self) -> bool:
        """Whether either camera has a non-zero distortion coefficient."""
        return bool(np.any(self.dist_left != 0) or np.any(self.dist_right != 0))

    def camera(self, camera: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(K, dist, R_cam_left, t_cam_left_m)`` of ``"left"`` or ``"right"``."""
        if camera == "left":
            return self.K_left, self.dist_left, np.eye(3), np.zeros(3)
        if camera == "right":
            return self.K_right, self.dist_right, self.R, self.T
        raise RigError(f"camera must be 'left' or 'right', got {camera!r}")

    def centre_m(self, camera: str) -> np.ndarray:
        """Optical centre of a camera in the left camera frame [m]."""
        _, _, R, t = self.camera(camera)
        return -R.T @ t

    def project(self, xyz_cam_m: np.ndarray, camera: str = "left") -> np.ndarray:
        """Project points given in the left camera frame into a camera, with distortion.

        Parameters
        ----------
        xyz_cam_m : (N, 3) array
            Points in the left camera frame [m]; they should lie in front of the camera.
        camera : {"left", "right"}

        Returns
        -------
        (N, 2) float64
            Pixel positions ``(u, v)`` [px].
        """
        K, dist, R, t = self.camera(camera)
        p = np.asarray(xyz_cam_m, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3:
            raise RigError(f"xyz_cam_m must have shape (N, 3), got {p.shape}")
        if len(p) == 0:
            return np.zeros((0, 2))
        rvec, _ = cv2.Rodrigues(np.ascontiguousarray(R))
        uv, _ = cv2.projectPoints(p.reshape(-1, 1, 3), rvec, t.astype(np.float64), K, dist)
        return uv.reshape(-1, 2)


_KEYS = ("K1", "D1", "K2", "D2", "R", "T", "image_width", "image_height")


def save_rig(rig: StereoRig, path: str | Path) -> Path:
    """Write ``rig`` as OpenCV FileStorage YAML (keys in the module docstring)."""
    path = Path(path)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    if not fs.isOpened():
        raise RigError(f"cannot write rig file {str(path)!r}")
    try:
        fs.write("K1", rig.K_left)
        fs.write("D1", rig.dist_left.reshape(1, 5))
        fs.write("K2", rig.K_right)
        fs.write("D2", rig.dist_right.reshape(1, 5))
        fs.write("R", rig.R)
        fs.write("T", rig.T.reshape(3, 1))
        fs.write("image_width", int(rig.image_size[0]))
        fs.write("image_height", int(rig.image_size[1]))
    finally:
        fs.release()
    return path


def load_rig(path: str | Path) -> StereoRig:
    """Read a rig from OpenCV FileStorage YAML/XML.

    Raises
    ------
    RigError
        If the file is missing or unreadable, a key is missing, or a value has the wrong
        shape or is invalid (the message names the key).
    """
    path = Path(path)
    source = f"rig file {str(path)!r}"
    if not path.is_file():
        raise RigError(f"{source} does not exist")
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:  # cv2 wraps a parse error in SystemError
        raise RigError(f"{source} is not OpenCV FileStorage YAML: {exc}") from exc
    if not fs.isOpened():
        raise RigError(f"{source} is not OpenCV FileStorage YAML")
    try:
        values = {}
        for key in _KEYS:
            node = fs.getNode(key)
            if node.empty() or node.isNone():
                raise RigError(f"{source} lacks the key {key!r} (needs {', '.join(_KEYS)})")
            if key.startswith("image_"):
                if not node.isInt() and not node.isReal():
                    raise RigError(f"{source}: {key} must be a number")
                values[key] = node.real()
            else:
                m = node.mat() if node.isMap() else None
                if m is None:
                    raise RigError(f"{source}: {key} is not a matrix")
                values[key] = m
    finally:
        fs.release()
    shapes = {"K1": 9, "D1": 5, "K2": 9, "D2": 5, "R": 9, "T": 3}
    for key, n in shapes.items():
        if values[key].size != n:
            raise RigError(f"{source}: {key} has {values[key].size} values, expected {n}")
    w, h = values["image_width"], values["image_height"]
    for key, v in (("image_width", w), ("image_height", h)):
        if not (math.isfinite(v) and v == int(v) and 0 < v <= MAX_IMAGE_SIDE_PX):
            raise RigError(
                f"{source}: {key} must be an integer in [1, {MAX_IMAGE_SIDE_PX}], got {v}"
            )
    try:
        return StereoRig(
            K_left=values["K1"].reshape(3, 3),
            dist_left=values["D1"].reshape(5),
            K_right=values["K2"].reshape(3, 3),
            dist_right=values["D2"].reshape(5),
            R=values["R"].reshape(3, 3),
            T=values["T"].reshape(3),
            image_size=(int(w), int(h)),
        )
    except RigError as exc:
        key = {"K_left": "K1", "K_right": "K2", "dist_left": "D1", "dist_right": "D2", "R": "R"}
        msg = str(exc)
        for field, k in key.items():
            if msg.startswith(field):
                msg = f"{k} ({field}){msg[len(field) :]}"
        raise RigError(f"{source}: {msg}") from exc
