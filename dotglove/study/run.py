"""Running a study: inject label errors into true frames, fit them, run the real
identification end to end (see :mod:`dotglove.study`)."""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree
from tqdm import tqdm

from dotglove.evaluate import frame_truth, pose_errors, true_dot_of_detections
from dotglove.study.results import (
    KINDS,
    METHODS,
    WRONG_KINDS,
    Condition,
    ConditionResult,
    StudyError,
    StudyOptions,
    StudyResult,
)
from fitting import HandFitter
from fitting.tracker import HandTracker
from handmodel import SKIN_LINKS, Glove, HandModel, load_glove, load_hand

log = logging.getLogger(__name__)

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
        self.distal = glove.on_fingertip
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
    from dotglove.focus import FocusOptions
    from dotglove.pipeline import Pipeline, PipelineOptions
    from fitting.tracking import TrackingParams
    from identify import IdentifyParams

    opts = fitters.fitter.options
    tracked = Pipeline(
        take.rig,
        hand=hand,
        glove=glove,
        # eq. (2) on every dot every frame: its labels are also the study's eq. (2) alone
        options=PipelineOptions(
            identify=IdentifyParams.recommended(),
            tracking=TrackingParams(),
            fit=opts,
            focus=FocusOptions(identify_subset=False),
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
    take : capture.Take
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
