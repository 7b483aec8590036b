"""The ``dotglove`` command line, and its one error policy.

* A failure of the user's input or environment — a missing or malformed file, a value out
  of range, a full disk, a permission, an output folder in use — is one line
  ``dotglove: error: …`` on stderr and exit status 2 (``-v`` or ``DOTGLOVE_DEBUG=1`` adds
  the traceback).
* Any other exception is a bug: ``dotglove: internal error: …``, a request to report it,
  the traceback, and exit status 70.
* SIGINT or SIGTERM at any stage — start-up, tracking, exports — exits with 130 after
  leaving the results valid (tracking stops after the frame in hand; an export being
  written is discarded, never left half-written).

Nothing heavy is imported at module level: an interrupt during start-up is handled too.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import signal
import sys
import traceback
from collections.abc import Callable
from contextlib import ExitStack
from pathlib import Path
from typing import Any, NoReturn

log = logging.getLogger("dotglove")

Command = Callable[[argparse.Namespace], int]
EXIT_USER_ERROR = 2
EXIT_BUG = 70
EXIT_INTERRUPTED = 130


def _user_error(message: str) -> Exception:
    from handmodel.errors import DotGloveError  # late: see the module docstring

    return DotGloveError(message)


class _UsageError(Exception):
    """A command line argparse refused (its message names the argument)."""


class _Parser(argparse.ArgumentParser):
    """argparse with the project's one-line error (no usage block)."""

    def error(self, message: str) -> NoReturn:
        raise _UsageError(f"{message} (see {self.prog} --help)")


def _number(kind: type, low: float, low_open: bool, what: str) -> Callable[[str], Any]:
    def parse(text: str) -> Any:
        try:
            v = kind(text)
        except ValueError:
            v = math.nan
        if not math.isfinite(v) or (v <= low if low_open else v < low):
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
        return v

    return parse


positive_int = _number(int, 0, True, "a positive integer")
count_int = _number(int, 0, False, "an integer >= 0")
positive_float = _number(float, 0.0, True, "a positive number")
nonneg_float = _number(float, 0.0, False, "a number >= 0")
seed_int = _number(int, 0, False, "a seed (an integer >= 0)")


#: What ``--hands`` accepts: one hand, right by default, or both (dotglove.twohands).
HANDS = ("right", "left", "both")


def add_hands_argument(p: argparse.ArgumentParser, what: str, hands=HANDS) -> None:
    """The ``--hands right|left|both`` option of ``track``, ``synth`` and ``demo``."""
    p.add_argument(
        "--hands",
        choices=hands,
        default="right",
        help=f"which hand {what}: the right (default), the left, wearing the left glove "
        f"(models/left_hand.urdf, models/glove_left.json){', or both' * (len(hands) > 2)}",
    )


def _out(doc: Any) -> None:
    sys.stdout.write((doc if isinstance(doc, str) else json.dumps(doc, indent=2)) + "\n")


def _cmd_model(args: argparse.Namespace) -> int:
    from handmodel import glove_stats, load_glove, load_hand

    hand = load_hand(args.urdf)
    glove = load_glove(args.glove)
    _out(
        {
            "dof": hand.nv,
            "nq": hand.nq,
            "joints": list(hand.joint_names),
            "hand_length_mm": round(hand.dims.length_m * 1e3, 1),
            "hand_breadth_mm": round(hand.dims.breadth_m * 1e3, 1),
            "glove": glove_stats(glove),
        }
    )
    return 0


def _pipeline_options(args: argparse.Namespace) -> Any:
    from dotglove.pipeline import PipelineOptions

    kw: dict[str, Any] = {}
    if getattr(args, "no_kalman", False):
        # Tracking-by-fitting labels from the Kalman prediction: without it, from scratch.
        kw["use_kalman"] = False
        kw["tracking"] = None
    if getattr(args, "no_tracking", False):
        kw["tracking"] = None
    delay_ms = getattr(args, "right_delay_ms", None)
    if getattr(args, "estimate_delay", False) or delay_ms:
        from dotglove.desync import DesyncOptions

        mode = "estimate" if getattr(args, "estimate_delay", False) else "fixed"
        kw["desync"] = DesyncOptions(mode=mode, right_delay_s=(delay_ms or 0.0) * 1e-3)
    options = PipelineOptions(**kw)
    if getattr(args, "dip_pip_prior", None) is not None:
        from dataclasses import replace

        sigma = math.radians(args.dip_pip_prior)
        options = replace(options, fit=replace(options.fit, dip_pip_sigma_rad=sigma))
    return options


def _cmd_track(args: argparse.Namespace) -> int:
    from capture import read_take
    from dotglove.offline import format_summary, track_take
    from dotglove.outputs import OutputLock, atomic_path

    if args.glove_left is not None and args.hands != "both":
        raise _user_error("--glove-left is the left glove of --hands both; one hand: --glove")
    if args.live:
        from dotglove.live import run_live

        if args.smooth:
            raise _user_error("--smooth needs the whole take: it cannot run with --live")
        return run_live(args, _pipeline_options(args))
    if args.take is None:
        raise _user_error("track needs a TAKE folder (or --live --camera ...)")
    if args.resume and args.overwrite:
        raise _user_error("--resume and --overwrite contradict each other; choose one")
    from handmodel import load_glove, load_hand, load_subject

    take = read_take(args.take)
    shown = take.shown_side
    if shown is not None and shown != args.hands:
        what = "both hands" if shown == "both" else f"a {shown} hand"
        raise _user_error(f"the take {args.take} shows {what} (its take.json): use --hands {shown}")
    if args.hands == "both":
        from dotglove.track_both import cli_track_both

        return cli_track_both(args, take, _pipeline_options(args))
    subject = glove = None
    if args.subject is not None:
        if args.glove is not None:
            raise _user_error("--subject brings its own glove: give --subject or --glove")
        if args.hands != "right":
            raise _user_error("--subject is for the right hand only, so far")
        subject = load_subject(args.subject)
        hand = subject.hand()
    else:
        glove = load_glove(args.glove, side=args.hands)
        # the hand the glove was made (or enrolled) for
        hand = load_hand(dims=glove.dims, side=args.hands)
    options = _pipeline_options(args)
    out = Path(args.out)
    with ExitStack() as stack:
        stack.enter_context(OutputLock(out))  # before anything is written there
        on_frame = None
        if args.overlay:
            from dotglove.present import OverlayWriter

            writer = stack.enter_context(
                OverlayWriter(out, hand, take.rig, args.overlay, take.fps, keep=args.resume)
            )

            def on_frame(result: Any, left: Any, _right: Any) -> None:
                writer.add(result, left)

        summary = track_take(
            take,
            out,
            options=options,
            resume=args.resume,
            overwrite=args.overwrite,
            progress=not args.quiet,
            hand=None if subject else hand,
            glove=glove,
            on_frame=on_frame,
            keypoints21=args.keypoints21,
            lock=False,
            up=args.up,
            subject=subject,
            subject_path=args.subject,
            smooth=args.smooth is not False,
        )
        doc = summary.to_json()
        with atomic_path(out / "summary.json") as tmp:
            tmp.write_text(json.dumps(doc, indent=2) + "\n")
    _out(format_summary(doc))
    if summary.interrupted:  # the finished frames are on disk: one line and 130, as always
        raise KeyboardInterrupt
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from dotglove.demo import format_summary, run_demo

    doc = run_demo(
        args.out, seed=args.seed, live=args.live, progress=not args.quiet, side=args.hands
    )
    _out(f"dotglove demo: {', '.join(doc['clips'])}")
    _out(format_summary(doc))
    return 0


def _cmd_view(args: argparse.Namespace) -> int:
    from dotglove.outputs import check_output_file
    from dotglove.present import view_result

    check_output_file(args.html, "--html")
    path, n, sides = view_result(
        args.result,
        args.html,
        take=args.take,
        rig=args.rig,
        hand=args.hand,
        color_mode=args.color_mode,
        stride=args.stride,
    )
    _out(f"wrote {path} ({n} frames{', both hands' * (len(sides) > 1)}); open it in a browser")
    return 0


def _stereo_pair(paths: list[str], frame: int) -> tuple[Any, Any, Any]:
    """(left, right, rig or None) from a take folder or two image files."""
    import cv2

    from capture import read_take

    if len(paths) == 1:
        take = read_take(paths[0])
        left, right = take.frame(frame)
        return left, right, take.rig
    if len(paths) == 2:
        imgs = [cv2.imread(p, cv2.IMREAD_COLOR) for p in paths]
        for p, img in zip(paths, imgs, strict=True):
            if img is None:
                raise _user_error(f"cannot read image {p!r}")
        return imgs[0], imgs[1], None
    raise _user_error(f"a stereo pair is a take folder or two images, got {paths}")


def _cmd_enroll(args: argparse.Namespace) -> int:
    from capture import load_rig
    from dotglove.enroll import enroll
    from dotglove.outputs import atomic_path, check_output_file
    from handmodel import glove_stats, load_hand, save_glove

    check_output_file(args.out, "--out")
    pl, pr, rig_p = _stereo_pair(args.palm, args.frame)
    bl, br, rig_b = _stereo_pair(args.back, args.frame)
    rig = load_rig(args.rig) if args.rig else (rig_p or rig_b)
    if rig is None:
        raise _user_error("enroll from image files needs --rig rig.yaml")
    glove, regs = enroll((pl, pr), (bl, br), rig, load_hand())
    with atomic_path(args.out) as tmp:
        save_glove(glove, tmp)
    path = Path(args.out)
    stats = glove_stats(glove)
    _out(
        f"enrolled {len(glove)} dots ({stats['palmar_dorsal'][0]} palm side, "
        f"{stats['palmar_dorsal'][1]} back side) on a hand {glove.dims.length_m * 1e3:.1f} mm "
        f"long; skin RMS {regs[0].rms_m * 1e3:.2f} / {regs[1].rms_m * 1e3:.2f} mm; wrote {path}"
    )
    return 0


def _cmd_eval(args: argparse.Namespace) -> int:
    from capture import load_truth
    from dotglove.offline import evaluate_result, format_summary
    from dotglove.outputs import atomic_path, check_output_file

    if args.json:
        check_output_file(args.json, "--json")
    truth_path = Path(args.truth)
    take = None
    if truth_path.is_dir():
        # A take folder: its images also give the funnel's detection stage.
        from capture import read_take
        from capture.take import LEFT_TRUTH_FILE

        take = read_take(truth_path)
        left = args.hand == "left" and take.shown_side == "both"
        truth_path = truth_path / (LEFT_TRUTH_FILE if left else "truth.npz")
    if not truth_path.is_file():
        raise _user_error(f"truth file {str(truth_path)!r} does not exist")
    scores = evaluate_result(args.result, load_truth(truth_path), take=take, side=args.hand)
    _out(format_summary(scores))
    if args.json:
        with atomic_path(args.json) as tmp:
            tmp.write_text(json.dumps(scores, indent=2) + "\n")
    else:
        _out(json.dumps(scores))
    return 0


def add_tracking_flags(p: argparse.ArgumentParser) -> None:
    """The flags that shape how a take is tracked, shared by ``track`` and ``batch``."""
    p.add_argument(
        "--up",
        choices=("camera", "y"),
        default="camera",
        help="world frame of the C3D and BVH exports: the left camera's (y down, default) "
        "or y up (x right, z toward the viewer)",
    )
    p.add_argument(
        "--glove",
        default=None,
        help="glove file (default: models/glove.json; models/glove_left.json for a left hand)",
    )
    p.add_argument(
        "--subject",
        default=None,
        help="subject file (dotglove subject): the wearer's calibrated hand and glove",
    )
    p.add_argument("--no-kalman", action="store_true", help="fit every frame on its own")
    p.add_argument(
        "--dip-pip-prior",
        type=positive_float,
        default=None,
        metavar="DEG",
        help="spread [deg] of the DIP = 2/3 PIP coupling (fingers with <= 2 distal dots; 20)",
    )
    p.add_argument(
        "--no-tracking",
        action="store_true",
        help="identify every frame from scratch (no tracking-by-fitting)",
    )
    p.add_argument(
        "--keypoints21",
        action="store_true",
        help="also write each pose as MediaPipe/OpenPose's 21 hand keypoints (keypoints21_m)",
    )
    p.add_argument(
        "--right-delay-ms",
        type=float,
        default=None,
        metavar="MS",
        help="unsynchronised cameras: compensate a right camera MS later than the left",
    )
    p.add_argument(
        "--estimate-delay",
        action="store_true",
        help="estimate the right camera's delay from the dots and compensate it "
        "(starting from --right-delay-ms)",
    )


def _add(sub: Any, name: str, func: Command, help_text: str) -> argparse.ArgumentParser:
    p = sub.add_parser(name, help=help_text, description=help_text)
    p.set_defaults(func=func)
    return p


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="dotglove",
        description="Full 3D hand pose from a stereo pair and a glove of coloured dots.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = _add(sub, "model", _cmd_model, "describe the hand model and the glove")
    p.add_argument("--urdf", default=None, help="hand URDF (default: models/right_hand.urdf)")
    p.add_argument("--glove", default=None, help="glove file (default: models/glove.json)")

    p = _add(
        sub, "demo", _cmd_demo, "render a short take, track it and show the result (the main job)"
    )
    p.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    p.add_argument("--seed", type=seed_int, default=0)
    p.add_argument("--live", action="store_true", help="also show it in the live viewer")
    add_hands_argument(p, "to render and track")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")

    p = _add(sub, "track", _cmd_track, "track a take (or a live stereo camera)")
    p.add_argument("take", nargs="?", help="take folder (PNG sequences, videos or SBS video)")
    p.add_argument("--out", default="out/track", help="output folder (default out/track)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run of the take")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier result in --out")
    add_tracking_flags(p)
    add_hands_argument(p, "the take shows")
    p.add_argument("--glove-left", help="with --hands both: the left glove file (--glove: right)")
    p.add_argument(
        "--overlay",
        choices=("video", "png"),
        default=None,
        help="also write the left images with dots, labels and skeleton",
    )
    p.add_argument(
        "--smooth",
        action=argparse.BooleanOptionalAction,
        help="smooth the finished track, fill short gaps (offline default for one hand; not live)",
    )
    p.add_argument("--live", action="store_true", help="track a live stereo camera")
    p.add_argument(
        "--camera",
        nargs="+",
        default=None,
        help="with --live: two device indices/paths, or one side-by-side device",
    )
    p.add_argument("--rig", default=None, help="with --live: the rig YAML of the camera")
    p.add_argument("--view", action="store_true", help="with --live: open the meshcat viewer")
    p.add_argument(
        "--stream",
        action="append",
        metavar="URL",
        help="with --live: send each frame to ws://HOST:PORT (also serves the browser page), "
        "osc://HOST:PORT or lsl; repeatable",
    )
    p.add_argument(
        "--camera-fps",
        type=float,
        default=None,
        metavar="FPS",
        help="with --live: release video-file devices at FPS (default their own rate; "
        "0: in step with the tracker, dropping none)",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")

    p = _add(
        sub,
        "enroll",
        _cmd_enroll,
        "build a glove file from a palm-side and a back-side stereo pair of the flat hand",
    )
    p.add_argument(
        "--palm",
        nargs="+",
        required=True,
        help="palm-side pair: a take folder, or LEFT RIGHT image files",
    )
    p.add_argument("--back", nargs="+", required=True, help="back-side pair, likewise")
    p.add_argument("--rig", default=None, help="rig YAML (default: the take's)")
    p.add_argument("--frame", type=count_int, default=0, help="frame of a take to use (0)")
    p.add_argument("--out", required=True, help="glove file to write (JSON)")

    p = _add(sub, "view", _cmd_view, "write a tracked result as a self-contained HTML replay")
    p.add_argument("result", help="poses.jsonl or the folder holding it")
    p.add_argument("--html", required=True, help="the HTML file to write")
    p.add_argument("--take", default=None, help="the take (for the rig, truth ghost, colours)")
    p.add_argument("--rig", default=None, help="rig YAML, to draw the cameras (without --take)")
    p.add_argument("--color-mode", choices=("hue", "correct", "outlier"), default="hue")
    p.add_argument("--stride", type=positive_int, default=1, help="keep every K-th frame")
    p.add_argument(
        "--hand", choices=HANDS[:2], help="show one hand of a two-hand result (default: both)"
    )

    from dotglove import batch, calibration, imports, pattern, replay, study, subject, synthesis

    synthesis.register(sub)
    calibration.register(sub)
    study.register(sub)
    pattern.register(sub)
    replay.register(sub)
    subject.register(sub)
    batch.register(sub)
    imports.register(sub)

    p = _add(sub, "eval", _cmd_eval, "score a result (poses.jsonl) against a take's truth")
    p.add_argument("result", help="poses.jsonl or the folder holding it")
    p.add_argument("truth", help="truth.npz or the take folder holding it")
    p.add_argument("--json", default=None, help="write the scores to this JSON file")
    p.add_argument("--hand", choices=HANDS[:2], help="the hand of a two-hand result to read")
    return parser


def _user_error_types() -> tuple[type[BaseException], ...]:
    """Exceptions that are the user's input or environment, not a bug."""
    types: list[type[BaseException]] = [OSError, MemoryError, _UsageError]
    for module, name in (
        ("handmodel.errors", "DotGloveError"),
        ("capture.errors", "CaptureError"),
        ("identify._errors", "IdentifyError"),
    ):
        mod = sys.modules.get(module)  # imported already if one of its errors was raised
        if mod is not None:
            types.append(getattr(mod, name))
    return tuple(types)


def _describe(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror + (f": {str(exc.filename)!r}" if exc.filename else "")
    return "out of memory" if isinstance(exc, MemoryError) else (str(exc) or repr(exc))


def _raise_interrupt(_signum: int, _frame: object) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    """Run one command; returns the exit status (see the module docstring)."""
    old_term = signal.signal(signal.SIGTERM, _raise_interrupt)
    debug = os.environ.get("DOTGLOVE_DEBUG", "").strip() not in ("", "0")
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        debug = debug or args.verbose
        logging.basicConfig(
            level=logging.DEBUG if args.verbose else logging.WARNING,
            format="%(levelname)s %(name)s: %(message)s",
        )
        if not getattr(args, "func", None):
            parser.print_help()
            return 0
        return int(args.func(args))
    except KeyboardInterrupt:
        sys.stderr.write("dotglove: interrupted\n")
        return EXIT_INTERRUPTED
    except Exception as exc:
        if isinstance(exc, _user_error_types()):
            sys.stderr.write(f"dotglove: error: {_describe(exc)}\n")
            if debug:
                traceback.print_exc(file=sys.stderr)
            return EXIT_USER_ERROR
        sys.stderr.write(
            f"dotglove: internal error: {type(exc).__name__}: {exc}\n"
            "This is a bug in dotglove; please report it (the dotglove issue tracker) with the "
            "command you ran and this traceback:\n"
        )
        traceback.print_exc(file=sys.stderr)
        return EXIT_BUG
    finally:
        signal.signal(signal.SIGTERM, old_term)


def console() -> NoReturn:
    """The console script: :func:`main`, then exit with its status.

    After an interrupt the process ends at once (``os._exit``, streams flushed): a signal
    that arrives again while the interpreter shuts down must not end it as killed.
    """
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    if code == EXIT_INTERRUPTED:
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    console()
