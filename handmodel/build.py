"""Generate a hand model and its glove: ``python -m handmodel.build [options]``.

Writes ``<out>/right_hand.urdf`` and ``<out>/glove.json`` (and prints the glove's
statistics as JSON); with ``--side left``, ``<out>/left_hand.urdf`` and
``<out>/glove_left.json`` (the left glove's own seed and ids from 1000, see
:mod:`handmodel.glove`). The committed files in ``models/`` were made with no options
but ``--side``.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from handmodel.errors import DotGloveError
from handmodel.glove import (
    LEFT_FIRST_ID,
    LEFT_GLOVE_SEED,
    default_glove_path,
    generate_glove,
    glove_stats,
    save_glove,
)
from handmodel.hand import DEFAULT_BREADTH_M, DEFAULT_LENGTH_M, HandDimensions, build_urdf
from handmodel.model import MODELS_DIR

log = logging.getLogger("handmodel.build")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m handmodel.build", description=__doc__)
    parser.add_argument(
        "--length-mm",
        type=float,
        default=DEFAULT_LENGTH_M * 1e3,
        help="hand length, wrist crease to middle fingertip (default 193.3)",
    )
    parser.add_argument(
        "--breadth-mm",
        type=float,
        default=DEFAULT_BREADTH_M * 1e3,
        help="hand breadth across the metacarpal heads (default 88.3)",
    )
    parser.add_argument("--dots", type=int, default=1000, help="number of glove dots")
    parser.add_argument("--dot-radius-mm", type=float, default=2.5)
    parser.add_argument(
        "--side", choices=("right", "left"), default="right", help="which hand (default right)"
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=None,
        help=f"seed of the dot pattern (default 0; left: {LEFT_GLOVE_SEED})",
    )
    parser.add_argument("--out", type=Path, default=MODELS_DIR, help="output folder")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    try:
        dims = HandDimensions(args.length_mm * 1e-3, args.breadth_mm * 1e-3)
        args.out.mkdir(parents=True, exist_ok=True)
        left = args.side == "left"
        seed = args.seed if args.seed is not None else (LEFT_GLOVE_SEED if left else 0)
        urdf = args.out / f"{args.side}_hand.urdf"
        urdf.write_text(build_urdf(dims, side=args.side), encoding="utf-8")
        glove = generate_glove(
            dims,
            args.dots,
            args.dot_radius_mm * 1e-3,
            seed,
            side=args.side,
            first_id=LEFT_FIRST_ID if left else 0,
        )
        path = save_glove(glove, args.out / default_glove_path(args.side).name)
    except (DotGloveError, OSError) as exc:
        log.error("error: %s", exc)
        return 2
    log.info("wrote %s and %s", urdf, path)
    sys.stdout.write(json.dumps(glove_stats(glove)) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
