"""The recording format ("take"), shared by rendered and real recordings.

A take is a folder::

    take/
      rig.yaml          the calibration (capture.rig, OpenCV FileStorage YAML)   required
      take.json         {"format": "dotglove-take", "version": 1, "fps": 30.0,
                         "n_frames": F, "layout": "png"|"video"|"sbs",
                         "source": "synth"|"camera"|…, "motion": …, "seed": …,
                         "hand": {"length_m", "breadth_m"}, "glove": …}     optional
      left/000000.png … right/000000.png …   PNG sequences, or
      left.mp4, right.mp4                    one video per camera, or
      stereo.mp4                             one side-by-side video (left | right)
      truth.npz         ground truth (below)                                     optional
      truth_left.npz    a two-hand take's left hand (same format; truth.npz the right's)

``truth.npz`` holds ``joint_names`` (27 configuration coordinate names: x, y, z, qx, qy,
qz, qw, then the 20 joints), ``q`` (F, 27), ``dot_ids`` (M,), ``xyz_cam_m`` (F, M, 3)
dot centres in the left camera frame [m], ``visible_left``/``visible_right`` (F, M) bool
and ``uv_left_px``/``uv_right_px`` (F, M, 2) [px] (projected with distortion).

Videos are written with OpenCV's ``mp4v`` codec, which is lossy: use PNG where exact
pixels matter. Frames are read lazily with OpenCV, the same way for every layout.
"""

from __future__ import annotations

import json
import logging
import math
import zipfile
import zlib
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from capture.errors import RigError, TakeError
from capture.rig import StereoRig, load_rig, save_rig

log = logging.getLogger(__name__)

TAKE_FORMAT = "dotglove-take"
TAKE_VERSION = 1
LAYOUTS = ("png", "video", "sbs")
#: The left hand's truth of a two-hand take, beside ``truth.npz`` (the right hand's).
LEFT_TRUTH_FILE = "truth_left.npz"
#: Names of the 7 wrist coordinates that precede the joint angles in ``q``.
ROOT_COORDS = ("x", "y", "z", "qx", "qy", "qz", "qw")


@dataclass(frozen=True, eq=False)
class Truth:
    """Ground truth of a take, F frames of M dots.

    Attributes
    ----------
    joint_names : tuple of str
        Names of the 27 columns of ``q`` (``ROOT_COORDS`` then the 20 joints).
    q : (F, 27) float64
        Pinocchio configurations, wrist pose in the left camera frame [m, rad].
    dot_ids : (M,) int64
        Glove dot ids, the order of the dot axis below.
    xyz_cam_m : (F, M, 3) float64
        Dot centres in the left camera frame [m].
    visible_left, visible_right : (F, M) bool
        Dot centre faces the camera and passes the depth test.
    uv_left_px, uv_right_px : (F, M, 2) float64
        Dot centres projected into each image, with distortion [px].
    """

    joint_names: tuple[str, ...]
    q: np.ndarray
    dot_ids: np.ndarray
    xyz_cam_m: np.ndarray
    visible_left: np.ndarray
    visible_right: np.ndarray
    uv_left_px: np.ndarray
    uv_right_px: np.ndarray

    def __post_init__(self) -> None:
        F, M = np.shape(self.visible_left)[:2] if np.ndim(self.visible_left) == 2 else (-1, -1)
        expected = {
            "q": (F, len(self.joint_names)),
            "dot_ids": (M,),
            "xyz_cam_m": (F, M, 3),
            "visible_left": (F, M),
            "visible_right": (F, M),
            "uv_left_px": (F, M, 2),
            "uv_right_px": (F, M, 2),
        }
        for name, shape in expected.items():
            if np.shape(getattr(self, name)) != shape or F < 0:
                raise TakeError(
                    f"truth {name} has shape {np.shape(getattr(self, name))}, expected {shape}"
                )
        object.__setattr__(self, "joint_names", tuple(str(n) for n in self.joint_names))

    @property
    def n_frames(self) -> int:
        """Number of frames F."""
        return int(self.q.shape[0])

    @staticmethod
    def stack(joint_names: Sequence[str], dot_ids: np.ndarray, frames: Sequence[Any]) -> Truth:
        """Truth from per-frame ``(q, RenderedFrame)`` pairs."""
        return Truth(
            joint_names=tuple(joint_names),
            q=np.stack([q for q, _ in frames]),
            dot_ids=np.asarray(dot_ids, dtype=np.int64),
            xyz_cam_m=np.stack([f.xyz_cam_m for _, f in frames]),
            visible_left=np.stack([f.visible_left for _, f in frames]),
            visible_right=np.stack([f.visible_right for _, f in frames]),
            uv_left_px=np.stack([f.uv_left_px for _, f in frames]),
            uv_right_px=np.stack([f.uv_right_px for _, f in frames]),
        )


def save_truth(truth: Truth, path: str | Path) -> Path:
    """Write ``truth`` as ``.npz`` (compressed)."""
    path = Path(path)
    np.savez_compressed(
        path,
        joint_names=np.asarray(truth.joint_names),
        q=truth.q,
        dot_ids=truth.dot_ids,
        xyz_cam_m=truth.xyz_cam_m,
        visible_left=truth.visible_left,
        visible_right=truth.visible_right,
        uv_left_px=truth.uv_left_px,
        uv_right_px=truth.uv_right_px,
    )
    return path


def load_truth(path: str | Path) -> Truth:
    """Read a ``truth.npz``; :class:`TakeError` if it is unreadable or inconsistent."""
    path = Path(path)
    try:
        # Our own handle: np.load leaks its own when the zip is torn.
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as exc:
        raise TakeError(f"truth file {str(path)!r} is not readable: {exc}") from exc
    keys = (
        "joint_names",
        "q",
        "dot_ids",
        "xyz_cam_m",
        "visible_left",
        "visible_right",
        "uv_left_px",
        "uv_right_px",
    )
    missing = [k for k in keys if k not in data]
    if missing:
        raise TakeError(f"truth file {str(path)!r} lacks {missing}")
    try:
        data["joint_names"] = tuple(str(n) for n in np.atleast_1d(data["joint_names"]).tolist())
    except TypeError as exc:
        raise TakeError(f"truth file {str(path)!r}: joint_names is not a list of names") from exc
    try:
        return Truth(**{k: data[k] for k in keys})
    except TakeError as exc:
        raise TakeError(f"truth file {str(path)!r}: {exc}") from exc


class _Source:
    """Frames of one camera: ``read(i)`` -> BGR uint8 or TakeError naming the file."""

    def __len__(self) -> int:
        raise NotImplementedError

    def read(self, i: int) -> np.ndarray:
        raise NotImplementedError


class _Pngs(_Source):
    def __init__(self, folder: Path) -> None:
        self.files = sorted(folder.glob("*.png"))

    def __len__(self) -> int:
        return len(self.files)

    def read(self, i: int) -> np.ndarray:
        img = cv2.imread(str(self.files[i]), cv2.IMREAD_COLOR)
        if img is None:
            raise TakeError(f"frame {i}: cannot read image {str(self.files[i])!r}")
        return img


class _Video(_Source):
    """A video file; sequential reads are cheap, random access seeks."""

    def __init__(self, path: Path, half: str | None = None) -> None:
        self.path, self.half = path, half
        self.cap = cv2.VideoCapture(str(path))
        if not self.cap.isOpened():
            raise TakeError(f"cannot open video {str(path)!r}")
        self.n = int(self.cap.get(cv2.CAP_PROP_FRAME_COUNT))
        self.fps = float(self.cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self.next = 0

    def __len__(self) -> int:
        return self.n

    def read(self, i: int) -> np.ndarray:
        if i != self.next:
            self.cap.set(cv2.CAP_PROP_POS_FRAMES, i)
        ok, img = self.cap.read()
        self.next = i + 1
        if not ok or img is None:
            self.next = -1
            raise TakeError(f"frame {i}: cannot decode frame {i} of {str(self.path)!r}")
        if self.half is not None:
            w = img.shape[1] // 2
            img = img[:, :w] if self.half == "left" else img[:, w : 2 * w]
        return np.ascontiguousarray(img)


class _Memory(_Source):
    def __init__(self, frames: Sequence[np.ndarray]) -> None:
        self.frames = frames

    def __len__(self) -> int:
        return len(self.frames)

    def read(self, i: int) -> np.ndarray:
        return self.frames[i]


class Take:
    """A stereo recording: rig, frames (lazily read) and optional truth.

    Attributes
    ----------
    rig : StereoRig
    n_frames : int
    fps : float
        Frame rate [Hz].
    truth : Truth or None
    meta : dict
        The contents of ``take.json`` (or what an in-memory take was made with).
    """

    def __init__(
        self,
        rig: StereoRig,
        left: _Source,
        right: _Source,
        fps: float,
        truth: Truth | None = None,
        meta: dict[str, Any] | None = None,
        source: str = "memory",
        truth_path: Path | None = None,
    ) -> None:
        if len(left) != len(right):
            raise TakeError(f"take {source}: {len(left)} left frames but {len(right)} right frames")
        if len(left) == 0:
            raise TakeError(f"take {source} has no frames")
        if not (isinstance(fps, int | float) and math.isfinite(fps) and 0 < fps <= 10_000):
            raise TakeError(
                f"take {source}: fps must be a frame rate in (0, 10000] Hz, got {fps!r}"
            )
        self.rig, self._left, self._right = rig, left, right
        self.fps = float(fps)
        self.meta = dict(meta or {})
        self.source = source
        self._truth: Truth | None = None
        self._truth_path = truth_path
        if truth is not None:
            self._check_truth(truth)
            self._truth = truth
        self._check_image_size()

    def _check_image_size(self) -> None:
        """The rig's image size against the first readable frame: an error, not a status."""
        w, h = self.rig.image_size
        for name, src in (("left", self._left), ("right", self._right)):
            try:
                img = src.read(0)
            except TakeError:
                continue  # that frame will be marked unreadable
            if getattr(img, "ndim", 0) < 2 or img.shape[:2] != (h, w):
                got = f"{img.shape[1]}x{img.shape[0]}" if getattr(img, "ndim", 0) >= 2 else "?"
                raise TakeError(
                    f"take {self.source}: the rig is for {w}x{h} px images but the {name} "
                    f"frames are {got} px; is rig.yaml the calibration of these cameras?"
                )

    def _check_truth(self, truth: Truth) -> None:
        if truth.n_frames != self.n_frames:
            raise TakeError(
                f"take {self.source}: truth has {truth.n_frames} frames, images {self.n_frames}"
            )

    @property
    def shown_side(self) -> str | None:
        """The hand a rendered take shows (its ``take.json``: ``"right"``, ``"left"`` or
        ``"both"``), None when it does not say (a recording of real cameras)."""
        if self.meta.get("source") != "synth":
            return None
        hand = self.meta.get("hand")
        return hand.get("side", "right") if isinstance(hand, dict) else None

    @property
    def has_truth(self) -> bool:
        """Whether the take comes with ground truth (not yet read: see :attr:`truth`)."""
        return self._truth is not None or self._truth_path is not None

    @property
    def truth(self) -> Truth | None:
        """The ground truth, read on first use (None without one).

        Raises
        ------
        TakeError
            If ``truth.npz`` is unreadable or does not fit the take. Tracking never reads
            it, so a bad truth file stops only scoring.
        """
        if self._truth is None and self._truth_path is not None:
            truth = load_truth(self._truth_path)
            self._check_truth(truth)
            self._truth = truth
        return self._truth

    @classmethod
    def from_arrays(
        cls,
        rig: StereoRig,
        left: Sequence[np.ndarray],
        right: Sequence[np.ndarray],
        fps: float,
        truth: Truth | None = None,
        meta: dict[str, Any] | None = None,
    ) -> Take:
        """A take held in memory (frames are BGR uint8 arrays)."""
        return cls(rig, _Memory(left), _Memory(right), fps, truth, meta)

    @property
    def n_frames(self) -> int:
        """Number of stereo frames."""
        return len(self._left)

    def __len__(self) -> int:
        return self.n_frames

    def frame(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Frame ``i`` as ``(left_bgr, right_bgr)``, each (H, W, 3) uint8.

        Raises
        ------
        TakeError
            If ``i`` is out of range or a file cannot be read (naming it), so a caller
            can mark that frame and go on.
        """
        if not (isinstance(i, int | np.integer) and 0 <= i < self.n_frames):
            raise TakeError(f"frame index must be in [0, {self.n_frames}), got {i!r}")
        left, right = self._left.read(int(i)), self._right.read(int(i))
        w, h = self.rig.image_size
        for name, img in (("left", left), ("right", right)):
            if img.shape[:2] != (h, w):
                raise TakeError(
                    f"frame {i}: {name} image is {img.shape[1]}x{img.shape[0]} px, the rig "
                    f"says {w}x{h}"
                )
        return left, right

    def iter_frames(self) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """All frames in order (see :meth:`frame`)."""
        for i in range(self.n_frames):
            yield self.frame(i)


def _take_fps(meta: dict[str, Any], left: _Source, source: str) -> float:
    """The frame rate: take.json's, else the video's, else 30 Hz (with a warning)."""
    if "fps" in meta:
        fps = meta["fps"]
        if not (
            isinstance(fps, int | float)
            and not isinstance(fps, bool)
            and math.isfinite(fps)
            and 0 < fps <= 10_000
        ):
            raise TakeError(
                f"take {source}: take.json fps must be a frame rate in (0, 10000] Hz, got {fps!r}"
            )
        return float(fps)
    fps = float(getattr(left, "fps", 0.0) or 0.0)
    if math.isfinite(fps) and 0 < fps <= 10_000:
        return fps
    log.warning("take %s: no frame rate in take.json or the video; assuming 30 Hz", source)
    return 30.0


def _check_meta(take: Take, meta: dict[str, Any], source: str) -> None:
    """take.json's fields against the frames found (an error names the field)."""
    version = meta.get("version", TAKE_VERSION)
    if not (isinstance(version, int) and 1 <= version <= TAKE_VERSION):
        raise TakeError(
            f"take {source}: take.json version {version!r}; this dotglove reads version "
            f"{TAKE_VERSION}"
        )
    layout = meta.get("layout")
    if layout is not None and layout not in LAYOUTS:
        raise TakeError(
            f"take {source}: take.json layout must be one of {', '.join(LAYOUTS)}, got {layout!r}"
        )
    n = meta.get("n_frames")
    if n is not None and (not isinstance(n, int) or isinstance(n, bool) or n != take.n_frames):
        raise TakeError(
            f"take {source}: take.json says n_frames {n!r} but the take has {take.n_frames} "
            "frames (an incomplete copy?)"
        )


def read_take(path: str | Path) -> Take:
    """Open a take folder (any layout); frames are read lazily.

    Raises
    ------
    TakeError
        Missing folder, no frames, left/right count mismatch, bad ``take.json`` or
        ``truth.npz``; :class:`~capture.errors.RigError` for a bad ``rig.yaml``.
    """
    root = Path(path)
    source = repr(str(root))
    if not root.is_dir():
        raise TakeError(f"take folder {source} does not exist")
    rig_path = root / "rig.yaml"
    if not rig_path.is_file():
        raise TakeError(f"take {source} has no rig.yaml (the stereo calibration)")
    rig = load_rig(rig_path)
    meta: dict[str, Any] = {}
    if (root / "take.json").is_file():
        try:
            meta = json.loads((root / "take.json").read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise TakeError(f"take {source}: take.json is not readable JSON: {exc}") from exc
        if not isinstance(meta, dict) or meta.get("format", TAKE_FORMAT) != TAKE_FORMAT:
            raise TakeError(f"take {source}: take.json is not a {TAKE_FORMAT!r} file")
    left: _Source
    right: _Source
    if (root / "left").is_dir() or (root / "right").is_dir():
        left, right = _Pngs(root / "left"), _Pngs(root / "right")
    elif (root / "left.mp4").is_file() or (root / "right.mp4").is_file():
        for side in ("left", "right"):
            if not (root / f"{side}.mp4").is_file():
                raise TakeError(f"take {source} has no {side}.mp4")
        left, right = _Video(root / "left.mp4"), _Video(root / "right.mp4")
    elif (root / "stereo.mp4").is_file():
        left = _Video(root / "stereo.mp4", "left")
        right = _Video(root / "stereo.mp4", "right")
    else:
        raise TakeError(
            f"take {source} has no frames (expected left/ and right/ PNG folders, "
            "left.mp4 and right.mp4, or stereo.mp4)"
        )
    fps = _take_fps(meta, left, source)
    truth_path = root / "truth.npz" if (root / "truth.npz").is_file() else None
    take = Take(rig, left, right, fps, None, meta, source, truth_path)
    _check_meta(take, meta, source)
    return take


class TakeWriter:
    """Write a take frame by frame (used by :func:`write_take` and ``record_to``)."""

    def __init__(
        self,
        path: str | Path,
        rig: StereoRig,
        fps: float,
        layout: str = "png",
        meta: dict[str, Any] | None = None,
    ) -> None:
        if layout not in LAYOUTS:
            raise TakeError(f"layout must be one of {', '.join(LAYOUTS)}, got {layout!r}")
        if not (isinstance(fps, int | float) and fps > 0):
            raise TakeError(f"fps must be a positive number, got {fps!r}")
        self.root = Path(path)
        if self.root.exists() and any(self.root.iterdir()):
            raise TakeError(f"take folder {str(self.root)!r} exists and is not empty")
        self.root.mkdir(parents=True, exist_ok=True)
        self.rig, self.fps, self.layout = rig, float(fps), layout
        self.meta = dict(meta or {})
        self.n = 0
        self._videos: list[cv2.VideoWriter] = []
        try:
            save_rig(rig, self.root / "rig.yaml")
        except RigError as exc:
            raise TakeError(f"cannot write {self.root / 'rig.yaml'}: {exc}") from exc
        w, h = rig.image_size
        if layout == "png":
            (self.root / "left").mkdir()
            (self.root / "right").mkdir()
        else:
            fourcc = cv2.VideoWriter_fourcc(*"mp4v")
            names = ["left.mp4", "right.mp4"] if layout == "video" else ["stereo.mp4"]
            size = (w, h) if layout == "video" else (2 * w, h)
            for name in names:
                vw = cv2.VideoWriter(str(self.root / name), fourcc, self.fps, size)
                if not vw.isOpened():
                    raise TakeError(f"cannot open a video writer for {self.root / name}")
                self._videos.append(vw)

    def add(self, left_bgr: np.ndarray, right_bgr: np.ndarray) -> None:
        """Append one stereo frame (BGR uint8, the rig's image size)."""
        w, h = self.rig.image_size
        for name, img in (("left", left_bgr), ("right", right_bgr)):
            if img.shape != (h, w, 3) or img.dtype != np.uint8:
                raise TakeError(
                    f"{name} frame {self.n} must be ({h}, {w}, 3) uint8, got {img.shape} "
                    f"{img.dtype}"
                )
        if self.layout == "png":
            for side, img in (("left", left_bgr), ("right", right_bgr)):
                f = self.root / side / f"{self.n:06d}.png"
                if not cv2.imwrite(str(f), img):
                    raise TakeError(f"cannot write {f}")
        elif self.layout == "video":
            self._videos[0].write(left_bgr)
            self._videos[1].write(right_bgr)
        else:
            self._videos[0].write(np.hstack([left_bgr, right_bgr]))
        self.n += 1

    def close(self, truth: Truth | None = None) -> Path:
        """Finish: flush videos, write ``take.json`` and ``truth.npz``. Returns the folder."""
        for vw in self._videos:
            vw.release()
        self._videos = []
        if truth is not None:
            if truth.n_frames != self.n:
                raise TakeError(f"truth has {truth.n_frames} frames but {self.n} were written")
            save_truth(truth, self.root / "truth.npz")
        doc = {
            "format": TAKE_FORMAT,
            "version": TAKE_VERSION,
            "fps": self.fps,
            "n_frames": self.n,
            "layout": self.layout,
            **self.meta,
        }
        (self.root / "take.json").write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
        return self.root


def write_take(
    path: str | Path,
    frames: Iterable[tuple[np.ndarray, np.ndarray]],
    rig: StereoRig,
    fps: float,
    truth: Truth | None = None,
    layout: str = "png",
    meta: dict[str, Any] | None = None,
) -> Path:
    """Write stereo ``frames`` (``(left_bgr, right_bgr)`` pairs) as a take folder.

    Parameters
    ----------
    path : path
        Folder to create (must not exist or be empty).
    frames : iterable of (left, right) BGR uint8 arrays
    rig : StereoRig
    fps : float
        Frame rate [Hz].
    truth : Truth, optional
    layout : {"png", "video", "sbs"}
        PNG sequences, a video per camera or one side-by-side video.
    meta : dict, optional
        Extra fields for ``take.json`` (source, motion, seed, hand, glove).
    """
    writer = TakeWriter(path, rig, fps, layout, meta)
    for left, right in frames:
        writer.add(left, right)
    if writer.n == 0:
        raise TakeError("no frames to write")
    return writer.close(truth)
