"""Generate a hand model and its glove: ``python -m handmodel.build [options]``.

Writes ``<out>/right_hand.urdf`` and ``<out>/glove.json`` (and prints the glove's
statistics as JSON). The committed default in ``models/`` was made with no options.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from handmodel.errors import DotGloveError
from handmodel.glove import generate_glove, glove_stats, save_glove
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
    parser.add_argument("--seed", type=int, default=0, help="seed of the dot pattern")
    parser.add_argument("--out", type=Path, default=MODELS_DIR, help="output folder")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    try:
        dims = HandDimensions(args.length_mm * 1e-3, args.breadth_mm * 1e-3)
        args.out.mkdir(parents=True, exist_ok=True)
        urdf = args.out / "right_hand.urdf"
        urdf.write_text(build_urdf(dims), encoding="utf-8")
        glove = generate_glove(dims, args.dots, args.dot_radius_mm * 1e-3, args.seed)
        path = save_glove(glove, args.out / "glove.json")
    except (DotGloveError, OSError) as exc:
        log.error("error: %s", exc)
        return 2
    log.info("wrote %s and %s", urdf, path)
    sys.stdout.write(json.dumps(glove_stats(glove)) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
