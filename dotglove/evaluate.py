"""Scores of a tracked take against its ground truth: identification and pose errors.

A label is correct when its model id is the true dot of that detection. The true dot of a
triangulated detection is the truth dot, seen by both cameras, nearest to it in 3D and
within ``match_tol_m`` (half the closest dot spacing, so a detection has at most one).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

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


#: A 2D detection within this of a dot's true centre [px] detects it (the funnel).
DETECT_TOL_PX = 2.0
#: A digit whose fingertip is farther than this from the truth [mm] is wrong (a positive
#: that its per-digit status should flag).
WRONG_TIP_MM = 10.0


def count_detected(
    uv_left_px: np.ndarray,
    uv_right_px: np.ndarray,
    truth_uv_left_px: np.ndarray,
    truth_uv_right_px: np.ndarray,
    visible: np.ndarray,
) -> int:
    """How many dots seen by both cameras have a 2D detection in both images.

    A dot is detected in an image when some detection lies within :data:`DETECT_TOL_PX`
    of its true (distorted) centre.
    """

    def near(uv: np.ndarray, truth_uv: np.ndarray) -> np.ndarray:
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        if len(uv) == 0 or len(truth_uv) == 0:
            return np.zeros(len(truth_uv), dtype=bool)
        d, _ = cKDTree(uv).query(truth_uv)
        return d <= DETECT_TOL_PX

    vis = np.asarray(visible, dtype=bool)
    both = near(uv_left_px, truth_uv_left_px[vis]) & near(uv_right_px, truth_uv_right_px[vis])
    return int(np.count_nonzero(both))


@dataclass
class Funnel:
    """Where the dots the cameras see get lost, summed over frames.

    ``visible`` (truth: seen by both cameras) → ``detected`` (a 2D detection in both
    images, :func:`count_detected`; None when the images were not examined) →
    ``matched`` (a triangulated detection is that dot) → ``labelled`` (it carries a
    label) → ``correct`` (the right one).
    """

    frames: int = 0
    visible: int = 0
    detected: int | None = 0
    matched: int = 0
    labelled: int = 0
    correct: int = 0

    def add(
        self, labels: np.ndarray, true_ids: np.ndarray, n_visible: int, n_detected: int | None
    ) -> None:
        """One frame: labels and true ids per triangulated detection (-1 none)."""
        labels, true_ids = np.asarray(labels), np.asarray(true_ids)
        self.frames += 1
        self.visible += int(n_visible)
        if self.detected is not None:
            self.detected = None if n_detected is None else self.detected + int(n_detected)
        self.matched += int(np.unique(true_ids[true_ids >= 0]).size)
        self.labelled += int(np.unique(true_ids[(true_ids >= 0) & (labels >= 0)]).size)
        self.correct += int(np.count_nonzero((labels >= 0) & (labels == true_ids)))

    def merge(self, other: Funnel) -> None:
        """Add another's counts to these."""
        for name in ("frames", "visible", "matched", "labelled", "correct"):
            setattr(self, name, getattr(self, name) + getattr(other, name))
        if self.detected is not None:
            self.detected = None if other.detected is None else self.detected + other.detected

    def scores(self) -> dict[str, float | None]:
        """Mean per frame of each stage."""
        n = max(self.frames, 1)
        stages = ("visible", "detected", "matched", "labelled", "correct")
        return {
            k: None if getattr(self, k) is None else round(getattr(self, k) / n, 1) for k in stages
        }


@dataclass
class DigitCounts:
    """How well the per-digit statuses flag wrong digits.

    A digit of a frame is a *positive* when its fingertip is more than
    :data:`WRONG_TIP_MM` from the truth (or the frame has no pose), *flagged* when its
    status is not ``tracked``.
    """

    positives: int = 0
    flagged: int = 0
    flagged_positives: int = 0
    tracked_tip_mm: list[float] = field(default_factory=list)

    def add(self, statuses: Sequence[str], tip_err_mm: np.ndarray) -> None:
        """One frame: the five statuses (DIGITS order) and fingertip errors [mm] (inf
        without a pose)."""
        for status, err in zip(statuses, np.asarray(tip_err_mm, dtype=float), strict=True):
            positive, flagged = bool(err > WRONG_TIP_MM), status != "tracked"
            self.positives += positive
            self.flagged += flagged
            self.flagged_positives += positive and flagged
            if not flagged:
                self.tracked_tip_mm.append(float(err))

    def merge(self, other: DigitCounts) -> None:
        """Add another's counts to these."""
        self.positives += other.positives
        self.flagged += other.flagged
        self.flagged_positives += other.flagged_positives
        self.tracked_tip_mm += other.tracked_tip_mm

    def scores(self) -> dict[str, float | int | None]:
        """``flag_recall``, ``flag_precision``, ``tip_mm_p95_tracked`` and the counts."""
        tp = self.flagged_positives
        t = self.tracked_tip_mm
        return {
            "flag_recall": round(tp / self.positives, 4) if self.positives else None,
            "flag_precision": round(tp / self.flagged, 4) if self.flagged else None,
            "tip_mm_p95_tracked": round(float(np.percentile(t, 95)), 3) if t else None,
            "positives": self.positives,
            "flagged": self.flagged,
        }


def identification_scores(
    records: Sequence[PoseRecord],
    truths: Sequence[FrameTruth],
    fingertip_ids: np.ndarray | None = None,
    detected: Sequence[int] | None = None,
) -> dict[str, object]:
    """Precision and both recalls of the labels in ``records`` (overall and on
    fingertips) and the funnel; ``detected`` per frame (:func:`count_detected`) when the
    images were examined."""
    total, tips, funnel = LabelCounts(), LabelCounts(), Funnel()
    for f, (rec, truth) in enumerate(zip(records, truths, strict=True)):
        # A frame without detections still counts the dots the cameras saw.
        dots = np.asarray(rec.dots, dtype=float).reshape(-1, 4)
        true_ids = true_dot_of_detections(dots[:, 1:], truth)
        labels = dots[:, 0].astype(np.int64)
        n_visible = int(np.count_nonzero(truth.visible))
        total.add(labels, true_ids, n_visible=n_visible)
        funnel.add(labels, true_ids, n_visible, None if detected is None else detected[f])
        if fingertip_ids is not None:
            seen_tips = np.count_nonzero(truth.visible & np.isin(truth.dot_ids, fingertip_ids))
            tips.add(labels, true_ids, fingertip_ids, n_visible=seen_tips)
    out: dict[str, object] = total.scores()
    out["funnel"] = funnel.scores()
    if fingertip_ids is not None:
        out["fingertips"] = tips.scores()
    return out


def digit_scores(records: Sequence[PoseRecord], hand: HandModel, q_true: np.ndarray) -> dict:
    """How well the records' per-digit statuses flag wrong fingertips (:class:`DigitCounts`);
    records without ``digits`` (older files) count as all ``tracked``."""
    counts = DigitCounts()
    for rec, qt in zip(records, np.atleast_2d(q_true), strict=True):
        if rec.q is None:
            err = np.full(len(DIGITS), np.inf)
        else:
            err = np.linalg.norm(hand.tip_positions(rec.q) - hand.tip_positions(qt), axis=1)
            err *= 1e3
        digits = rec.digits or {}
        counts.add([digits.get(d, {}).get("status", "tracked") for d in DIGITS], err)
    return counts.scores()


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
