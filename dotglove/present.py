"""Results as a person sees them: viewer frames, the HTML replay and 2D overlays.

Glue between the application's results (:class:`~dotglove.pipeline.FrameResult`,
``poses.jsonl`` records) and :mod:`viewer`, which knows only plain arrays.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from dotglove.evaluate import FrameTruth, true_dot_of_detections
from dotglove.formats import PoseRecord
from dotglove.pipeline import FrameResult
from handmodel import Glove, HandModel
from identify import StereoCameras
from viewer import CameraView, FrameView, draw_overlay, export_html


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
    )
