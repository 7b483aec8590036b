"""Results as a person sees them: viewer frames, the HTML replay and 2D overlays.

Glue between the application's results (:class:`~dotglove.pipeline.FrameResult`,
``poses.jsonl`` records) and :mod:`viewer`, which knows only plain arrays.
"""

from __future__ import annotations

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


class OverlayWriter:
    """Stream overlay frames to ``overlay.mp4`` or to ``overlay/NNNNNN.png`` as they come.

    Use as a context manager; :meth:`add` takes each result with its left image (frames
    without an image, like unreadable ones, are skipped).
    """

    def __init__(
        self,
        out_dir: str | Path,
        hand: HandModel,
        rig: StereoCameras,
        kind: str = "video",
        fps: float = 30.0,
    ) -> None:
        if kind not in ("video", "png"):
            raise ViewerError(f"overlay kind must be 'video' or 'png', got {kind!r}")
        self.hand, self.rig, self.kind, self.fps = hand, rig, kind, float(fps)
        out = Path(out_dir)
        self.path = out / ("overlay.mp4" if kind == "video" else "overlay")
        (self.path if kind == "png" else out).mkdir(parents=True, exist_ok=True)
        self._video: cv2.VideoWriter | None = None
        self.count = 0

    def add(self, result: FrameResult, left_bgr: np.ndarray | None) -> np.ndarray | None:
        """Draw and write one frame; returns the overlay image (None without an image)."""
        if left_bgr is None:
            return None
        img = overlay(left_bgr, result, self.hand, self.rig)
        if self.kind == "png":
            cv2.imwrite(str(self.path / f"{result.frame:06d}.png"), img)
        else:
            if self._video is None:
                h, w = img.shape[:2]
                self._video = cv2.VideoWriter(
                    str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (w, h)
                )
                if not self._video.isOpened():
                    raise ViewerError(f"OpenCV cannot write the video {str(self.path)!r}")
            self._video.write(img)
        self.count += 1
        return img

    def close(self) -> None:
        if self._video is not None:
            self._video.release()
            self._video = None

    def __enter__(self) -> OverlayWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
