"""``dotglove calibrate`` and ``dotglove rig check``: the commands over :mod:`capture`.

``calibrate`` calibrates a stereo pair from chessboard pairs and writes the rig YAML (and
a report); ``rig check`` measures a take's epipolar health. Registered in the CLI by
:func:`register`; the error policy is the CLI's (:mod:`dotglove.cli`).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from dotglove.cli import positive_float, positive_int
from handmodel.errors import DotGloveError


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from capture import (
        BoardSpec,
        CalibrationOptions,
        calibrate_stereo,
        iter_pairs,
        save_rig,
        write_report,
    )

    board = BoardSpec.parse(args.board, args.square_mm)
    options = CalibrationOptions(
        min_pairs=args.min_pairs,
        max_rms_px=args.max_rms,
        force=args.force,
        fix_k3=args.fix_k3,
        refine=args.refine,
    )
    from dotglove.outputs import atomic_path, check_output_file

    out = check_output_file(args.out, "--out")
    if args.report and Path(args.report).is_file():
        raise DotGloveError(f"--report {args.report!r} is a file; give a folder")
    calib = calibrate_stereo(iter_pairs(args.pairs, args.stride), board, options)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out) as tmp:
        save_rig(calib.rig, tmp)
    lines = [calib.report.summary(), f"wrote rig {out}"]
    if args.report:
        written = write_report(calib, board, args.report)
        lines.append("wrote report " + ", ".join(str(p) for p in written))
    sys.stdout.write("\n".join(lines) + "\n")
    return 0


def _dots_of_image(image_bgr: Any) -> tuple[Any, Any]:
    """The paper's extraction (§2) as ``rig check``'s dot detector."""
    from identify import extract_dots

    dots = extract_dots(image_bgr)
    return dots.uv_px, dots.hue_deg


def _cmd_rig_check(args: argparse.Namespace) -> int:
    from dataclasses import asdict

    from capture import check_rig, read_take

    take = read_take(args.take)
    result = check_rig(take, _dots_of_image, max_frames=args.frames)
    delay = None
    if args.delay:
        from capture.rigcheck import estimate_right_delay

        delay = estimate_right_delay(take, _dots_of_image, max_triples=args.frames)

    def finite(d: dict[str, Any]) -> dict[str, Any]:
        return {
            k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()
        }

    if args.json:
        doc = finite(asdict(result))
        if delay is not None:
            doc["delay"] = finite(asdict(delay))
        sys.stdout.write(json.dumps(doc, allow_nan=False) + "\n")
    else:
        lines = [result.summary()] + ([delay.summary()] if delay is not None else [])
        sys.stdout.write("\n".join(lines) + "\n")
    return 0 if result.ok else 1


def register(sub: Any) -> None:
    """The ``calibrate`` and ``rig check`` subcommands (:mod:`capture`)."""
    text = "stereo calibration from chessboard pairs; writes the rig YAML of the take format"
    p = sub.add_parser("calibrate", help=text, description=text)
    p.add_argument(
        "pairs",
        nargs="+",
        metavar="PAIRS",
        help="a folder with left/ and right/ images (or left.mp4 and right.mp4, or "
        "stereo.mp4), a side-by-side video, or two quoted globs: 'left/*.png' 'right/*.png'",
    )
    p.add_argument("--board", required=True, help="inner corners COLSxROWS, e.g. 9x6")
    p.add_argument("--square-mm", type=positive_float, required=True, help="side of a square [mm]")
    p.add_argument("--out", required=True, help="rig YAML to write")
    p.add_argument("--min-pairs", type=positive_int, default=10, help="fewest usable pairs (10)")
    p.add_argument(
        "--max-rms", type=positive_float, default=1.0, help="largest RMS error [px] (1.0)"
    )
    p.add_argument("--force", action="store_true", help="write even above --max-rms")
    p.add_argument("--stride", type=positive_int, default=1, help="use every K-th video frame (1)")
    p.add_argument("--report", metavar="DIR", help="write report.json and PNG pictures here")
    p.add_argument("--fix-k3", action="store_true", help="hold the k3 distortion at zero")
    p.add_argument("--refine", action="store_true", help="refine intrinsics in the stereo step")
    p.set_defaults(func=_cmd_calibrate)

    text = "inspect a take's calibration"
    rig = sub.add_parser("rig", help=text, description=text)
    rig_sub = rig.add_subparsers(dest="rig_command", metavar="ACTION", required=True)
    text = (
        "epipolar error of the take's own dots under its rig (median px); exit 1 when the "
        "rig is bad or the check inconclusive"
    )
    c = rig_sub.add_parser("check", help=text, description=text)
    c.add_argument("take", metavar="TAKE", help="take folder")
    c.add_argument("--frames", type=positive_int, default=10, help="frames to examine (10)")
    c.add_argument("--json", action="store_true", help="print the result as JSON")
    c.add_argument(
        "--delay",
        action="store_true",
        help="also estimate how much later the right camera exposes (unsynchronised "
        "cameras); --frames frame triples",
    )
    c.set_defaults(func=_cmd_rig_check)


__all__ = ["register"]
