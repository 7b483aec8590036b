"""Subject calibration benchmark: other hands, calibrated from one take, then tracked.

For each rendered hand (lengths 165–215 mm, breadth in the default's proportion ±5 %,
per-digit length factors drawn in 0.92–1.08, the default glove stretched onto it and
sitting shifted as worn: sleeve slides of 1.5 mm, rolls of 4°, palm shifts of 1.5 mm,
spreads): render the calibration sequence, run ``dotglove subject``'s calibration on its
images (:func:`dotglove.subject.calibrate_take`: nothing of the truth is used), then render
``grasp_sequence``, ``fist`` and ``random`` takes of the same hand and track each three
ways: with the subject, without it (the committed hand and glove), and with the truth's
own hand and worn glove (the best a calibration could give: what is left is tracking).

Figures (per hand and overall): fingertip error median and p95 [mm] over every digit of
every frame with a pose (tips of the tracked hand against the true hand's at the true
pose), the largest segment-length error [mm], the median error of the dots' positions on
their links [mm] (against the worn glove's rest positions), and the same fingertip figures
without a subject and with the truth's hand. The last line holds the issue's keys
(:data:`FIELDS`); the other figures, per motion, and each hand's calibration report (what
``dotglove subject`` prints) go to stderr.

Seeds: hands and takes from ``benchmarks/seeds.py`` — ``--seeds test`` (default) for
reported figures, ``--seeds tuning`` for choosing settings. Runs on one core (pins
itself to CPU 0; BLAS single-threaded).

Usage: ``python benchmarks/subject_bench.py [--seeds test|tuning] [--frames 120]
[--hands 6 | --lengths 165,215] [--motions grasp_sequence,fist,random]``
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: one core, no BLAS threads

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from seeds import TEST_SEEDS, TUNING_SEEDS

from capture import read_take
from dotglove.pipeline import Pipeline
from dotglove.subject import calibrate_take, format_report
from handmodel import (
    DIGITS,
    SEGMENTS,
    HandDimensions,
    HandShape,
    Worn,
    WornShift,
    load_glove,
    load_hand,
    stretch_glove,
)
from handmodel.hand import DEFAULT_BREADTH_M
from synth import RenderOptions, record_to
from synth.motions import CALIBRATION_SECONDS

LENGTHS_MM = (165.0, 175.0, 185.0, 195.0, 205.0, 215.0)
MOTIONS = ("grasp_sequence", "fist", "random")
#: The keys of the last line's ``hands.<name>`` and ``overall`` objects (the issue's);
#: the other figures (dots on their links, the truth's hand, per motion) go to stderr.
FIELDS = (
    "tip_mm_median",
    "tip_mm_p95",
    "segment_mm_max_error",
    "uncalibrated_tip_mm_median",
)


def make_hands(
    seeds: tuple[int, ...], n: int, lengths_mm: tuple[float, ...] | None = None
) -> list[dict]:
    """The benchmark's hands: one per length, seeds taken in turn (the first ``n``, or
    those of ``lengths_mm``: each hand is the same whichever others are chosen)."""
    out = []
    for k, length_mm in enumerate(LENGTHS_MM):
        if (k >= n) if lengths_mm is None else (length_mm not in lengths_mm):
            continue
        seed = seeds[k % len(seeds)]
        rng = np.random.default_rng([seed, k])
        factors = rng.uniform(0.92, 1.08, len(DIGITS))
        length = length_mm * 1e-3
        breadth = length * DEFAULT_BREADTH_M / 0.1933 * rng.uniform(0.95, 1.05)
        shape = HandShape.from_digit_scale(dict(zip(DIGITS, factors, strict=True)))
        dims = HandDimensions(length, breadth, shape)
        worn = Worn.random(WornShift(), rng)
        out.append(
            {
                "name": f"h{int(length_mm)}_s{seed}",
                "seed": seed,
                "dims": dims,
                "worn": worn,
                "factors": [round(float(f), 4) for f in factors],
            }
        )
    return out


def tip_errors(pipe: Pipeline, take, true_tips: np.ndarray) -> tuple[np.ndarray, int]:
    """(frames × 5) fingertip errors [mm] of the frames with a pose, and the ok count."""
    errs, ok = [], 0
    for i in range(take.n_frames):
        left, right = take.frame(i)
        res = pipe.process(left, right, frame=i, time_s=i / take.fps)
        ok += res.status == "ok"
        if res.tips_m is not None:
            errs.append(np.linalg.norm(res.tips_m - true_tips[i], axis=1) * 1e3)
    return (np.concatenate(errs) if errs else np.zeros(0)), ok


def stats(x: np.ndarray) -> tuple[float | None, float | None]:
    if x.size == 0:
        return None, None
    return round(float(np.median(x)), 3), round(float(np.percentile(x, 95)), 3)


def run_hand(h: dict, frames: int, motions: tuple[str, ...], work: Path) -> tuple[dict, dict]:
    dims, seed = h["dims"], h["seed"]
    hand = load_hand(dims=dims)
    glove = stretch_glove(load_glove(), dims, h["worn"])
    options = RenderOptions(seed=seed)
    n_cal = round(CALIBRATION_SECONDS * 30.0)
    cal = read_take(
        record_to(
            work / "calibration",
            "calibration",
            n_cal,
            seed=seed,
            hand=hand,
            glove=glove,
            options=options,
            progress=False,
        )
    )
    t0 = time.perf_counter()
    run = calibrate_take(cal)
    calib_s = time.perf_counter() - t0
    true_len = hand.segment_lengths()
    est_len = run.estimate.segment_lengths()
    seg_err = {k: (est_len[k] - true_len[k]) * 1e3 for k in SEGMENTS}
    rows = run.estimate.markers.rows(glove.ids)
    dot_err = np.linalg.norm(run.estimate.markers.offset_m[rows] - glove.p_link_m, axis=1) * 1e3
    errs = {"subject": [], "uncalibrated": [], "oracle": []}
    per_motion = {}
    for m_i, motion in enumerate(motions):
        take = read_take(
            record_to(
                work / motion,
                motion,
                frames,
                seed=seed + 1000 * (m_i + 1),
                hand=hand,
                glove=glove,
                options=options,
                progress=False,
            )
        )
        true_tips = np.array([hand.tip_positions(q) for q in take.truth.q])
        pipes = {
            "subject": Pipeline(take.rig, subject=run.subject, fps=take.fps),
            "uncalibrated": Pipeline(take.rig, fps=take.fps),
            "oracle": Pipeline(take.rig, hand=hand, glove=glove, fps=take.fps),
        }
        per_motion[motion] = {}
        for key, pipe in pipes.items():
            e, ok = tip_errors(pipe, take, true_tips)
            errs[key].append(e)
            med, p95 = stats(e)
            per_motion[motion][key] = {"median": med, "p95": p95, "ok": ok}
    e = {k: np.concatenate(v) for k, v in errs.items()}
    med, p95 = stats(e["subject"])
    row = {
        "tip_mm_median": med,
        "tip_mm_p95": p95,
        "segment_mm_max_error": round(max(abs(v) for v in seg_err.values()), 3),
        "uncalibrated_tip_mm_median": stats(e["uncalibrated"])[0],
    }
    detail = {
        "dot_link_mm_median": round(float(np.median(dot_err)), 3),
        "oracle_tip_mm_p95": stats(e["oracle"])[1],
        "length_mm": round(dims.length_m * 1e3, 1),
        "breadth_mm": round(dims.breadth_m * 1e3, 1),
        "digit_factors": h["factors"],
        "estimated_length_mm": round(run.estimate.dims.length_m * 1e3, 2),
        "segment_error_mm": {k: round(v, 3) for k, v in seg_err.items()},
        "segment_std_mm": {k: round(v * 1e3, 3) for k, v in run.estimate.segment_std().items()},
        "dot_link_mm_p95": round(float(np.percentile(dot_err, 95)), 3),
        "calibration_s": round(calib_s, 1),
        "passes": run.passes,
        "per_motion": per_motion,
        "uncalibrated_tip_mm_p95": stats(e["uncalibrated"])[1],
        "oracle_tip_mm_median": stats(e["oracle"])[0],
        "report": format_report(run),
    }
    return row, {
        "errors": e,
        "segments": np.array(list(seg_err.values())),
        "dots": dot_err,
        **detail,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", choices=("test", "tuning"), default="test")
    ap.add_argument("--frames", type=int, default=120, help="frames per tracked motion (120)")
    ap.add_argument("--hands", type=int, default=len(LENGTHS_MM), help="first N hands (6)")
    ap.add_argument(
        "--lengths", default=None, help="only the hands of these lengths [mm], e.g. 165,215"
    )
    ap.add_argument("--motions", default=",".join(MOTIONS))
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity") and len(os.sched_getaffinity(0)) > 1:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core, unless taskset chose
    seeds = TEST_SEEDS if args.seeds == "test" else TUNING_SEEDS
    motions = tuple(args.motions.split(","))
    rows, details = {}, {}
    lengths = None if args.lengths is None else tuple(float(x) for x in args.lengths.split(","))
    for h in make_hands(seeds, args.hands, lengths):
        with tempfile.TemporaryDirectory(prefix="subject_bench_") as tmp:
            row, detail = run_hand(h, args.frames, motions, Path(tmp))
        rows[h["name"]] = {k: row[k] for k in FIELDS}
        details[h["name"]] = detail
        shown = {
            k: v for k, v in detail.items() if k not in ("errors", "segments", "dots", "report")
        }
        print(h["name"], json.dumps({**row, **shown}), file=sys.stderr, flush=True)
        print(detail["report"], file=sys.stderr, flush=True)
    e = {
        k: np.concatenate([d["errors"][k] for d in details.values()])
        for k in details[next(iter(details))]["errors"]
    }
    med, p95 = stats(e["subject"])
    overall = {
        "tip_mm_median": med,
        "tip_mm_p95": p95,
        "segment_mm_max_error": round(
            float(max(np.abs(d["segments"]).max() for d in details.values())), 3
        ),
        "uncalibrated_tip_mm_median": stats(e["uncalibrated"])[0],
    }
    extra = {
        "dot_link_mm_median": round(
            float(np.median(np.concatenate([d["dots"] for d in details.values()]))), 3
        ),
        "dot_link_mm_max_hand_median": max(d["dot_link_mm_median"] for d in details.values()),
        "uncalibrated_tip_mm_p95": stats(e["uncalibrated"])[1],
        "oracle_tip_mm_median": stats(e["oracle"])[0],
        "oracle_tip_mm_p95": stats(e["oracle"])[1],
        "frames": args.frames,
        "seeds": args.seeds,
        "hands": len(rows),
    }
    print("overall", json.dumps(extra), file=sys.stderr, flush=True)
    print(json.dumps({"hands": rows, "overall": {k: overall[k] for k in FIELDS}}))


if __name__ == "__main__":
    main()
