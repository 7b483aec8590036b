"""How identification errors affect the fitted pose: the ``dotglove study`` instrument.

The paper (method.md §6) leaves open whether an articulated hand fitted to imperfectly
identified dots still recovers the hand. This module measures it on a take with truth.

Injected errors
---------------
Every frame starts from the glove dots seen by both cameras with their TRUE labels, at
their true positions plus triangulation-like noise (isotropic ``noise_lateral_m`` plus
``noise_depth_m`` along the left camera's viewing ray, where stereo is weakest). A share
``rate`` of those dots is then corrupted in one of the ways of :data:`KINDS`, and the
labelled dots are fitted twice: frame by frame from scratch (:class:`fitting.HandFitter`,
no prior) and tracked with the Kalman prior (:class:`fitting.tracker.HandTracker`). Both
fits see exactly the same corrupted labels.

End to end
----------
With images, the take also goes through the real identification: eq. (1), eq. (2) (from
scratch every frame) and tracking-by-fitting (the pipeline's merged labels), each followed
by the same two fits, so that each method's measured label error and pose error sit on
the same axes as the injected ones.

Reproducibility: all randomness comes from :class:`numpy.random.Generator` objects seeded
from ``(seed, stream, kind, rate, frame)``, so a condition's numbers do not depend on which
other conditions run, or in which order.
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree
from tqdm import tqdm

from dotglove.evaluate import frame_truth, pose_errors, true_dot_of_detections
from fitting import FitOptions, HandFitter
from fitting.tracker import HandTracker, TrackerOptions
from handmodel import DIGITS, SKIN_LINKS, DotGloveError, Glove, HandModel, load_glove, load_hand

log = logging.getLogger(__name__)

#: Injected error kinds: name -> what is done to ``rate`` of the seen dots.
KINDS: dict[str, str] = {
    "wrong_uniform": "label replaced by a uniformly random other glove id",
    "wrong_neighbour": "label replaced by a glove neighbour of the true dot (same side)",
    "wrong_hue": "label replaced by a dot of the same hue elsewhere on the hand",
    "wrong_fingertips": "random wrong labels, fingertip (distal phalanx) dots first",
    "drop_uniform": "dot dropped (unlabelled), uniformly",
    "drop_fingertips": "dot dropped, fingertip (distal phalanx) dots first",
    "drop_finger": "dot dropped, dots of one finger first",
    "drop_palm_side": "dot dropped, palm-side dots first",
}
WRONG_KINDS = tuple(k for k in KINDS if k.startswith("wrong_"))
DROP_KINDS = tuple(k for k in KINDS if k.startswith("drop_"))
#: End-to-end identification methods: name -> description.
METHODS: dict[str, str] = {
    "e2e_eq1": "eq. (1) (White et al.) from scratch every frame",
    "e2e_eq2": "eq. (2) with the tuned sigma_d, from scratch every frame",
    "e2e_tracking": "tracking-by-fitting merged with eq. (2) (the pipeline's labels)",
}
#: Names of the pose-error metrics, as in :func:`dotglove.evaluate.pose_errors`.
METRICS = ("joint_deg", "fingertip_mm", "wrist_mm", "wrist_deg")
FILES = {
    "csv": "study.csv",
    "json": "study.json",
    "summary": "summary.txt",
    "fingertip_plot": "study_fingertip_vs_error.png",
    "pose_plot": "study_pose_vs_error.png",
}


class StudyError(DotGloveError):
    """A study that cannot run as asked (no truth, bad rates, unknown kinds, ...)."""


@dataclass(frozen=True)
class StudyOptions:
    """What the study runs.

    Attributes
    ----------
    rates : tuple of float
        Shares of wrong labels for the ``wrong_*`` kinds, each in [0, 1].
    drop_rates : tuple of float
        Shares of dropped dots for the ``drop_*`` kinds, each in [0, 1].
    kinds : tuple of str
        Injected kinds to run (keys of :data:`KINDS`).
    end_to_end : bool
        Also identify from the take's images (:data:`METHODS`).
    n_frames : int or None
        Use the first ``n_frames`` frames (all when None or larger than the take).
    seed : int
        Seed of the noise and the injected errors.
    noise_lateral_m : float
        Isotropic triangulation noise, per axis [m].
    noise_depth_m : float
        Extra noise along the viewing ray of the left camera [m].
    neighbour_radius_m : float
        ``wrong_neighbour``: the wrong dot lies within this of the true dot at rest [m].
    same_hue_min_m : float
        ``wrong_hue``: the wrong dot lies at least this far from the true dot at rest [m].
    finger : str
        ``drop_finger``: the finger whose dots go first (one of ``DIGITS``).
    tip_threshold_mm : float
        Break-down criterion: fingertip median error below this [mm].
    fit : FitOptions
    tracker : TrackerOptions
    """

    rates: tuple[float, ...] = (0.0, 0.05, 0.10, 0.20, 0.30, 0.50)
    drop_rates: tuple[float, ...] = (0.0, 0.10, 0.20, 0.30, 0.50, 0.70)
    kinds: tuple[str, ...] = tuple(KINDS)
    end_to_end: bool = True
    n_frames: int | None = None
    seed: int = 0
    noise_lateral_m: float = 0.0002
    noise_depth_m: float = 0.0005
    neighbour_radius_m: float = 0.012
    same_hue_min_m: float = 0.020
    finger: str = "index"
    tip_threshold_mm: float = 5.0
    fit: FitOptions = field(default_factory=FitOptions)
    tracker: TrackerOptions = field(default_factory=TrackerOptions)

    def __post_init__(self) -> None:
        for name in ("rates", "drop_rates"):
            v = tuple(float(r) for r in getattr(self, name))
            if not v or not all(0.0 <= r <= 1.0 for r in v):
                raise StudyError(f"{name} must be shares in [0, 1], got {getattr(self, name)!r}")
            object.__setattr__(self, name, tuple(sorted(set(v))))
        bad = [k for k in self.kinds if k not in KINDS]
        if bad or not self.kinds:
            raise StudyError(
                f"unknown error kinds {bad or list(self.kinds)}; allowed: {list(KINDS)}"
            )
        if self.n_frames is not None and self.n_frames < 1:
            raise StudyError(f"n_frames must be at least 1, got {self.n_frames}")
        for name in ("noise_lateral_m", "noise_depth_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise StudyError(f"{name} must be a non-negative number [m], got {v!r}")
        for name in ("neighbour_radius_m", "same_hue_min_m", "tip_threshold_mm"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise StudyError(f"{name} must be a positive number, got {v!r}")
        if self.finger not in DIGITS:
            raise StudyError(f"finger must be one of {DIGITS}, got {self.finger!r}")


@dataclass(frozen=True)
class Condition:
    """One cell of the study.

    Attributes
    ----------
    kind : str
        A key of :data:`KINDS` or :data:`METHODS`.
    rate : float or None
        Nominal share of corrupted dots (None for the end-to-end methods).
    prior : bool
        Fitted with the Kalman prior (True) or frame by frame without one.
    """

    kind: str
    rate: float | None
    prior: bool

    @property
    def name(self) -> str:
        rate = "" if self.rate is None else f"@{self.rate:.0%}"
        return f"{self.kind}{rate}/{'kalman' if self.prior else 'no_prior'}"


@dataclass(frozen=True)
class ConditionResult:
    """Measured label errors and pose errors of one condition over the frames.

    Attributes
    ----------
    condition : Condition
    wrong_rate : float
        Share of the fitted labels that are wrong (1 − precision).
    missing_rate : float
        Share of the dots seen by both cameras that reached the fit without a label.
    error_rate : float
        The condition's identification error rate: ``missing_rate`` for the ``drop_*``
        kinds, ``wrong_rate`` otherwise.
    fingertip_error_rate : float
        Share of the fingertip (distal phalanx) dots seen by both cameras that did not
        reach the fit with their correct label (wrong or missing).
    labelled_per_frame : float
        Mean number of labelled dots given to the fit.
    pose : dict
        :func:`dotglove.evaluate.pose_errors`: ``joint_deg``, ``fingertip_mm``,
        ``wrist_mm``, ``wrist_deg`` (each ``median``/``p95``), ``frames_posed``.
    statuses : dict
        Fit statuses and their frame counts.
    fingertip_mm_median_all : float
        Median fingertip error over all frames and tips [mm], a frame without a pose
        counting as an infinite error (``inf`` when at least half the frames have none).
        The break-down criterion.
    """

    condition: Condition
    wrong_rate: float
    missing_rate: float
    error_rate: float
    fingertip_error_rate: float
    labelled_per_frame: float
    pose: dict[str, Any]
    statuses: dict[str, int]
    fingertip_mm_median_all: float = math.inf

    def row(self) -> dict[str, Any]:
        """The condition's CSV row (flat; errors in deg and mm)."""
        c = self.condition
        out: dict[str, Any] = {
            "kind": c.kind,
            "rate": "" if c.rate is None else round(c.rate, 4),
            "prior": "kalman" if c.prior else "none",
            "error_rate": round(self.error_rate, 4),
            "wrong_rate": round(self.wrong_rate, 4),
            "missing_rate": round(self.missing_rate, 4),
            "fingertip_error_rate": round(self.fingertip_error_rate, 4),
            "labelled_per_frame": round(self.labelled_per_frame, 1),
            "frames": self.pose["frames"],
            "frames_posed": self.pose["frames_posed"],
            "frames_ok": self.statuses.get("ok", 0),
            "fingertip_mm_median_all": (
                round(self.fingertip_mm_median_all, 3)
                if math.isfinite(self.fingertip_mm_median_all)
                else ""
            ),
        }
        for m in METRICS:
            for s in ("median", "p95"):
                v = self.pose[m][s]
                out[f"{m}_{s}"] = "" if v is None else v
        return out

    def to_json(self) -> dict[str, Any]:
        return {
            **self.row(),
            **asdict(self.condition),  # rate as a number or null, prior as a bool
            "pose": self.pose,
            "statuses": self.statuses,
        }


@dataclass(frozen=True)
class StudyResult:
    """Every condition of a study, with what it ran on.

    Attributes
    ----------
    options : StudyOptions
    take : str
        Where the take came from.
    frames : int
        Frames used.
    results : tuple of ConditionResult
    triangulation_error_mm : dict or None
        End to end only: distance of the triangulated dots from their truth dots (median,
        p95) [mm], to compare with the injected noise.
    """

    options: StudyOptions
    take: str
    frames: int
    results: tuple[ConditionResult, ...]
    triangulation_error_mm: dict[str, float | None] | None = None

    def series(self, kind: str, prior: bool) -> list[ConditionResult]:
        """The results of one error kind, with or without the prior, by increasing rate."""
        rows = [r for r in self.results if r.condition.kind == kind and r.condition.prior == prior]
        return sorted(rows, key=lambda r: r.condition.rate or 0.0)

    def breakdown(self) -> dict[str, dict[str, Any]]:
        """Per kind and prior: the largest error rate with fingertip median under threshold.

        The rates are walked upward; the break-down point is the last measured error rate
        before the first rate whose fingertip median error reaches ``tip_threshold_mm``,
        frames without a pose counting as infinite errors
        (:attr:`ConditionResult.fingertip_mm_median_all`). ``None`` when even the smallest
        rate fails.
        """
        out: dict[str, dict[str, Any]] = {}
        th = self.options.tip_threshold_mm
        for kind in self.options.kinds:
            for prior in (True, False):
                rows = self.series(kind, prior)
                if not rows:
                    continue
                last, broke_at = None, None
                for r in rows:
                    tip = r.fingertip_mm_median_all
                    if not tip < th:  # NaN/inf: most frames had no pose
                        broke_at = r
                        break
                    last = r
                out[f"{kind}/{'kalman' if prior else 'no_prior'}"] = {
                    "kind": kind,
                    "prior": prior,
                    "max_ok_rate": None if last is None else last.condition.rate,
                    "max_ok_error_rate": None if last is None else round(last.error_rate, 4),
                    "max_ok_fingertip_error_rate": (
                        None if last is None else round(last.fingertip_error_rate, 4)
                    ),
                    "fails_at_rate": None if broke_at is None else broke_at.condition.rate,
                    "tested_up_to": rows[-1].condition.rate,
                }
        return out

    def summary(self) -> str:
        """A short text: break-down points per kind, and the end-to-end methods."""
        th = self.options.tip_threshold_mm
        lines = [
            f"dotglove study of {self.take} ({self.frames} frames, seed {self.options.seed})",
            f"largest identification error rate with fingertip median error < {th:g} mm "
            "(all frames; no pose = infinite error):",
        ]
        for b in self.breakdown().values():
            tag = f"  {b['kind']:<17} {'kalman' if b['prior'] else 'no prior':<9}"
            if b["max_ok_rate"] is None:
                lines.append(f"{tag} fails already at {b['fails_at_rate']:.0%}")
                continue
            txt = f"{tag} {b['max_ok_error_rate']:6.1%}"
            txt += f" (fingertip dots {b['max_ok_fingertip_error_rate']:6.1%})"
            if b["fails_at_rate"] is None:
                txt += f"  holds up to {b['tested_up_to']:.0%}, the largest rate tested"
            else:
                txt += f"  fails at {b['fails_at_rate']:.0%}"
            lines.append(txt)
        e2e = [r for r in self.results if r.condition.kind in METHODS]
        if e2e:
            lines.append("end to end (label error / unlabelled / fingertip median):")
            for r in e2e:
                tip = r.pose["fingertip_mm"]["median"]
                tip_s = "no pose" if tip is None else f"{tip:.2f} mm"
                lines.append(
                    f"  {r.condition.kind:<13} {'kalman' if r.condition.prior else 'no prior':<9}"
                    f" {r.wrong_rate:6.1%} / {r.missing_rate:6.1%} / {tip_s}"
                )
        if self.triangulation_error_mm is not None:
            t = self.triangulation_error_mm
            lines.append(
                f"triangulation error of the real pipeline: median {t['median']} mm, "
                f"p95 {t['p95']} mm"
            )
        return "\n".join(lines)

    def to_json(self) -> dict[str, Any]:
        opts = asdict(self.options)
        return {
            "take": self.take,
            "frames": self.frames,
            "options": opts,
            "kinds": {k: KINDS[k] for k in self.options.kinds},
            "methods": METHODS if self.options.end_to_end else {},
            "triangulation_error_mm": self.triangulation_error_mm,
            "breakdown": self.breakdown(),
            "conditions": [r.to_json() for r in self.results],
        }


# --------------------------------------------------------------------------- injection


@dataclass(frozen=True)
class _Frame:
    """One frame's clean observation: true ids and noisy positions of the dots seen."""

    ids: np.ndarray
    xyz_cam_m: np.ndarray


@dataclass(frozen=True)
class _Observed:
    """Labels given to the fit (ids possibly wrong, positions [m]) and error counts."""

    ids: np.ndarray
    xyz_cam_m: np.ndarray
    wrong: int
    seen: int
    tip_seen: int
    tip_bad: int


class _Injector:
    """Corrupts a frame's true labels; glove tables built once."""

    def __init__(self, glove: Glove, options: StudyOptions) -> None:
        self.ids = np.asarray(glove.ids, dtype=np.int64)
        self.row_of = {int(i): k for k, i in enumerate(self.ids)}
        link = np.asarray(glove.link)
        names = np.asarray(SKIN_LINKS)[link]
        self.distal = np.char.endswith(names.astype(str), "_distal")
        self.finger = np.char.startswith(names.astype(str), options.finger + "_")
        self.palm_side = np.asarray(glove.side) == 0
        p, side, hue = np.asarray(glove.p_rest_m), np.asarray(glove.side), glove.hue_index
        tree = cKDTree(p)
        self.neighbours: list[np.ndarray] = []
        self.same_hue: list[np.ndarray] = []
        for k in range(len(p)):
            near = np.asarray(tree.query_ball_point(p[k], options.neighbour_radius_m), dtype=int)
            near = near[(near != k) & (side[near] == side[k])]
            if near.size == 0:  # an isolated dot: its nearest dot is the plausible confusion
                near = np.asarray([tree.query(p[k], k=2)[1][1]])
            self.neighbours.append(near)
            far = np.linalg.norm(p - p[k], axis=1) >= options.same_hue_min_m
            self.same_hue.append(np.flatnonzero(far & (hue == hue[k])))

    def _focus(self, kind: str) -> np.ndarray | None:
        if kind.endswith("_fingertips"):
            return self.distal
        if kind == "drop_finger":
            return self.finger
        if kind == "drop_palm_side":
            return self.palm_side
        return None

    def apply(self, frame: _Frame, kind: str, rate: float, rng: np.random.Generator) -> _Observed:
        n = len(frame.ids)
        rows = np.fromiter((self.row_of[int(i)] for i in frame.ids), dtype=np.int64, count=n)
        n_hit = round(rate * n)
        focus = self._focus(kind)
        if focus is None:
            hit = rng.permutation(n)[:n_hit]
        else:
            # Concentrated errors: focus dots first (random order), then the rest.
            f = focus[rows]
            order = np.concatenate(
                [rng.permutation(np.flatnonzero(f)), rng.permutation(np.flatnonzero(~f))]
            )
            hit = order[:n_hit]
        tip = self.distal[rows]
        if kind.startswith("drop_"):
            keep = np.ones(n, dtype=bool)
            keep[hit] = False
            tip_bad = int(np.count_nonzero(tip & ~keep))
            return _Observed(frame.ids[keep], frame.xyz_cam_m[keep], 0, n, int(tip.sum()), tip_bad)
        ids = frame.ids.copy()
        m = len(self.ids)
        for j in hit:
            r = rows[j]
            if kind == "wrong_neighbour":
                new = rng.choice(self.neighbours[r])
            elif kind == "wrong_hue" and self.same_hue[r].size:
                new = rng.choice(self.same_hue[r])
            else:  # uniform over the other glove dots
                new = int(rng.integers(0, m - 1))
                new += new >= r
            ids[j] = self.ids[new]
        bad = ids != frame.ids
        tip_bad = int(np.count_nonzero(bad & tip))
        return _Observed(ids, frame.xyz_cam_m.copy(), int(bad.sum()), n, int(tip.sum()), tip_bad)

    def is_fingertip(self, ids: np.ndarray) -> np.ndarray:
        """(N,) whether each glove id (-1 allowed: False) is on a distal phalanx."""
        out = np.zeros(len(ids), dtype=bool)
        for j, i in enumerate(np.asarray(ids)):
            k = self.row_of.get(int(i))
            out[j] = k is not None and bool(self.distal[k])
        return out


def _rng(seed: int, *stream: int) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, *stream])))


def clean_frames(truth: Any, n_frames: int, options: StudyOptions) -> list[_Frame]:
    """The dots seen by both cameras per frame, true ids, noisy true positions [m]."""
    frames = []
    for f in range(n_frames):
        seen = np.asarray(truth.visible_left[f]) & np.asarray(truth.visible_right[f])
        xyz = np.asarray(truth.xyz_cam_m[f], dtype=float)[seen]
        rng = _rng(options.seed, 0, f)
        ray = xyz / np.maximum(np.linalg.norm(xyz, axis=1, keepdims=True), 1e-9)
        noise = rng.normal(0.0, options.noise_lateral_m, xyz.shape)
        noise += ray * rng.normal(0.0, options.noise_depth_m, (len(xyz), 1))
        frames.append(_Frame(np.asarray(truth.dot_ids, dtype=np.int64)[seen], xyz + noise))
    return frames


# ------------------------------------------------------------------------------ fitting


class _Fitters:
    """The two fits of every condition: per frame without prior, and Kalman-tracked."""

    def __init__(self, hand: HandModel, glove: Glove, options: StudyOptions) -> None:
        self.hand = hand
        self.fitter = HandFitter(hand, glove, options.fit)
        self.tracker = HandTracker(hand, glove, options.fit, options.tracker)

    def run(
        self, labels: Sequence[tuple[np.ndarray, np.ndarray]], prior: bool, dt: float
    ) -> tuple[np.ndarray, dict[str, int]]:
        """(F, 27) configurations (NaN rows: no pose) and status counts."""
        q = np.full((len(labels), self.hand.nq), np.nan)
        statuses: dict[str, int] = {}
        self.tracker.reset()
        for f, (ids, xyz) in enumerate(labels):
            if prior:
                res = self.tracker.step(ids, xyz, dt)
            else:
                res = self.fitter.fit(ids, xyz)
            statuses[res.status] = statuses.get(res.status, 0) + 1
            if res.status in ("ok", "predicted") and np.all(np.isfinite(res.q)):
                q[f] = res.q
        return q, statuses


def _result(
    cond: Condition,
    q: np.ndarray,
    q_true: np.ndarray,
    statuses: dict[str, int],
    hand: HandModel,
    *,
    wrong: int,
    labelled: int,
    seen: int,
    tip_seen: int,
    tip_bad: int,
) -> ConditionResult:
    wrong_rate = wrong / labelled if labelled else 0.0
    missing_rate = max(0.0, 1.0 - labelled / seen) if seen else 0.0
    error_rate = missing_rate if cond.kind.startswith("drop_") else wrong_rate
    return ConditionResult(
        condition=cond,
        wrong_rate=wrong_rate,
        missing_rate=missing_rate,
        error_rate=error_rate,
        fingertip_error_rate=tip_bad / tip_seen if tip_seen else 0.0,
        labelled_per_frame=labelled / max(len(q), 1),
        pose=pose_errors(hand, q, q_true),
        fingertip_mm_median_all=_tip_median_all(hand, q, q_true),
        statuses=dict(sorted(statuses.items())),
    )


def _tip_median_all(hand: HandModel, q: np.ndarray, q_true: np.ndarray) -> float:
    """Median fingertip error [mm] over frames × tips, no pose = infinite error."""
    err = np.full((len(q), 5), np.inf)
    for f in range(len(q)):
        if np.all(np.isfinite(q[f])):
            d = hand.tip_positions(q[f]) - hand.tip_positions(q_true[f])
            err[f] = np.linalg.norm(d, axis=1) * 1e3
    return float(np.median(err)) if err.size else math.inf


def _end_to_end(
    take: Any,
    n_frames: int,
    hand: HandModel,
    glove: Glove,
    fitters: _Fitters,
    injector: _Injector,
    progress: bool,
) -> tuple[list[ConditionResult], dict[str, float | None]]:
    """eq. (1), eq. (2) and tracking-by-fitting from the images, each fitted both ways."""
    from dotglove.pipeline import Pipeline, PipelineOptions
    from dotglove.tracking import TrackingParams
    from identify import IdentifyParams

    opts = fitters.fitter.options
    tracked = Pipeline(
        take.rig,
        hand=hand,
        glove=glove,
        options=PipelineOptions(
            identify=IdentifyParams.recommended(), tracking=TrackingParams(), fit=opts
        ),
    )
    eq1 = Pipeline(
        take.rig,
        hand=hand,
        glove=glove,
        options=PipelineOptions(identify=IdentifyParams.recommended(score="eq1"), tracking=None),
    )
    truth = take.truth
    labels: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {m: [] for m in METHODS}
    counts = {m: {"wrong": 0, "labelled": 0, "tip_bad": 0} for m in METHODS}
    q_tracked = np.full((n_frames, hand.nq), np.nan)
    st_tracked: dict[str, int] = {}
    seen_total, tip_seen, tri_err = 0, 0, []
    for f in tqdm(range(n_frames), desc="study: identify", unit="frame", disable=not progress):
        left, right = take.frame(f)
        t_s = f / take.fps
        ft = frame_truth(truth, f)
        seen_total += int(np.count_nonzero(ft.visible))
        tips_seen_now = int(np.count_nonzero(injector.is_fingertip(truth.dot_ids[ft.visible])))
        tip_seen += tips_seen_now
        r_tr = tracked.process(left, right, frame=f, time_s=t_s)
        r_eq1 = eq1.process(left, right, frame=f, time_s=t_s)
        st_tracked[r_tr.status] = st_tracked.get(r_tr.status, 0) + 1
        if r_tr.q is not None:
            q_tracked[f] = r_tr.q
        for method, res, lab in (
            ("e2e_eq1", r_eq1, r_eq1.scratch_id),
            ("e2e_eq2", r_tr, r_tr.scratch_id),
            ("e2e_tracking", r_tr, r_tr.model_id),
        ):
            xyz = res.dots.xyz_cam_m.reshape(-1, 3)
            true_ids = true_dot_of_detections(xyz, ft)
            ok = lab >= 0
            labels[method].append((lab[ok], xyz[ok]))
            counts[method]["labelled"] += int(np.count_nonzero(ok))
            counts[method]["wrong"] += int(np.count_nonzero(ok & (lab != true_ids)))
            right = ok & (lab == true_ids) & injector.is_fingertip(true_ids)
            counts[method]["tip_bad"] += tips_seen_now - int(np.count_nonzero(right))
            if method == "e2e_eq1":
                match = true_ids >= 0
                rows = np.searchsorted(truth.dot_ids, true_ids[match])
                d = np.linalg.norm(xyz[match] - truth.xyz_cam_m[f][rows], axis=1)
                tri_err.append(d * 1e3)
    q_true = truth.q[:n_frames]
    dt = 1.0 / take.fps
    out = []
    for method in METHODS:
        for prior in (True, False):
            cond = Condition(method, None, prior)
            if method == "e2e_tracking" and prior:
                # The pipeline's own track: its labels came from this very fit's prediction.
                q, st = q_tracked, st_tracked
            else:
                q, st = fitters.run(labels[method], prior, dt)
            out.append(
                _result(
                    cond, q, q_true, st, hand, seen=seen_total, tip_seen=tip_seen, **counts[method]
                )
            )
    err = np.concatenate(tri_err) if tri_err else np.zeros(0)
    tri = {
        "median": round(float(np.median(err)), 3) if err.size else None,
        "p95": round(float(np.percentile(err, 95)), 3) if err.size else None,
    }
    return out, tri


def run_study(
    take: Any,
    options: StudyOptions | None = None,
    *,
    hand: HandModel | None = None,
    glove: Glove | None = None,
    progress: bool = False,
) -> StudyResult:
    """Run every condition of the study on ``take``.

    Parameters
    ----------
    take : synth.Take
        A take with truth (e.g. from ``dotglove synth`` or :func:`synth.record`).
    options : StudyOptions, optional
    hand, glove : optional
        Default: the committed ones (the glove must carry the truth's dot ids).
    progress : bool
        Show tqdm bars on stderr.

    Returns
    -------
    StudyResult

    Raises
    ------
    StudyError
        The take has no truth, or its dots are not the glove's.
    """
    options = options or StudyOptions()
    truth = getattr(take, "truth", None)
    source = Path(str(getattr(take, "source", "take")).strip("'\"")).name
    motion = getattr(take, "meta", {}).get("motion")
    if motion:
        source = f"{source} ({motion})"
    if truth is None:
        raise StudyError(
            f"take {source!r} has no truth.npz; the study needs a take with ground truth "
            "(e.g. one made by `dotglove synth`)"
        )
    hand = hand or load_hand()
    glove = glove or load_glove()
    if not np.isin(truth.dot_ids, glove.ids).all():
        raise StudyError(f"take {source!r}: its truth dots are not the glove's dot ids")
    n = truth.n_frames if options.n_frames is None else min(options.n_frames, truth.n_frames)
    if options.n_frames is not None and options.n_frames > truth.n_frames:
        log.warning("the take has only %d frames; using all of them", truth.n_frames)
    t0 = time.perf_counter()
    frames = clean_frames(truth, n, options)
    injector = _Injector(glove, options)
    fitters = _Fitters(hand, glove, options)
    q_true = truth.q[:n]
    dt = 1.0 / float(getattr(take, "fps", 30.0))
    cells = [
        (kind, rate)
        for kind in KINDS
        if kind in options.kinds
        for rate in (options.rates if kind in WRONG_KINDS else options.drop_rates)
    ]
    results: list[ConditionResult] = []
    kind_index = {k: i for i, k in enumerate(KINDS)}
    for kind, rate in tqdm(cells, desc="study: inject", unit="cond", disable=not progress):
        observed = [
            injector.apply(
                fr, kind, rate, _rng(options.seed, 1, kind_index[kind], round(rate * 1e4), f)
            )
            for f, fr in enumerate(frames)
        ]
        labels = [(o.ids, o.xyz_cam_m) for o in observed]
        counts = {
            "wrong": sum(o.wrong for o in observed),
            "labelled": sum(len(o.ids) for o in observed),
            "seen": sum(o.seen for o in observed),
            "tip_seen": sum(o.tip_seen for o in observed),
            "tip_bad": sum(o.tip_bad for o in observed),
        }
        for prior in (True, False):
            q, st = fitters.run(labels, prior, dt)
            results.append(_result(Condition(kind, rate, prior), q, q_true, st, hand, **counts))
    tri = None
    if options.end_to_end:
        e2e, tri = _end_to_end(take, n, hand, glove, fitters, injector, progress)
        results.extend(e2e)
    log.info(
        "study of %d conditions on %d frames in %.1f s", len(results), n, time.perf_counter() - t0
    )
    return StudyResult(options, source, n, tuple(results), tri)


# ------------------------------------------------------------------------------ outputs


def plot_study(result: StudyResult, path: str | Path, metric: str = "fingertip_mm") -> Path:
    """Median ``metric`` against the identification error rate, one line per kind.

    Left panel: wrong labels (x = share of wrong labels), with the end-to-end methods as
    markers; right panel: dropped dots (x = share unlabelled). Solid lines: Kalman prior;
    dashed: no prior. The y axis is logarithmic.
    """
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    units = {"fingertip_mm": "mm", "joint_deg": "deg", "wrist_mm": "mm", "wrist_deg": "deg"}
    fig = Figure(figsize=(10, 4.2), dpi=90, layout="constrained")
    axes = fig.subplots(1, 2, sharey=True)
    colours = dict(zip(KINDS, [f"C{i}" for i in range(10)], strict=False))
    panels = ((axes[0], WRONG_KINDS, "wrong labels"), (axes[1], DROP_KINDS, "dropped dots"))
    for ax, kinds, title in panels:
        for kind in kinds:
            for prior in (True, False):
                rows = result.series(kind, prior)
                pts = [(r.error_rate * 100, r.pose[metric]["median"]) for r in rows]
                # No pose at all (every fit rejected): an x on the top edge.
                lost = [x for x, y in pts if y is None]
                if lost:
                    ax.plot(
                        lost,
                        [0.97] * len(lost),
                        "x",
                        color=colours[kind],
                        ms=8 if prior else 5,
                        transform=ax.get_xaxis_transform(),
                        label="_nolegend_",
                    )
                pts = [(x, y) for x, y in pts if y is not None and y > 0]
                if not pts:
                    continue
                x, y = zip(*pts, strict=True)
                ax.plot(
                    x,
                    y,
                    ls="-" if prior else "--",
                    marker="o" if prior else ".",
                    color=colours[kind],
                    label=kind if prior else "_nolegend_",
                )
        ax.set_title(f"{title} (solid/filled: Kalman prior; dashed/hollow: none)", fontsize=9)
        ax.set_xlabel(f"identification error rate: {title} [%]  (x on top: no pose)")
        ax.grid(True, alpha=0.3)
        if metric == "fingertip_mm":
            ax.axhline(result.options.tip_threshold_mm, color="k", lw=0.8, ls=":")
    markers = {"e2e_eq1": "s", "e2e_eq2": "^", "e2e_tracking": "*"}
    for r in result.results:
        if r.condition.kind in METHODS:
            y, transform = r.pose[metric]["median"], axes[0].transData
            if not y:  # no pose: on the top edge
                y, transform = 0.97, axes[0].get_xaxis_transform()
            axes[0].plot(
                r.wrong_rate * 100,
                y,
                transform=transform,
                marker=markers[r.condition.kind],
                ms=9,
                ls="none",
                mfc="k" if r.condition.prior else "none",
                mec="k",
                label=f"{r.condition.kind[4:]} (end to end)" if r.condition.prior else "_nolegend_",
            )
    axes[0].set_yscale("log")
    axes[0].set_ylabel(f"median {metric.rsplit('_', 1)[0]} error [{units[metric]}]")
    for ax in axes:
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=6.5, ncol=2)
    fig.suptitle(
        f"dotglove study: {result.take} ({result.frames} frames, seed {result.options.seed})",
        fontsize=10,
    )
    path = Path(path)
    fig.savefig(path)
    return path


def write_study(result: StudyResult, out_dir: str | Path, *, plots: bool = True) -> dict[str, Path]:
    """Write ``study.csv``, ``study.json``, ``summary.txt`` and (optionally) the PNG plots.

    Returns the written paths by role (keys of :data:`FILES`).
    """
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StudyError(f"cannot create output folder {str(out)!r}: {exc.strerror}") from exc
    paths = {k: out / v for k, v in FILES.items()}
    rows = [r.row() for r in result.results]
    with paths["csv"].open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    paths["json"].write_text(json.dumps(result.to_json(), indent=2) + "\n")
    paths["summary"].write_text(result.summary() + "\n")
    if plots:
        plot_study(result, paths["fingertip_plot"], "fingertip_mm")
        _plot_grid(result, paths["pose_plot"])
    else:
        del paths["fingertip_plot"], paths["pose_plot"]
    return paths


def _plot_grid(result: StudyResult, path: Path) -> Path:
    """All four metrics (median) against the error rate, Kalman prior solid, none dashed."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 8), dpi=80, layout="constrained")
    axes = fig.subplots(2, 4)
    labels = {
        "joint_deg": "joint [deg]",
        "fingertip_mm": "fingertip [mm]",
        "wrist_mm": "wrist [mm]",
        "wrist_deg": "wrist [deg]",
    }
    for row, (kinds, what) in enumerate(((WRONG_KINDS, "wrong"), (DROP_KINDS, "dropped"))):
        for col, metric in enumerate(METRICS):
            ax = axes[row, col]
            for i, kind in enumerate(KINDS):
                if kind not in kinds:
                    continue
                for prior in (True, False):
                    rows = result.series(kind, prior)
                    pts = [(r.error_rate * 100, r.pose[metric]["median"]) for r in rows]
                    pts = [(x, y) for x, y in pts if y is not None]
                    if pts:
                        x, y = zip(*pts, strict=True)
                        ax.plot(x, y, ls="-" if prior else "--", color=f"C{i}", label=kind)
            ax.set_xlabel(f"{what} [%]", fontsize=8)
            ax.set_title(f"median {labels[metric]}", fontsize=9)
            ax.grid(True, alpha=0.3)
            ax.tick_params(labelsize=7)
        handles, names = axes[row, 0].get_legend_handles_labels()
        if handles:
            uniq = dict(zip(names, handles, strict=True))
            axes[row, 0].legend(uniq.values(), uniq.keys(), fontsize=6)
    fig.suptitle("pose error against identification error (solid: Kalman prior, dashed: none)")
    fig.savefig(path)
    return path


# ----------------------------------------------------------------------------------- CLI


def parse_percentages(text: str, what: str = "rates") -> tuple[float, ...]:
    """``"0,5,10"`` (percent) -> ``(0.0, 0.05, 0.1)``; :class:`StudyError` if malformed."""
    try:
        vals = tuple(float(t) / 100.0 for t in text.split(",") if t.strip())
    except ValueError:
        raise StudyError(
            f"--{what} must be comma-separated percentages like 0,5,10, got {text!r}"
        ) from None
    if not vals or not all(0.0 <= v <= 1.0 for v in vals):
        raise StudyError(f"--{what} must be percentages between 0 and 100, got {text!r}")
    return vals


def _cmd_study(args: argparse.Namespace) -> int:
    from synth import read_take

    kinds = tuple(args.kinds.split(",")) if args.kinds else tuple(KINDS)
    options = StudyOptions(
        rates=parse_percentages(args.rates, "rates"),
        drop_rates=parse_percentages(args.drop_rates, "drop-rates"),
        kinds=kinds,
        end_to_end=not args.no_images,
        n_frames=args.frames,
        seed=args.seed,
    )
    take = read_take(args.take)
    result = run_study(take, options, progress=not args.quiet)
    paths = write_study(result, args.out, plots=not args.no_plots)
    sys.stdout.write(result.summary() + "\n")
    for role, p in paths.items():
        sys.stdout.write(f"{role:<15} {p}\n")
    return 0


def register(sub: Any) -> argparse.ArgumentParser:
    """Add the ``study`` subcommand to the CLI's subparsers object."""
    text = "how identification errors affect the fitted pose (on a take with truth)"
    p = sub.add_parser(
        "study", help=text, description=__doc__.split("\n\n")[0] if __doc__ else text
    )
    p.add_argument("take", help="take folder with truth.npz (e.g. from `dotglove synth`)")
    p.add_argument("--out", required=True, help="output folder (CSV, JSON, summary, plots)")
    p.add_argument("--seed", type=int, default=0, help="seed of noise and injected errors")
    p.add_argument(
        "--rates",
        default="0,5,10,20,30,50",
        help="wrong-label rates [%%] (default 0,5,10,20,30,50)",
    )
    p.add_argument(
        "--drop-rates", default="0,10,20,30,50,70", help="dropped-dot rates [%%] (default 0..70)"
    )
    p.add_argument("--kinds", default=None, help=f"comma-separated subset of {','.join(KINDS)}")
    p.add_argument("--frames", type=int, default=None, help="use the first N frames")
    p.add_argument(
        "--no-images",
        action="store_true",
        help="skip the end-to-end part (identification from the take's images)",
    )
    p.add_argument("--no-plots", action="store_true", help="write no PNG plots")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_cmd_study)
    return p


__all__ = [
    "DROP_KINDS",
    "KINDS",
    "METHODS",
    "WRONG_KINDS",
    "Condition",
    "ConditionResult",
    "StudyError",
    "StudyOptions",
    "StudyResult",
    "clean_frames",
    "parse_percentages",
    "plot_study",
    "register",
    "run_study",
    "write_study",
]
