"""End-to-end benchmark: rendered stereo takes → extraction → stereo → identification → fit.

Runs on one core (it pins itself to the lowest allowed CPU) unless a configuration says
otherwise. For each motion and each TEST seed (``benchmarks/seeds.py``: no setting was
tuned on them) it renders a take with ``synth`` (rendering and disk are not timed; the
frames are decoded before the timed loop, and scoring comes after it) and tracks it:

* ``640x480``: the full pipeline on the default rig, one core — the accuracy figures and
  ``fps``, ``ms_per_stage``, ``ms_per_frame_p99``;
* from scratch (eq. (2) + WTA alone, no tracking): ``eq2_wta`` and the from-scratch pose
  (``--no-scratch`` skips it);
* ``1280x720``: the same motions rendered by a 720p rig (``StereoRig.default((1280,
  720))``: the default's vertical field of view at 1.5× the focal length), one core:
  ``fps_1280x720``, ``ms_per_stage_1280x720``, ``ms_per_frame_p99_1280x720``;
* ``two_cores``: the default rig on two cores, frame n+1 read and extracted in a second
  thread while frame n is processed (:class:`dotglove.stages.Prefetch`): ``fps_two_cores``
  and its ``ms_per_stage_two_cores`` (stage 1's ``extract`` runs beside the others) and
  ``ms_per_frame_p99_two_cores``.

``cpu_time`` holds, per configuration, the process CPU time per frame (mean and p99,
all threads) beside the wall-clock figures, and the work done (``pixel_share``: image
pixels searched; ``identified_share``: dots scored by eq. (2); ``fit_iterations``):
figures that a loaded machine inflates less than wall time.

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

Last line: one JSON object with the speed keys above, ``cpu_time``, and,
overall and per motion, ``merged`` / ``tracking`` / ``eq2_wta`` label scores,
``funnel``, ``fingertips``, ``digits``, ``tip_mm_median``, ``tip_mm_p95``,
``tip_mm_p95_tracked``, ``joint_deg_median``, ``joint_deg_p95``, ``ok_share`` and the
from-scratch pose.

Usage: ``python benchmarks/pipeline_bench.py [--frames 60] [--motions a,b,...]
[--seeds 101,102,103] [--configs 640x480,1280x720,two_cores] [--no-scratch]``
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
from capture import StereoRig
from dotglove.evaluate import LabelCounts, frame_truth, pose_errors, true_dot_of_detections
from dotglove.pipeline import STAGES, Pipeline, PipelineOptions
from dotglove.stages import Prefetch
from handmodel import DIGITS, load_glove, load_hand
from identify.extract import ROI_PAD_PX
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
#: Timed configurations: the default rig on one core, a 720p rig (the default's field of
#: view, 1.5× the focal length) on one core, and the default rig on two cores with the
#: two-stage pipeline.
CONFIGS = ("640x480", "1280x720", "two_cores")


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


def track(take, hand, glove, options, two_stage: bool = False):
    """Track one take; return its results, per-frame wall times and (process CPU, this
    thread's CPU) times [ms].

    Nothing but the pipeline runs inside the timed loop (scoring comes after it, so that
    it cannot overlap a second thread's work). ``two_stage``: frame n+1 is extracted in
    a second thread while frame n is processed (:class:`dotglove.stages.Prefetch`).
    """
    pipeline = Pipeline(take.rig, hand=hand, glove=glove, options=options, fps=take.fps)
    frames = [take.frame(i) for i in range(take.n_frames)]  # decoded before timing
    results, wall, cpu, main = [], [], [], []
    with Prefetch(pipeline, frames.__getitem__, take.fps, take.n_frames, two_stage) as pre:
        for i in range(take.n_frames):
            t0, c0, m0 = time.perf_counter(), time.process_time(), time.thread_time()
            if two_stage:
                _, _, extracted = pre.get(i)
                res = pipeline.process_extracted(extracted, frame=i, time_s=i / take.fps)
            else:
                left, right = frames[i]
                res = pipeline.process(left, right, frame=i, time_s=i / take.fps)
            wall.append((time.perf_counter() - t0) * 1e3)
            cpu.append((time.process_time() - c0) * 1e3)
            main.append((time.thread_time() - m0) * 1e3)
            results.append(res)
    pipeline.close()
    return results, wall, (cpu, main)


def score(take, hand, glove, results, tally: Tally, keys: dict[str, str]) -> None:
    """Add one take's results to ``tally``; ``keys`` maps tally label keys to the
    FrameResult field scored under them (e.g. ``{"merged": "model_id"}``)."""
    tips = glove.fingertip_ids()
    truth = take.truth
    for i, res in enumerate(results):
        q = res.q if res.q is not None else np.full(hand.nq, np.nan)
        ft = frame_truth(truth, i)
        true_ids = true_dot_of_detections(res.dots.xyz_cam_m, ft)
        n_vis = int(np.count_nonzero(ft.visible))
        n_vis_tip = int(np.count_nonzero(ft.visible & np.isin(ft.dot_ids, tips)))
        for key, name in keys.items():
            labels = getattr(res, name)
            tally.labels[key].add(labels, true_ids, n_visible=n_vis)
            tally.tips[key].add(labels, true_ids, tips, n_visible=n_vis_tip)
        if "merged" not in keys:
            tally.q_scratch.append(q)
            continue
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


@dataclass
class Timing:
    """Times and work counts of one configuration over all its frames."""

    wall: list[float] = field(default_factory=list)
    cpu: list[float] = field(default_factory=list)
    main: list[float] = field(default_factory=list)
    stages: dict[str, list[float]] = field(default_factory=lambda: {s: [] for s in STAGES})
    pixels: list[float] = field(default_factory=list)
    identified: list[float] = field(default_factory=list)
    iterations: list[int] = field(default_factory=list)

    def add(self, results, wall, cpu, image_size) -> None:
        self.wall += wall
        self.cpu += cpu[0]
        self.main += cpu[1]
        area = image_size[0] * image_size[1]
        for res in results:
            for s in STAGES:
                if s in res.ms:
                    self.stages[s].append(res.ms[s])
            # pixels searched (both images, each box grown by the extraction's context)
            px = 0
            for box in res.rois:
                if box is None:
                    px += area
                else:
                    w = min(box[2] + ROI_PAD_PX, image_size[0]) - max(box[0] - ROI_PAD_PX, 0)
                    h = min(box[3] + ROI_PAD_PX, image_size[1]) - max(box[1] - ROI_PAD_PX, 0)
                    px += w * h
            self.pixels.append(px / (2 * area))
            if len(res.identified):
                self.identified.append(float(np.mean(res.identified)))
            if res.fit is not None:
                self.iterations.append(res.fit.iterations)

    def summary(self) -> dict:
        wall, cpu = np.array(self.wall), np.array(self.cpu)
        return {
            "fps": round(1e3 / float(np.mean(wall)), 1),
            "ms_per_frame_p99": round(float(np.percentile(wall, 99)), 2),
            "ms_per_stage": {s: round(float(np.median(v)), 2) for s, v in self.stages.items() if v},
            "cpu_ms_per_frame": round(float(np.mean(cpu)), 2),
            "cpu_ms_per_frame_p99": round(float(np.percentile(cpu, 99)), 2),
            # the main thread's share; the rest ran in other threads (stage 1, right image)
            "cpu_ms_per_frame_main_thread": round(float(np.mean(self.main)), 2),
            # a two-stage pipeline keeps up with its busier thread: the frame rate two
            # idle cores would give, GIL contention aside
            "cpu_bound_fps": round(
                1e3 / max(float(np.mean(self.main)), float(np.mean(cpu) - np.mean(self.main))), 1
            ),
            "work": {
                "pixel_share": round(float(np.mean(self.pixels)), 3),
                "identified_share": round(float(np.mean(self.identified)), 3)
                if self.identified
                else None,
                "fit_iterations": round(float(np.mean(self.iterations)), 2)
                if self.iterations
                else None,
            },
        }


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


def _cores(n: int) -> None:
    """Run on ``n`` cores of those allowed (the lowest-numbered)."""
    if hasattr(os, "sched_setaffinity"):
        allowed = sorted(_ALLOWED)
        os.sched_setaffinity(0, set(allowed[:n]))


_ALLOWED = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else {0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--motions", default=",".join(MOTIONS))
    ap.add_argument("--seeds", default=",".join(str(s) for s in TEST_SEEDS))
    ap.add_argument(
        "--configs",
        default=",".join(CONFIGS),
        help="which timings to take (comma-separated): " + ", ".join(CONFIGS),
    )
    ap.add_argument(
        "--no-scratch",
        action="store_true",
        help="skip the from-scratch runs (eq2_wta, from_scratch_pose): for quick runs",
    )
    args = ap.parse_args()
    configs = args.configs.split(",")
    unknown = set(configs) - set(CONFIGS)
    if unknown or "640x480" not in configs:
        ap.error(f"--configs must include 640x480 and be among {', '.join(CONFIGS)}")
    _cores(1)  # one core, unless stated
    seeds = [int(s) for s in args.seeds.split(",")]
    motions = args.motions.split(",")
    hand, glove = load_hand(), load_glove()
    full, scratch = PipelineOptions(), PipelineOptions(tracking=None)
    rig_hd = StereoRig.default((1280, 720))
    overall = Tally()
    timing = {c: Timing() for c in configs}
    per_motion = {}
    warm = record(motions[0], 3, seed=seeds[0] + 1000)
    track(warm, hand, glove, full)  # compile kernels outside the timing
    for motion in motions:
        t = Tally()
        for seed in seeds:
            take = record(motion, args.frames, seed=seed)
            results, wall, cpu = track(take, hand, glove, full)
            timing["640x480"].add(results, wall, cpu, take.rig.image_size)
            score(take, hand, glove, results, t, {"tracking": "track_id", "merged": "model_id"})
            if not args.no_scratch:
                results = track(take, hand, glove, scratch)[0]
                score(take, hand, glove, results, t, {"eq2_wta": "scratch_id"})
            if "two_cores" in configs:
                _cores(2)
                results, wall, cpu = track(take, hand, glove, full, two_stage=True)
                _cores(1)
                timing["two_cores"].add(results, wall, cpu, take.rig.image_size)
            del take
            if "1280x720" in configs:
                hd = record(motion, args.frames, seed=seed, rig=rig_hd)
                results, wall, cpu = track(hd, hand, glove, full)
                timing["1280x720"].add(results, wall, cpu, hd.rig.image_size)
                del hd
        if args.no_scratch:
            t.q_scratch = [np.full(hand.nq, np.nan)] * len(t.q)
        per_motion[motion] = summary(t, hand)
        overall.merge(t)
        print(motion, json.dumps(per_motion[motion]), file=sys.stderr)
    vga = timing["640x480"].summary()
    out: dict = {
        "machine": f"{platform.node()} {platform.processor() or platform.machine()}",
        "cpu_affinity": sorted(os.sched_getaffinity(0)),
        "load_average": [round(x, 2) for x in os.getloadavg()],
        "frames_per_take": args.frames,
        "seeds": seeds,
        "motions": motions,
        "fps": vga["fps"],
        "ms_per_frame_p99": vga["ms_per_frame_p99"],
        "ms_per_stage": vga["ms_per_stage"],
    }
    for c in configs[1:] if configs[0] == "640x480" else [x for x in configs if x != "640x480"]:
        got = timing[c].summary()
        out[f"fps_{c}"] = got["fps"]
        out[f"ms_per_frame_p99_{c}"] = got["ms_per_frame_p99"]
        out[f"ms_per_stage_{c}"] = got["ms_per_stage"]
    out["cpu_time"] = {
        c: {k: v for k, v in timing[c].summary().items() if k != "ms_per_stage"} for c in configs
    }
    out["overall"] = summary(overall, hand)
    out.update(per_motion)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
