"""The ``dotglove`` command line."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Callable

from handmodel.errors import DotGloveError

log = logging.getLogger("dotglove")

Command = Callable[[argparse.Namespace], int]


def _cmd_model(args: argparse.Namespace) -> int:
    from handmodel import glove_stats, load_glove, load_hand

    hand = load_hand(args.urdf)
    glove = load_glove(args.glove)
    summary = {
        "dof": hand.nv,
        "nq": hand.nq,
        "joints": list(hand.joint_names),
        "hand_length_mm": round(hand.dims.length_m * 1e3, 1),
        "hand_breadth_mm": round(hand.dims.breadth_m * 1e3, 1),
        "glove": glove_stats(glove),
    }
    sys.stdout.write(json.dumps(summary, indent=2) + "\n")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dotglove",
        description="Full 3D hand pose from a stereo pair and a glove of coloured dots.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    p = sub.add_parser("model", help="describe the hand model and the glove")
    p.add_argument("--urdf", default=None, help="hand URDF (default: models/right_hand.urdf)")
    p.add_argument("--glove", default=None, help="glove file (default: models/glove.json)")
    p.set_defaults(func=_cmd_model)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
    )
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args))
    except DotGloveError as exc:
        sys.stderr.write(f"dotglove: error: {exc}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("dotglove: interrupted\n")
        return 130


if __name__ == "__main__":
    sys.exit(main())
