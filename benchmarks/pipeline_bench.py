"""End-to-end benchmark: rendered stereo takes → extraction → stereo → identification → fit.

Runs on one core (it pins itself to CPU 0). For each standard motion it renders a take with
``synth`` (rendering and disk are not timed), tracks it twice with the full pipeline —
tracking-by-fitting merged with eq. (2) labels, and eq. (2) from scratch alone — and scores
both against the truth. Last line: one JSON object with ``fps``, ``ms_per_stage``,
identification precision/recall (``eq2_wta``, ``tracking``, ``merged``; fingertips
separately), ``fingertip_mm`` and ``joint_deg`` medians, overall and per motion.

Usage: ``python benchmarks/pipeline_bench.py [--frames 60] [--motions a,b,...]``
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dotglove.evaluate import LabelCounts, frame_truth, pose_errors, true_dot_of_detections
from dotglove.offline import fingertip_dot_ids
from dotglove.pipeline import STAGES, Pipeline, PipelineOptions
from handmodel import load_glove, load_hand
from synth import record

MOTIONS = ("open_palm", "open_back", "wrist_rotation", "fist", "pinch", "grasp_sequence")


def run(take, hand, glove, tips, options):
    """Track one take; return label counts, q estimates and per-stage times."""
    pipeline = Pipeline(take.rig, hand=hand, glove=glove, options=options, fps=take.fps)
    counts = {k: LabelCounts() for k in ("eq2_wta", "tracking", "merged")}
    tip_counts = {k: LabelCounts() for k in counts}
    q = np.full((take.n_frames, hand.nq), np.nan)
    times = {s: [] for s in STAGES}
    wall = 0.0
    for i in range(take.n_frames):
        left, right = take.frame(i)
        t0 = time.perf_counter()
        res = pipeline.process(left, right, frame=i, time_s=i / take.fps)
        wall += time.perf_counter() - t0
        for s in STAGES:
            if s in res.ms:
                times[s].append(res.ms[s])
        if res.q is not None:
            q[i] = res.q
        truth = frame_truth(take.truth, i)
        true_ids = true_dot_of_detections(res.dots.xyz_cam_m, truth)
        on_tip = np.isin(true_ids, tips)
        for key, labels in (
            ("eq2_wta", res.scratch_id),
            ("tracking", res.track_id),
            ("merged", res.model_id),
        ):
            counts[key].add(labels, true_ids)
            tip_counts[key].add(labels, true_ids, on_tip)
    return counts, tip_counts, q, times, wall


def pr(c: LabelCounts) -> dict:
    s = c.scores()
    return {"precision": s["precision"], "recall": s["recall"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--motions", default=",".join(MOTIONS))
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity") and len(os.sched_getaffinity(0)) > 1:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core, unless taskset chose
    hand, glove = load_hand(), load_glove()
    tips = fingertip_dot_ids(glove, hand)
    full = PipelineOptions()
    scratch = PipelineOptions(tracking=None)
    out: dict = {
        "machine": f"{platform.node()} {platform.processor() or platform.machine()}",
        "cpu_affinity": sorted(os.sched_getaffinity(0)),
        "frames_per_motion": args.frames,
    }
    total = {k: LabelCounts() for k in ("eq2_wta", "tracking", "merged")}
    total_tip = {k: LabelCounts() for k in total}
    all_times = {s: [] for s in STAGES}
    q_all, q_scratch_all, q_true_all = [], [], []
    frames, wall = 0, 0.0
    per_motion = {}
    for motion in args.motions.split(","):
        take = record(motion, args.frames, seed=args.seed)
        # Warm up compiled kernels and the solver outside the timing of the first motion.
        if frames == 0:
            run(record(motion, 2, seed=args.seed + 1), hand, glove, tips, full)
        counts, tip_counts, q, times, w = run(take, hand, glove, tips, full)
        _, _, q_s, _, _ = run(take, hand, glove, tips, scratch)
        frames += take.n_frames
        wall += w
        for s in STAGES:
            all_times[s] += times[s]
        for k in total:
            for attr in ("labelled", "correct", "matched"):
                setattr(total[k], attr, getattr(total[k], attr) + getattr(counts[k], attr))
                setattr(
                    total_tip[k], attr, getattr(total_tip[k], attr) + getattr(tip_counts[k], attr)
                )
        q_all.append(q)
        q_scratch_all.append(q_s)
        q_true_all.append(take.truth.q)
        pe = pose_errors(hand, q, take.truth.q)
        pe_s = pose_errors(hand, q_s, take.truth.q)
        per_motion[motion] = {
            **{k: pr(c) for k, c in counts.items()},
            "fingertips": {k: pr(c) for k, c in tip_counts.items()},
            "fingertip_mm": pe["fingertip_mm"]["median"],
            "joint_deg": pe["joint_deg"]["median"],
            "from_scratch_pose": {
                "fingertip_mm": pe_s["fingertip_mm"]["median"],
                "joint_deg": pe_s["joint_deg"]["median"],
                "fingertip_mm_p95": pe_s["fingertip_mm"]["p95"],
            },
            "fingertip_mm_p95": pe["fingertip_mm"]["p95"],
            "fps": round(take.n_frames / w, 1),
        }
        print(motion, json.dumps(per_motion[motion]), file=sys.stderr)
    pe = pose_errors(hand, np.vstack(q_all), np.vstack(q_true_all))
    pe_s = pose_errors(hand, np.vstack(q_scratch_all), np.vstack(q_true_all))
    out["overall"] = {
        **{k: pr(c) for k, c in total.items()},
        "fingertips": {k: pr(c) for k, c in total_tip.items()},
        "fingertip_mm": pe["fingertip_mm"]["median"],
        "fingertip_mm_p95": pe["fingertip_mm"]["p95"],
        "joint_deg": pe["joint_deg"]["median"],
        "joint_deg_p95": pe["joint_deg"]["p95"],
        "wrist_mm": pe["wrist_mm"]["median"],
        "from_scratch_pose": {
            "fingertip_mm": pe_s["fingertip_mm"]["median"],
            "fingertip_mm_p95": pe_s["fingertip_mm"]["p95"],
            "joint_deg": pe_s["joint_deg"]["median"],
            "joint_deg_p95": pe_s["joint_deg"]["p95"],
        },
    }
    out.update(per_motion)
    out["fps"] = round(frames / wall, 1)
    out["ms_per_stage"] = {s: round(float(np.median(v)), 2) for s, v in all_times.items() if v}
    out["fingertip_mm"] = out["overall"]["fingertip_mm"]
    out["joint_deg"] = out["overall"]["joint_deg"]
    out["identification"] = out["overall"]["merged"]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
