"""``dotglove subject``: the wearer's hand and the glove as worn, from a calibration take.

The take is the calibration sequence (README: "Your hand: the subject calibration"). Steps:

1. **Scale.** The glove's neighbour distances (what eq. (2) identifies dots by) grow with
   the hand, so a hand much larger or smaller than the glove's file is not identified at
   all. The printed glove is stretched onto hands of scales 0.82–1.18 (6 % steps, then
   1.5 % around the best) and four frames are identified from scratch and fitted with
   each; the scale whose fits explain most dots within 2 mm wins (the adjustment then
   finds the hand's own size and proportions).
2. **Labels.** The whole take is tracked with that hand and glove (the full pipeline:
   tracking-by-fitting and eq. (2)); each frame's labelled dots and fitted pose are kept.
3. **Bundle adjustment** (:func:`fitting.subject.calibrate_subject`): segment lengths,
   joint centres, how the glove sits, every dot's offset, over keyframes of the take.
4. **Again**: the take is tracked a second time with the calibrated hand and glove (its
   labels are better: the model now fits) and step 3 is repeated from the first result.

Nothing is written when the take does not determine the hand (a digit that did not move,
:class:`fitting.excitation.NotExcited`); the error names the digit.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from capture import Take
from dotglove.cli import positive_int
from dotglove.pipeline import Pipeline, PipelineOptions
from fitting.subject import FrameObservation, SubjectEstimate, SubjectOptions, calibrate_subject
from handmodel import (
    DIGITS,
    SEGMENTS,
    DotGloveError,
    Glove,
    HandDimensions,
    HandModel,
    Subject,
    load_glove,
    load_hand,
    save_subject,
    stretch_glove,
)
from handmodel.hand import DEFAULT_BREADTH_M, DEFAULT_LENGTH_M

log = logging.getLogger(__name__)

_COARSE_SCALES = tuple(np.round(np.arange(0.82, 1.1801, 0.06), 3))
_FINE_STEP = 0.015
_SCALE_FRAMES = 4
_INLIER_M = 0.002
_MAX_LABEL_RESIDUAL_M = 0.008  # labels this far from the first fit are dropped outright


class SubjectError(DotGloveError):
    """A calibration take that cannot be used (too short, no hand found)."""


@dataclass(frozen=True)
class CalibrationRun:
    """What :func:`calibrate_take` did.

    Attributes
    ----------
    subject : Subject
    estimate : SubjectEstimate
        The last pass's estimate.
    scale : float
        The starting scale the search chose.
    scale_scores : dict
        Dots explained within 2 mm per scale tried.
    passes : list of dict
        Per pass: frames with a pose, labelled dots, scale found.
    """

    subject: Subject
    estimate: SubjectEstimate
    scale: float
    scale_scores: dict[float, int] = field(default_factory=dict)
    passes: list[dict[str, Any]] = field(default_factory=list)


def scaled_hand(glove: Glove, scale: float) -> tuple[HandModel, Glove]:
    """The parametric hand at ``scale`` × the default size, wearing ``glove`` stretched on."""
    dims = HandDimensions(scale * DEFAULT_LENGTH_M, scale * DEFAULT_BREADTH_M)
    return load_hand(dims=dims), stretch_glove(glove, dims)


def estimate_scale(take: Take, glove: Glove, frames: Sequence[int] | None = None) -> tuple:
    """The hand's scale from a few frames identified from scratch (module docstring).

    Returns
    -------
    (scale, scores)
        The chosen scale and the dots explained within 2 mm for every scale tried.
    """
    if frames is None:
        n = min(take.n_frames, max(_SCALE_FRAMES, take.n_frames // 4))
        frames = np.unique(np.linspace(0, n - 1, _SCALE_FRAMES).astype(int))
    images = [take.frame(int(i)) for i in frames]
    scores: dict[float, int] = {}

    def score(s: float) -> int:
        s = round(float(s), 3)
        if s not in scores:
            hand, worn = scaled_hand(glove, s)
            pipe = Pipeline(take.rig, hand=hand, glove=worn, options=PipelineOptions(tracking=None))
            total = 0
            for k, (left, right) in enumerate(images):
                res = pipe.process(left, right, frame=k, time_s=k / take.fps)
                pipe.reset()
                if res.status == "ok" and res.fit is not None:
                    total += int(np.count_nonzero(res.fit.residuals_m <= _INLIER_M))
            scores[s] = total
        return scores[s]

    best = max(_COARSE_SCALES, key=score)
    fine = np.round(best + _FINE_STEP * np.arange(-2, 3), 3)
    best = max(fine, key=score)
    if scores[round(float(best), 3)] == 0:
        raise SubjectError(
            "no hand was found in the calibration take's first frames at any size "
            f"({min(_COARSE_SCALES):.2f}–{max(_COARSE_SCALES):.2f} × the default hand)"
        )
    return float(best), dict(sorted(scores.items()))


def label_take(
    take: Take,
    hand: HandModel,
    glove: Glove,
    *,
    progress: bool = False,
    desc: str = "subject",
) -> list[FrameObservation]:
    """Track the take with ``hand`` and ``glove``; each frame's labelled dots and pose."""
    pipe = Pipeline(take.rig, hand=hand, glove=glove, fps=take.fps)
    out = []
    for i in tqdm(range(take.n_frames), desc=desc, unit="frame", disable=not progress):
        left, right = take.frame(i)
        res = pipe.process(left, right, frame=i, time_s=i / take.fps)
        labelled = res.fit_id >= 0
        ids, xyz = res.fit_id[labelled], res.dots.xyz_cam_m[labelled]
        q = None
        if res.status == "ok" and res.fit is not None:
            q = res.fit.q
            keep = res.fit.residuals_m <= _MAX_LABEL_RESIDUAL_M
            ids, xyz = ids[keep], xyz[keep]
        out.append(FrameObservation(ids.astype(np.int64), xyz, q))
    return out


def calibrate_take(
    take: Take,
    glove: Glove | None = None,
    *,
    name: str | None = None,
    options: SubjectOptions | None = None,
    passes: int = 2,
    progress: bool = False,
) -> CalibrationRun:
    """Calibrate the wearer's hand and glove from a calibration take (module docstring).

    Raises
    ------
    fitting.excitation.NotExcited
        The take does not determine part of the hand (the message names the digit).
    SubjectError
        No hand found in the take.
    """
    if passes < 1:
        raise SubjectError(f"passes must be at least 1, got {passes}")
    if take.n_frames < 30:
        raise SubjectError(
            f"a calibration take needs the whole sequence (about 12 s); this one has "
            f"{take.n_frames} frames"
        )
    glove = glove or load_glove()
    scale, scores = estimate_scale(take, glove)
    log.info("subject: starting scale %.3f", scale)
    hand, worn = scaled_hand(glove, scale)
    estimate: SubjectEstimate | None = None
    info: list[dict[str, Any]] = []
    for k in range(passes):
        frames = label_take(take, hand, worn, progress=progress, desc=f"subject pass {k + 1}")
        posed = sum(f.q is not None for f in frames)
        estimate = calibrate_subject(hand, glove, frames, options)
        info.append(
            {
                "frames_posed": posed,
                "labels": int(sum(len(f.ids) for f in frames)),
                "scale": round(float(estimate.dims.length_m / DEFAULT_LENGTH_M), 5),
                "rms_mm": round(estimate.rms_mm, 4),
            }
        )
        hand = estimate.hand()
        worn = estimate.subject(glove).glove
    if estimate is None:
        raise SubjectError(f"a calibration needs at least one pass, got passes={passes}")
    subject = estimate.subject(glove, name if name is not None else take.source)
    report = {
        **subject.calibration["report"],
        "take": take.source,
        "scale_search": {f"{s:.3f}": v for s, v in scores.items()},
        "passes": info,
    }
    subject = Subject(subject.name, subject.dims, subject.limits, subject.glove, {"report": report})
    return CalibrationRun(subject, estimate, scale, scores, info)


def format_report(run: CalibrationRun) -> str:
    """A few lines for a person: the hand, its segments, the residuals, the ranges."""
    est = run.estimate
    rep = run.subject.calibration["report"]
    lengths, std = est.segment_lengths(), est.segment_std()
    lines = [
        f"hand        length {rep['hand_length_mm']:.1f} mm (wrist to middle fingertip; "
        f"scale {rep['scale']:.3f}), "
        f"{len(est.keyframes)} keyframes, {rep['markers_seen']} dots seen",
    ]
    for d in DIGITS:
        segs = [s for s in SEGMENTS if s.startswith(d + "_")]
        text = "  ".join(f"{lengths[s] * 1e3:.1f} ± {std[s] * 1e3:.1f}" for s in segs)
        lines.append(f"{d:<11} {text} mm")
    r = rep["residual_mm"]
    lines.append(
        f"residuals   rms {r['rms']:.2f} mm; per dot median {r['median_per_marker']:.2f}, "
        f"p95 {r['p95_per_marker']:.2f} mm"
    )
    wide = rep["widened_limits_deg"]
    ranges = ", ".join(f"{j} {a:.0f}..{b:.0f}°" for j, (a, b) in wide.items()) or "none"
    lines.append(f"ranges      widened: {ranges}")
    return "\n".join(lines)


def _cmd_subject(args: argparse.Namespace) -> int:
    from capture import read_take
    from dotglove.outputs import atomic_path, check_output_file

    check_output_file(args.out, "--out")
    if args.report:
        check_output_file(args.report, "--report")
    take = read_take(args.take)
    glove = load_glove(args.glove)
    options = SubjectOptions(keyframes=args.keyframes)
    run = calibrate_take(
        take, glove, name=args.name, options=options, passes=args.passes, progress=not args.quiet
    )
    with atomic_path(args.out) as tmp:
        save_subject(run.subject, tmp)
    path = Path(args.out)
    if args.report:
        with atomic_path(args.report) as tmp:
            Path(tmp).write_text(json.dumps(run.subject.calibration, indent=1) + "\n")
    sys.stdout.write(f"{format_report(run)}\nwrote {path}\n")
    return 0


def register(sub: Any) -> argparse.ArgumentParser:
    """Add the ``subject`` subcommand to the CLI's subparsers object."""
    text = "calibrate the wearer's hand and the glove as worn from a calibration take"
    p = sub.add_parser("subject", help=text, description=__doc__.split("\n\n")[0])
    p.add_argument("take", help="take folder of the calibration sequence")
    p.add_argument("--glove", default=None, help="the printed glove (default models/glove.json)")
    p.add_argument("--out", required=True, help="subject file to write (JSON)")
    p.add_argument("--name", default=None, help="the subject's name (default: the take's)")
    p.add_argument("--passes", type=positive_int, default=2, help="label-and-calibrate passes (2)")
    p.add_argument(
        "--keyframes", type=positive_int, default=60, help="frames in the adjustment (60)"
    )
    p.add_argument("--report", default=None, help="also write the calibration report (JSON)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_cmd_subject)
    return p
