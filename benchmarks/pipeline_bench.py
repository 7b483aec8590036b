"""End-to-end benchmark: rendered stereo takes → extraction → stereo → identification → fit.

Runs on one core (it pins itself to CPU 0). For each motion and each TEST seed
(``benchmarks/seeds.py``: no setting was tuned on them) it renders a take with ``synth``
(rendering and disk are not timed), tracks it twice with the full pipeline —
tracking-by-fitting merged with eq. (2) labels, and eq. (2) from scratch alone — and
scores both against the truth.

Denominators, named (the README quotes these):

* ``recall_visible`` = correct labels / dots visible in both cameras (the headline);
  ``recall_triangulated`` = correct labels / triangulated detections with a true dot.
* ``funnel`` (per frame, mean): ``visible`` dots seen by both cameras → ``detected`` in
  both images (a 2D detection within 2 px of the dot's true centre in each) →
  ``matched`` (a triangulated detection is that dot) → ``labelled`` (it got a label) →
  ``correct`` (the right one), for the merged labels.
* ``fingertips``: labels that *name* a fingertip dot (a dot on a distal phalanx) for
  precision, fingertip dots seen by both cameras for recall.
* ``digits``: every digit of every frame is a positive when its fingertip is more than
  10 mm from the truth (or there is no pose); it is flagged when its status is not
  ``tracked``. ``flag_recall`` = flagged positives / positives, ``flag_precision`` =
  flagged positives / flagged; ``tip_mm_p95_tracked`` = fingertip p95 over digits
  reported ``tracked``.

Last line: one JSON object with ``fps``, ``ms_per_stage``, ``ms_per_frame_p99``, and,
overall and per motion, ``merged`` / ``tracking`` / ``eq2_wta`` label scores,
``funnel``, ``fingertips``, ``digits``, ``tip_mm_median``, ``tip_mm_p95``,
``tip_mm_p95_tracked``, ``joint_deg_median``, ``joint_deg_p95``, ``ok_share`` and the
from-scratch pose.

Usage: ``python benchmarks/pipeline_bench.py [--frames 60] [--motions a,b,...]
[--seeds 101,102,103]``
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.seeds import TEST_SEEDS
from dotglove.evaluate import LabelCounts, frame_truth, pose_errors, true_dot_of_detections
from dotglove.pipeline import STAGES, Pipeline, PipelineOptions
from handmodel import DIGITS, load_glove, load_hand
from synth import record

MOTIONS = (
    "grasp_sequence",
    "fist",
    "wrist_rotation",
    "random",
    "pinch",
    "open_palm",
    "open_back",
)
DETECT_TOL_PX = 2.0
WRONG_TIP_MM = 10.0
LABELS = ("eq2_wta", "tracking", "merged")


@dataclass
class Tally:
    """Everything counted over some frames."""

    labels: dict[str, LabelCounts] = field(
        default_factory=lambda: {k: LabelCounts() for k in LABELS}
    )
    tips: dict[str, LabelCounts] = field(default_factory=lambda: {k: LabelCounts() for k in LABELS})
    funnel: dict[str, int] = field(
        default_factory=lambda: dict.fromkeys(
            ("visible", "detected", "matched", "labelled", "correct"), 0
        )
    )
    frames: int = 0
    ok: int = 0
    positives: int = 0
    flagged: int = 0
    flagged_positives: int = 0
    tip_err: list[np.ndarray] = field(default_factory=list)
    tip_tracked: list[float] = field(default_factory=list)
    q: list[np.ndarray] = field(default_factory=list)
    q_scratch: list[np.ndarray] = field(default_factory=list)
    q_true: list[np.ndarray] = field(default_factory=list)

    def merge(self, other: Tally) -> None:
        for k in LABELS:
            self.labels[k].merge(other.labels[k])
            self.tips[k].merge(other.tips[k])
        for k in self.funnel:
            self.funnel[k] += other.funnel[k]
        for name in ("frames", "ok", "positives", "flagged", "flagged_positives"):
            setattr(self, name, getattr(self, name) + getattr(other, name))
        for name in ("tip_err", "tip_tracked", "q", "q_scratch", "q_true"):
            getattr(self, name).extend(getattr(other, name))


def _detected(uv_px: np.ndarray, truth_uv: np.ndarray) -> np.ndarray:
    """(M,) whether each true dot centre has a detection within DETECT_TOL_PX."""
    if len(uv_px) == 0 or len(truth_uv) == 0:
        return np.zeros(len(truth_uv), dtype=bool)
    d, _ = cKDTree(uv_px).query(truth_uv)
    return d <= DETECT_TOL_PX


def run(take, hand, glove, options, tally: Tally, scratch_only: bool = False):
    """Track one take into ``tally``; return per-stage and per-frame times [ms]."""
    pipeline = Pipeline(take.rig, hand=hand, glove=glove, options=options, fps=take.fps)
    tips = glove.fingertip_ids()
    times: dict[str, list[float]] = {s: [] for s in STAGES}
    per_frame: list[float] = []
    truth = take.truth
    for i in range(take.n_frames):
        left, right = take.frame(i)
        t0 = time.perf_counter()
        res = pipeline.process(left, right, frame=i, time_s=i / take.fps)
        per_frame.append((time.perf_counter() - t0) * 1e3)
        q = res.q if res.q is not None else np.full(hand.nq, np.nan)
        if scratch_only:
            tally.q_scratch.append(q)
            continue
        for s in STAGES:
            if s in res.ms:
                times[s].append(res.ms[s])
        ft = frame_truth(truth, i)
        true_ids = true_dot_of_detections(res.dots.xyz_cam_m, ft)
        n_vis = int(np.count_nonzero(ft.visible))
        n_vis_tip = int(np.count_nonzero(ft.visible & np.isin(ft.dot_ids, tips)))
        for key, labels in (
            ("eq2_wta", res.scratch_id),
            ("tracking", res.track_id),
            ("merged", res.model_id),
        ):
            tally.labels[key].add(labels, true_ids, n_visible=n_vis)
            tally.tips[key].add(labels, true_ids, tips, n_visible=n_vis_tip)
        vis = ft.visible
        det = _detected(res.uv_left_px, truth.uv_left_px[i][vis]) & _detected(
            res.uv_right_px, truth.uv_right_px[i][vis]
        )
        matched = np.unique(true_ids[true_ids >= 0])
        lab = res.model_id >= 0
        tally.funnel["visible"] += n_vis
        tally.funnel["detected"] += int(np.count_nonzero(det))
        tally.funnel["matched"] += int(matched.size)
        tally.funnel["labelled"] += int(np.unique(true_ids[(true_ids >= 0) & lab]).size)
        tally.funnel["correct"] += int(np.count_nonzero(lab & (res.model_id == true_ids)))
        tally.frames += 1
        tally.ok += res.status == "ok"
        if res.q is None:
            err = np.full(len(DIGITS), np.inf)
        else:
            err = np.linalg.norm(hand.tip_positions(q) - hand.tip_positions(truth.q[i]), axis=1)
            err *= 1e3
            tally.tip_err.append(err)
        for k, name in enumerate(DIGITS):
            positive = bool(err[k] > WRONG_TIP_MM)
            flagged = res.digits[name].status != "tracked"
            tally.positives += positive
            tally.flagged += flagged
            tally.flagged_positives += positive and flagged
            if not flagged:
                tally.tip_tracked.append(float(err[k]))
        tally.q.append(q)
        tally.q_true.append(truth.q[i])
    return times, per_frame


def _pr(c: LabelCounts) -> dict:
    s = c.scores()
    return {k: s[k] for k in ("precision", "recall_visible", "recall_triangulated")}


def _round(x: float | None, digits: int = 3) -> float | None:
    return None if x is None or not np.isfinite(x) else round(float(x), digits)


def summary(t: Tally, hand) -> dict:
    """The JSON figures of a tally."""
    pe = pose_errors(hand, np.array(t.q), np.array(t.q_true))
    pe_s = pose_errors(hand, np.array(t.q_scratch), np.array(t.q_true))
    errs = np.concatenate(t.tip_err) if t.tip_err else np.zeros(0)
    n = max(t.frames, 1)
    return {
        **{k: _pr(c) for k, c in t.labels.items()},
        "funnel": {k: round(v / n, 1) for k, v in t.funnel.items()},
        "fingertips": {k: _pr(c) for k, c in t.tips.items()}["merged"],
        "fingertips_by_label": {k: _pr(c) for k, c in t.tips.items()},
        "digits": {
            "flag_recall": _round(t.flagged_positives / t.positives, 4) if t.positives else None,
            "flag_precision": _round(t.flagged_positives / t.flagged, 4) if t.flagged else None,
            "positives": t.positives,
            "flagged": t.flagged,
            "digit_frames": t.frames * len(DIGITS),
        },
        "tip_mm_median": _round(np.median(errs)) if errs.size else None,
        "tip_mm_p95": _round(np.percentile(errs, 95)) if errs.size else None,
        "tip_mm_p95_tracked": _round(np.percentile(t.tip_tracked, 95)) if t.tip_tracked else None,
        "joint_deg_median": pe["joint_deg"]["median"],
        "joint_deg_p95": pe["joint_deg"]["p95"],
        "wrist_mm_median": pe["wrist_mm"]["median"],
        "ok_share": round(t.ok / n, 4),
        "from_scratch_pose": {
            "tip_mm_median": pe_s["fingertip_mm"]["median"],
            "tip_mm_p95": pe_s["fingertip_mm"]["p95"],
            "joint_deg_median": pe_s["joint_deg"]["median"],
        },
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--motions", default=",".join(MOTIONS))
    ap.add_argument("--seeds", default=",".join(str(s) for s in TEST_SEEDS))
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity") and len(os.sched_getaffinity(0)) > 1:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core, unless taskset chose
    seeds = [int(s) for s in args.seeds.split(",")]
    hand, glove = load_hand(), load_glove()
    full, scratch = PipelineOptions(), PipelineOptions(tracking=None)
    overall = Tally()
    all_times: dict[str, list[float]] = {s: [] for s in STAGES}
    per_frame: list[float] = []
    per_motion = {}
    warm = record(args.motions.split(",")[0], 2, seed=seeds[0] + 1000)
    run(warm, hand, glove, full, Tally())  # compile kernels outside the timing
    for motion in args.motions.split(","):
        t = Tally()
        for seed in seeds:
            take = record(motion, args.frames, seed=seed)
            times, frame_ms = run(take, hand, glove, full, t)
            run(take, hand, glove, scratch, t, scratch_only=True)
            for s in STAGES:
                all_times[s] += times[s]
            per_frame += frame_ms
        per_motion[motion] = summary(t, hand)
        overall.merge(t)
        print(motion, json.dumps(per_motion[motion]), file=sys.stderr)
    out: dict = {
        "machine": f"{platform.node()} {platform.processor() or platform.machine()}",
        "cpu_affinity": sorted(os.sched_getaffinity(0)),
        "frames_per_take": args.frames,
        "seeds": seeds,
        "motions": args.motions.split(","),
        "fps": round(1e3 / float(np.mean(per_frame)), 1),
        "ms_per_frame_p99": round(float(np.percentile(per_frame, 99)), 2),
        "ms_per_stage": {s: round(float(np.median(v)), 2) for s, v in all_times.items() if v},
        "overall": summary(overall, hand),
    }
    out.update(per_motion)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
