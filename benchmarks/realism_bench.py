"""Real cameras' colours: each camera factor alone, and the presets, through the pipeline.

Renders one take per motion and test seed (``benchmarks/seeds.py``: no setting was tuned
on them), then passes the same rendered frames through each camera case of
:mod:`synth.camera` (applied after rendering, exactly as ``RenderOptions(camera=...)``
does) and tracks them with the full pipeline (:class:`dotglove.pipeline.Pipeline`,
default options). Cases: the uncompressed render; JPEG (4:2:0) at quality 60-95; white
balance casts up to ±15 % per channel; chroma 4:2:2 and 4:2:0 alone; read noise σ 0-6 DN
(on top of the renderer's own); exposure ×0.6-×1.5; and the presets ``webcam``,
``machine-vision`` and ``phone``.

Per case, pooled over motions and seeds: ``detection_recall`` (triangulated detections
that are a visible dot / dots visible in both cameras), ``precision`` and
``recall_visible`` of the output labels (:class:`dotglove.evaluate.LabelCounts`),
``ok_share`` (frames with status ``ok``), ``tip_mm_median`` and ``tip_mm_p95``
(fingertip error over the frames with a pose). Presets also report each motion
(``presets.<name>.per_motion.<motion>``). Last line: one JSON object
``{"cases": {...}, "presets": {...}, ...}``.

``--baseline`` runs the settings before this change (the paper's edge detector, no white
balance, no learned hues, stereo by mutual best with margin 0.05 within 15 deg): main's
pipeline, for the before/after comparison.

Usage: ``taskset -c 0 python3 benchmarks/realism_bench.py [--frames 40]
[--motions a,b] [--seeds 101,102] [--cases a,b] [--baseline]``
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

from benchmarks.seeds import TEST_MOTIONS, TEST_SEEDS
from dotglove.evaluate import LabelCounts, frame_truth, pose_errors, true_dot_of_detections
from dotglove.pipeline import Pipeline, PipelineOptions
from handmodel import load_glove, load_hand
from identify import ExtractParams, StereoParams
from synth import CAMERA_PRESETS, CameraModel, record


def _cases() -> dict[str, CameraModel | None]:
    cases: dict[str, CameraModel | None] = {"uncompressed": None}
    for q in (60, 70, 80, 90, 95):
        cases[f"jpeg_q{q}"] = CameraModel(codec="jpeg", quality=q, chroma="420")
    casts = {
        "cast_r+15": (1.15, 1.0, 1.0),
        "cast_r-15": (0.85, 1.0, 1.0),
        "cast_b+15": (1.0, 1.0, 1.15),
        "cast_b-15": (1.0, 1.0, 0.85),
        "cast_g+15": (1.0, 1.15, 1.0),
        "cast_warm15": (1.15, 1.0, 0.85),
        "cast_cool15": (0.85, 1.0, 1.15),
        "cast_b+8_r-10": (0.90, 1.0, 1.08),
    }
    for name, g in casts.items():
        cases[name] = CameraModel(wb_gains_rgb=g)
    cases["chroma_422"] = CameraModel(chroma="422")
    cases["chroma_420"] = CameraModel(chroma="420")
    for s in (2.0, 4.0, 6.0):
        cases[f"noise_{s:g}dn"] = CameraModel(noise_sigma_dn=s)
    for e in (0.6, 0.8, 1.25, 1.5):
        cases[f"exposure_x{e:g}"] = CameraModel(exposure=e)
    # the "webcam-like" images (gamma, cast, read noise, JPEG 75): the webcam
    # preset less its Bayer mosaic, sharpening, vignetting, cross-talk and drift
    cases["issue_webcam_like"] = CameraModel(
        gamma=1.1, wb_gains_rgb=(0.90, 1.0, 1.08), noise_sigma_dn=2.0, codec="jpeg",
        quality=75, chroma="420",
    )  # fmt: skip
    return cases


class _Score:
    """Counts of one case (pooled over takes)."""

    def __init__(self) -> None:
        self.labels = LabelCounts()
        self.frames = 0
        self.ok = 0
        self.q: list[np.ndarray] = []
        self.q_true: list[np.ndarray] = []

    def merge(self, other: _Score) -> None:
        self.labels.merge(other.labels)
        self.frames += other.frames
        self.ok += other.ok
        self.q += other.q
        self.q_true += other.q_true

    def summary(self, hand) -> dict:
        s = self.labels.scores()
        pe = pose_errors(hand, np.vstack(self.q), np.vstack(self.q_true))
        return {
            "detection_recall": round(s["matched"] / s["visible"], 4) if s["visible"] else None,
            "precision": s["precision"],
            "recall_visible": s["recall_visible"],
            "ok_share": round(self.ok / self.frames, 4),
            "tip_mm_median": pe["fingertip_mm"]["median"],
            "tip_mm_p95": pe["fingertip_mm"]["p95"],
        }


def run_case(take, camera, hand, glove, options) -> tuple[_Score, list[float]]:
    """Track one take through one camera case."""
    pipeline = Pipeline(take.rig, hand=hand, glove=glove, options=options)
    streams = None if camera is None else (camera.stream(0), camera.stream(1))
    score = _Score()
    q = np.full((take.n_frames, hand.nq), np.nan)
    ms = []
    for i in range(take.n_frames):
        left, right = take.frame(i)
        if streams is not None:
            left, right = streams[0].process(left, i), streams[1].process(right, i)
        res = pipeline.process(left, right, frame=i, time_s=i / take.fps)
        ms.append(res.ms.get("extract", np.nan))
        truth = frame_truth(take.truth, i)
        true_ids = true_dot_of_detections(res.dots.xyz_cam_m, truth)
        score.labels.add(res.model_id, true_ids, n_visible=int(np.count_nonzero(truth.visible)))
        score.ok += res.status == "ok"
        if res.q is not None:
            q[i] = res.q
    score.frames = take.n_frames
    score.q.append(q)
    score.q_true.append(take.truth.q)
    return score, ms


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--motions", default=",".join(TEST_MOTIONS))
    ap.add_argument("--seeds", default=",".join(str(s) for s in TEST_SEEDS))
    ap.add_argument("--cases", default=None, help="comma-separated case/preset names")
    ap.add_argument("--baseline", action="store_true", help="main's extraction before")
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity") and len(os.sched_getaffinity(0)) > 1:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    hand, glove = load_hand(), load_glove()
    options = PipelineOptions()
    if args.baseline:
        options = PipelineOptions(
            extract=ExtractParams(detector="edges", white_balance=False),
            stereo=StereoParams(hue_gate_deg=15.0, ambiguity_margin=0.05, assignment="mutual"),
            learn_hues=False,
        )
    cases = _cases()
    presets = dict(CAMERA_PRESETS)
    if args.cases:
        wanted = set(args.cases.split(","))
        cases = {k: v for k, v in cases.items() if k in wanted}
        presets = {k: v for k, v in presets.items() if k in wanted}
    motions = args.motions.split(",")
    seeds = [int(s) for s in args.seeds.split(",")]
    scores = {k: _Score() for k in (*cases, *presets)}
    per_motion = {k: {m: _Score() for m in motions} for k in presets}
    ms: dict[str, list[float]] = {k: [] for k in scores}
    t0 = time.time()
    for motion in motions:
        for seed in seeds:
            take = record(motion, args.frames, seed=seed)
            for name, cam in (*cases.items(), *presets.items()):
                s, m = run_case(take, cam, hand, glove, options)
                scores[name].merge(s)
                ms[name] += m
                if name in per_motion:
                    per_motion[name][motion].merge(s)
            print(f"{motion} seed {seed} done ({time.time() - t0:.0f} s)", file=sys.stderr)
    out: dict = {
        "machine": f"{platform.node()} {platform.processor() or platform.machine()}",
        "cpu_affinity": sorted(os.sched_getaffinity(0)),
        "frames_per_take": args.frames,
        "motions": motions,
        "seeds": seeds,
        "baseline": bool(args.baseline),
        "cases": {},
        "presets": {},
    }
    for name in cases:
        out["cases"][name] = scores[name].summary(hand)
        out["cases"][name]["extract_ms_median"] = round(float(np.nanmedian(ms[name])), 2)
        print(name, json.dumps(out["cases"][name]), file=sys.stderr)
    for name in presets:
        out["presets"][name] = {
            **scores[name].summary(hand),
            "extract_ms_median": round(float(np.nanmedian(ms[name])), 2),
            "per_motion": {m: per_motion[name][m].summary(hand) for m in motions},
            "settings": presets[name].to_json(),
        }
        print(name, json.dumps(out["presets"][name]), file=sys.stderr)
    if "uncompressed" in out["cases"]:
        base = out["cases"]["uncompressed"]["recall_visible"]
        worst = {
            k: round(base - v["recall_visible"], 4)
            for k, v in out["cases"].items()
            if k != "uncompressed" and v["recall_visible"] is not None
        }
        out["largest_recall_cost"] = max(worst.items(), key=lambda kv: kv[1]) if worst else None
        out["lowest_precision"] = min(
            ((k, v["precision"]) for k, v in out["cases"].items() if v["precision"] is not None),
            key=lambda kv: kv[1],
        )
    print(json.dumps(out))


if __name__ == "__main__":
    main()
