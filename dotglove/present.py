"""Results as a person sees them: viewer frames, the HTML replay and 2D overlays.

Glue between the application's results (:class:`~dotglove.pipeline.FrameResult`,
``poses.jsonl`` records) and :mod:`viewer`, which knows only plain arrays.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from dotglove.evaluate import FrameTruth, true_dot_of_detections
from dotglove.formats import PoseRecord
from dotglove.pipeline import FrameResult
from handmodel import Glove, HandModel
from identify import StereoCameras
from viewer import CameraView, FrameView, ViewerError, draw_overlay, export_html

log = logging.getLogger(__name__)


def _correct(labels: np.ndarray, xyz: np.ndarray, truth: FrameTruth | None) -> np.ndarray | None:
    if truth is None:
        return None
    return (labels >= 0) & (labels == true_dot_of_detections(xyz, truth))


def view_of_result(
    result: FrameResult, truth: FrameTruth | None = None, q_truth: np.ndarray | None = None
) -> FrameView | None:
    """The viewer frame of a live result (None when the frame has no pose)."""
    if result.q is None:
        return None
    xyz = result.dots.xyz_cam_m
    return FrameView(
        q=result.q,
        dots_xyz_cam_m=xyz,
        dots_hue_deg=result.dots.hue_deg,
        labels=result.model_id,
        correct=_correct(result.model_id, xyz, truth),
        outlier=result.outlier,
        q_truth=q_truth,
        digit_status={d: r.status for d, r in result.digits.items()} or None,
    )


def views_of_records(
    records: Sequence[PoseRecord],
    glove: Glove,
    truths: Sequence[FrameTruth] | None = None,
    q_truth: np.ndarray | None = None,
    stride: int = 1,
) -> list[FrameView]:
    """Viewer frames of ``poses.jsonl`` records.

    ``poses.jsonl`` keeps no hue for unlabelled dots, so a replay shows labelled dots only,
    in their glove hue. Frames without a pose are skipped.
    """
    index = {int(i): k for k, i in enumerate(glove.ids)}
    views = []
    for f in range(0, len(records), max(1, int(stride))):
        rec = records[f]
        if rec.q is None:
            continue
        keep = rec.dots[:, 0] >= 0
        ids = rec.dots[keep, 0].astype(np.int64)
        xyz = rec.dots[keep, 1:]
        hue = glove.hue_deg[[index[int(i)] for i in ids]] if ids.size else np.zeros(0)
        truth = truths[f] if truths is not None else None
        views.append(
            FrameView(
                q=rec.q,
                dots_xyz_cam_m=xyz,
                dots_hue_deg=hue,
                labels=ids,
                correct=_correct(ids, xyz, truth),
                outlier=np.isin(ids, rec.outliers),
                q_truth=None if q_truth is None else q_truth[f],
                digit_status={d: v["status"] for d, v in rec.digits.items()}
                if rec.digits
                else None,
            )
        )
    return views


def write_html(
    path: str | Path,
    hand: HandModel,
    glove: Glove,
    views: Sequence[FrameView],
    rig: StereoCameras | None,
    fps: float,
    color_mode: str = "hue",
    title: str = "dotglove",
) -> Path:
    """One self-contained HTML replay (meshcat static export with a time slider)."""
    return export_html(
        hand, list(views), path, fps, glove=glove, rig=rig, color_mode=color_mode, title=title
    )


def overlay(
    left_bgr: np.ndarray, result: FrameResult, hand: HandModel, rig: StereoCameras
) -> np.ndarray:
    """The left image with detected dots, their labels and the fitted skeleton."""
    camera = CameraView(np.asarray(rig.K_left), np.asarray(rig.dist_left), np.zeros(3), np.zeros(3))
    q = result.q
    text = f"frame {result.frame}  {result.status}  {int(np.sum(result.model_id >= 0))} labels"
    unsure = [d for d, r in result.digits.items() if r.status != "tracked"]
    if result.q is not None and unsure:
        text += "  uncertain: " + ",".join(unsure)
    # Every label would cover the hand in text: write one in sixteen.
    sparse = np.where(np.arange(len(result.model_id)) % 16 == 0, result.model_id, -1)
    return draw_overlay(
        left_bgr,
        dots_uv_px=result.dots.uv_left_px,
        dots_hue_deg=result.dots.hue_deg,
        labels=sparse,
        hand=hand if q is not None else None,
        q=q,
        camera=camera if q is not None else None,
        status=text,
        dot_radius_px=3,
        digit_status={d: r.status for d, r in result.digits.items()},
    )


#: Overlay video codecs, best first: H.264, then VP9 (both play in browsers), then MPEG-4
#: Part 2 (which browsers do not play), as OpenCV's FFmpeg offers them. OpenCV's wheels
#: ship FFmpeg without an H.264 encoder; VP9 is there, at about 35 ms a 640×480 frame.
VIDEO_CODECS = ("avc1", "vp09", "mp4v")
_codec_cache: dict[tuple[int, int], str] = {}


def video_codec(size: tuple[int, int], fps: float = 30.0) -> str:
    """The first of :data:`VIDEO_CODECS` that OpenCV can encode here (probed once)."""
    if size in _codec_cache:
        return _codec_cache[size]
    import tempfile

    level = cv2.getLogLevel()
    cv2.setLogLevel(0)  # silent: probing a missing encoder logs errors
    try:
        with tempfile.TemporaryDirectory(prefix="dotglove-codec-") as tmp:
            for codec in VIDEO_CODECS:
                w = cv2.VideoWriter(
                    str(Path(tmp) / "probe.mp4"), cv2.VideoWriter_fourcc(*codec), fps, size
                )
                ok = w.isOpened()
                w.release()
                if ok:
                    _codec_cache[size] = codec
                    return codec
    finally:
        cv2.setLogLevel(level)
    raise ViewerError("OpenCV can encode none of the video codecs " + ", ".join(VIDEO_CODECS))


class OverlayWriter:
    """Stream overlay frames to ``overlay.mp4`` or to ``overlay/NNNNNN.png`` as they come.

    Use as a context manager; :meth:`add` takes each result with its left image (frames
    without an image, like unreadable ones, are skipped). The video is H.264 or VP9 where
    OpenCV can encode them (:func:`video_codec`), else MPEG-4; it is written under a
    temporary name and renamed when closed. With ``keep`` (a resumed run) the frames of an
    existing ``overlay.mp4`` are copied first, so the overlay keeps the frames from before
    the resume (re-encoded); PNG overlays of earlier frames simply stay.
    """

    def __init__(
        self,
        out_dir: str | Path,
        hand: HandModel,
        rig: StereoCameras,
        kind: str = "video",
        fps: float = 30.0,
        keep: bool = False,
    ) -> None:
        if kind not in ("video", "png"):
            raise ViewerError(f"overlay kind must be 'video' or 'png', got {kind!r}")
        self.hand, self.rig, self.kind, self.fps = hand, rig, kind, float(fps)
        out = Path(out_dir)
        self.path = out / ("overlay.mp4" if kind == "video" else "overlay")
        self._tmp = out / f".overlay.{os.getpid()}.partial.mp4"
        (self.path if kind == "png" else out).mkdir(parents=True, exist_ok=True)
        self._video: cv2.VideoWriter | None = None
        self.keep = keep
        self.count = 0
        self.kept = 0
        self.codec = ""

    def _open_video(self, w: int, h: int) -> cv2.VideoWriter:
        self.codec = video_codec((w, h), self.fps)
        video = cv2.VideoWriter(
            str(self._tmp), cv2.VideoWriter_fourcc(*self.codec), self.fps, (w, h)
        )
        if not video.isOpened():
            raise ViewerError(f"OpenCV cannot write the video {str(self.path)!r}")
        if self.keep and self.path.is_file():
            cap = cv2.VideoCapture(str(self.path))
            while cap.isOpened():
                ok, img = cap.read()
                if not ok or img is None:
                    break
                if img.shape[:2] == (h, w):
                    video.write(img)
                    self.kept += 1
            cap.release()
            log.info("overlay: kept %d frames from before the resume", self.kept)
            if self.kept == 0:
                log.warning(
                    "overlay: %s from before the resume is unreadable; the overlay starts "
                    "at the resumed frame",
                    self.path,
                )
        return video

    def add(self, result: FrameResult, left_bgr: np.ndarray | None) -> np.ndarray | None:
        """Draw and write one frame; returns the overlay image (None without an image)."""
        if left_bgr is None:
            return None
        img = overlay(left_bgr, result, self.hand, self.rig)
        if self.kind == "png":
            if not cv2.imwrite(str(self.path / f"{result.frame:06d}.png"), img):
                raise ViewerError(f"cannot write {str(self.path / f'{result.frame:06d}.png')!r}")
        else:
            if self._video is None:
                h, w = img.shape[:2]
                self._video = self._open_video(w, h)
            self._video.write(img)
        self.count += 1
        return img

    def close(self) -> None:
        if self._video is not None:
            self._video.release()
            self._video = None
            os.replace(self._tmp, self.path)

    def __enter__(self) -> OverlayWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
