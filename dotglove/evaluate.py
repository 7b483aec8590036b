"""Scores of a tracked take against its ground truth: identification and pose errors.

A label is correct when its model id is the true dot of that detection. The true dot of a
triangulated detection is the truth dot, seen by both cameras, nearest to it in 3D and
within ``match_tol_m`` (half the closest dot spacing, so a detection has at most one).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from dotglove.formats import PoseRecord, angle_between_quats_deg
from handmodel import DIGITS, TIP_FRAMES, HandModel

MATCH_TOL_M = 0.0025


@dataclass(frozen=True)
class FrameTruth:
    """Truth of one frame: glove dot positions [m] (left-camera frame) and visibility."""

    dot_ids: np.ndarray
    xyz_cam_m: np.ndarray
    visible: np.ndarray


@dataclass(frozen=True)
class _TakeTruth:  # the fields of capture.Truth this module reads
    dot_ids: np.ndarray
    xyz_cam_m: np.ndarray
    visible_left: np.ndarray
    visible_right: np.ndarray


def frame_truth(truth: _TakeTruth, f: int) -> FrameTruth:
    """Frame ``f`` of a take's truth (``capture.Truth``): the dots both cameras see."""
    return FrameTruth(
        truth.dot_ids, truth.xyz_cam_m[f], truth.visible_left[f] & truth.visible_right[f]
    )


def true_dot_of_detections(
    xyz_cam_m: np.ndarray, truth: FrameTruth, match_tol_m: float = MATCH_TOL_M
) -> np.ndarray:
    """(N,) true glove id of each detection, -1 where no visible truth dot is near."""
    xyz = np.asarray(xyz_cam_m, dtype=float).reshape(-1, 3)
    vis = np.flatnonzero(truth.visible)
    out = np.full(len(xyz), -1, dtype=np.int64)
    if len(xyz) == 0 or vis.size == 0:
        return out
    d, k = cKDTree(truth.xyz_cam_m[vis]).query(xyz)
    ok = d <= match_tol_m
    out[ok] = truth.dot_ids[vis[k[ok]]]
    return out


@dataclass
class LabelCounts:
    """Running label counts and the scores they give.

    Two recalls, because they answer different questions: ``recall_visible`` (correct /
    dots visible in both cameras, the headline: what a user gets of what the cameras see)
    and ``recall_triangulated`` (correct / triangulated detections that have a true dot:
    how well the identification does on what reached it). ``recall`` is the older name of
    ``recall_triangulated``.
    """

    labelled: int = 0
    correct: int = 0
    matched: int = 0
    visible: int = 0

    def add(
        self,
        labels: np.ndarray,
        true_ids: np.ndarray,
        scope: np.ndarray | None = None,
        n_visible: int = 0,
    ) -> None:
        """Count one frame.

        ``labels`` and ``true_ids`` per detection (-1 none); ``scope`` (ids) restricts the
        score to some dots, e.g. the fingertips: a label counts for precision when it
        *names* a dot in scope (so a wrong label that names a fingertip is counted), and
        for recall when the detection's true dot is in scope. ``n_visible`` is the number
        of dots in scope that both cameras see.
        """
        labels, true_ids = np.asarray(labels), np.asarray(true_ids)
        named, true = labels >= 0, true_ids >= 0
        if scope is not None:
            named &= np.isin(labels, scope)
            true &= np.isin(true_ids, scope)
        self.labelled += int(np.sum(named))
        self.correct += int(np.sum(named & (labels == true_ids)))
        self.matched += int(np.sum(true))
        self.visible += int(n_visible)

    def merge(self, other: LabelCounts) -> None:
        """Add another's counts to these."""
        self.labelled += other.labelled
        self.correct += other.correct
        self.matched += other.matched
        self.visible += other.visible

    def scores(self) -> dict[str, float | None]:
        recall_t = round(self.correct / self.matched, 4) if self.matched else None
        return {
            "precision": round(self.correct / self.labelled, 4) if self.labelled else None,
            "recall": recall_t,
            "recall_triangulated": recall_t,
            "recall_visible": round(self.correct / self.visible, 4) if self.visible else None,
            "labelled": self.labelled,
            "matched": self.matched,
            "visible": self.visible,
        }


def identification_scores(
    records: Sequence[PoseRecord],
    truths: Sequence[FrameTruth],
    fingertip_ids: np.ndarray | None = None,
) -> dict[str, object]:
    """Precision and recall of the labels in ``records`` (overall and on fingertips)."""
    total, tips = LabelCounts(), LabelCounts()
    for rec, truth in zip(records, truths, strict=True):
        # A frame without detections still counts the dots the cameras saw.
        dots = np.asarray(rec.dots, dtype=float).reshape(-1, 4)
        true_ids = true_dot_of_detections(dots[:, 1:], truth)
        labels = dots[:, 0].astype(np.int64)
        total.add(labels, true_ids, n_visible=int(np.count_nonzero(truth.visible)))
        if fingertip_ids is not None:
            seen_tips = np.count_nonzero(truth.visible & np.isin(truth.dot_ids, fingertip_ids))
            tips.add(labels, true_ids, fingertip_ids, n_visible=seen_tips)
    out: dict[str, object] = total.scores()
    if fingertip_ids is not None:
        out["fingertips"] = tips.scores()
    return out


def _stats(x: np.ndarray, digits: int = 3) -> dict[str, float | None]:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"median": None, "p95": None}
    return {
        "median": round(float(np.median(x)), digits),
        "p95": round(float(np.percentile(x, 95)), digits),
    }


def pose_errors(hand: HandModel, q_est: np.ndarray, q_true: np.ndarray) -> dict[str, object]:
    """Joint-angle [deg], fingertip [mm] and wrist errors over frames that have a pose.

    Rows of ``q_est`` that are NaN (no pose) are left out and counted in ``frames_posed``.
    """
    q_est, q_true = np.atleast_2d(q_est), np.atleast_2d(q_true)
    posed = np.all(np.isfinite(q_est), axis=1)
    joint = np.degrees(np.abs(q_est[posed, 7:] - q_true[posed, 7:]))
    tips = np.zeros((np.count_nonzero(posed), len(TIP_FRAMES)))
    for k, (qe, qt) in enumerate(zip(q_est[posed], q_true[posed], strict=True)):
        tips[k] = np.linalg.norm(hand.tip_positions(qe) - hand.tip_positions(qt), axis=1) * 1e3
    wrist_mm = np.linalg.norm(q_est[posed, :3] - q_true[posed, :3], axis=1) * 1e3
    wrist_deg = angle_between_quats_deg(q_est[posed, 3:7], q_true[posed, 3:7])
    return {
        "frames": len(q_est),
        "frames_posed": int(np.count_nonzero(posed)),
        "joint_deg": _stats(joint),
        "fingertip_mm": _stats(tips),
        "fingertip_mm_per_digit": {d: _stats(tips[:, i])["median"] for i, d in enumerate(DIGITS)},
        "wrist_mm": _stats(wrist_mm),
        "wrist_deg": _stats(wrist_deg),
    }
