"""The ``dotglove`` command line.

Every user error ends as one line ``dotglove: error: …`` and exit status 2; an interrupted
run exits with 130 after leaving its results valid.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Callable
from contextlib import ExitStack
from pathlib import Path
from typing import Any

from handmodel.errors import DotGloveError

log = logging.getLogger("dotglove")

Command = Callable[[argparse.Namespace], int]
EXIT_USER_ERROR = 2
EXIT_INTERRUPTED = 130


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


def _render_options(args: argparse.Namespace) -> Any:
    from synth import RenderOptions
    from synth.render import SKIN_TONES

    kw: dict[str, Any] = {"seed": args.seed}
    if args.background:
        kw["background"] = args.background
    if args.noise is not None:
        kw["noise_sigma_dn"] = args.noise
    camera = _camera_model(args)
    if camera is not None:
        kw["camera"] = camera
    if args.skin_tone is not None and not args.bare_hand:
        raise DotGloveError("--skin-tone needs --bare-hand (the glove is white)")
    if args.bare_hand:
        kw["bare_hand"] = True
        kw["skin_rgb"] = SKIN_TONES[args.skin_tone or "medium"]
    return RenderOptions(**kw)


def _camera_model(args: argparse.Namespace) -> Any:
    """The synth camera of ``--camera PRESET`` and its overrides (None without one)."""
    from synth import CameraModel, camera_preset

    over: dict[str, Any] = {"seed": args.seed}
    if args.camera_quality is not None:
        over["quality"] = args.camera_quality
    if args.camera_codec is not None:
        over["codec"] = args.camera_codec
    if args.camera_chroma is not None:
        over["chroma"] = args.camera_chroma
    if args.camera_wb is not None:
        over["wb_gains_rgb"] = tuple(args.camera_wb)
    if args.camera is None:
        if len(over) == 1:
            return None
        return CameraModel(**over)
    return camera_preset(args.camera, **over)


def _cmd_synth(args: argparse.Namespace) -> int:
    from synth import record_to

    path = record_to(
        args.out,
        args.motion,
        args.frames,
        seed=args.seed,
        fps=args.fps,
        options=_render_options(args),
        layout=args.layout,
        progress=not args.quiet,
        right_delay_s=args.right_delay_ms * 1e-3,
    )
    _out(f"wrote take {path} ({args.frames} frames of {args.motion!r})")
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
    if getattr(args, "dip_pip_prior", None) is not None:
        import math

        from fitting import FitOptions

        kw["fit"] = FitOptions(dip_pip_sigma_rad=math.radians(args.dip_pip_prior))
    return PipelineOptions(**kw)


def _cmd_track(args: argparse.Namespace) -> int:
    from capture import read_take
    from dotglove.offline import format_summary, track_take

    if args.live:
        from dotglove.live import run_live

        return run_live(args, _pipeline_options(args))
    if args.take is None:
        raise DotGloveError("track needs a TAKE folder (or --live --camera ...)")
    from handmodel import load_glove, load_hand

    take = read_take(args.take)
    hand = load_hand()
    with ExitStack() as stack:
        on_frame = None
        if args.overlay:
            from dotglove.present import OverlayWriter

            writer = stack.enter_context(
                OverlayWriter(args.out, hand, take.rig, args.overlay, take.fps)
            )

            def on_frame(result: Any, left: Any, _right: Any) -> None:
                writer.add(result, left)

        summary = track_take(
            take,
            args.out,
            options=_pipeline_options(args),
            resume=args.resume,
            progress=not args.quiet,
            hand=hand,
            glove=load_glove(args.glove),
            on_frame=on_frame,
            keypoints21=args.keypoints21,
        )
    doc = summary.to_json()
    _out(format_summary(doc))
    (Path(args.out) / "summary.json").write_text(json.dumps(doc, indent=2) + "\n")
    return EXIT_INTERRUPTED if summary.interrupted else 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from dotglove.demo import format_summary, run_demo

    doc = run_demo(args.out, seed=args.seed, live=args.live, progress=not args.quiet)
    _out(f"dotglove demo: {', '.join(doc['clips'])}")
    _out(format_summary(doc))
    return 0


def _cmd_view(args: argparse.Namespace) -> int:
    from capture import load_rig, read_take
    from dotglove.evaluate import frame_truth
    from dotglove.formats import read_poses
    from dotglove.present import views_of_records, write_html
    from handmodel import load_glove, load_hand

    result = Path(args.result)
    poses = result / "poses.jsonl" if result.is_dir() else result
    header, records = read_poses(poses)
    hand, glove = load_hand(), load_glove()
    rig, truths, q_truth = None, None, None
    if args.take:
        take = read_take(args.take)
        rig = take.rig
        if take.truth is not None:
            t = take.truth
            truths = [frame_truth(t, f) for f in range(t.n_frames)]
            q_truth = t.q
    elif args.rig:
        rig = load_rig(args.rig)
    if args.color_mode == "correct" and truths is None:
        raise DotGloveError("--color-mode correct needs --take with a truth.npz")
    views = views_of_records(records, glove, truths, q_truth, stride=args.stride)
    if not views:
        raise DotGloveError(f"{poses} has no frame with a pose to show")
    fps = float(header.get("fps") or 30.0) / args.stride
    path = write_html(args.html, hand, glove, views, rig, fps, color_mode=args.color_mode)
    _out(f"wrote {path} ({len(views)} frames); open it in a browser")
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
                raise DotGloveError(f"cannot read image {p!r}")
        return imgs[0], imgs[1], None
    raise DotGloveError(f"a stereo pair is a take folder or two images, got {paths}")


def _cmd_enroll(args: argparse.Namespace) -> int:
    from capture import load_rig
    from dotglove.enroll import enroll
    from handmodel import glove_stats, load_hand, save_glove

    pl, pr, rig_p = _stereo_pair(args.palm, args.frame)
    bl, br, rig_b = _stereo_pair(args.back, args.frame)
    rig = load_rig(args.rig) if args.rig else (rig_p or rig_b)
    if rig is None:
        raise DotGloveError("enroll from image files needs --rig rig.yaml")
    glove, regs = enroll((pl, pr), (bl, br), rig, load_hand())
    path = save_glove(glove, args.out)
    stats = glove_stats(glove)
    _out(
        f"enrolled {len(glove)} dots ({stats['palmar_dorsal'][0]} palm side, "
        f"{stats['palmar_dorsal'][1]} back side); skin RMS "
        f"{regs[0].rms_m * 1e3:.2f} / {regs[1].rms_m * 1e3:.2f} mm; wrote {path}"
    )
    return 0


def _cmd_eval(args: argparse.Namespace) -> int:
    from capture import load_truth
    from dotglove.offline import evaluate_result, format_summary

    truth_path = Path(args.truth)
    take = None
    if truth_path.is_dir():
        # A take folder: its images also give the funnel's detection stage.
        from capture import read_take

        take = read_take(truth_path)
        truth_path = truth_path / "truth.npz"
    scores = evaluate_result(args.result, load_truth(truth_path), take=take)
    _out(format_summary(scores))
    if args.json:
        Path(args.json).write_text(json.dumps(scores, indent=2) + "\n")
    else:
        _out(json.dumps(scores))
    return 0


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
    calib = calibrate_stereo(iter_pairs(args.pairs, args.stride), board, options)
    out = Path(args.out)
    if out.parent and not out.parent.exists():
        out.parent.mkdir(parents=True)
    save_rig(calib.rig, out)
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
    if args.json:
        doc = asdict(result)
        if delay is not None:
            doc["delay"] = {k: (None if v != v else v) for k, v in asdict(delay).items()}
        sys.stdout.write(json.dumps(doc) + "\n")
    else:
        lines = [result.summary()] + ([delay.summary()] if delay is not None else [])
        sys.stdout.write("\n".join(lines) + "\n")
    return 0 if result.ok else 1


def _register_calibration(sub: Any) -> None:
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
    p.add_argument("--square-mm", type=float, required=True, help="side of a square [mm]")
    p.add_argument("--out", required=True, help="rig YAML to write")
    p.add_argument("--min-pairs", type=int, default=10, help="fewest usable pairs (10)")
    p.add_argument("--max-rms", type=float, default=1.0, help="largest RMS error [px] (1.0)")
    p.add_argument("--force", action="store_true", help="write even above --max-rms")
    p.add_argument("--stride", type=int, default=1, help="use every K-th video frame (1)")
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
    c.add_argument("--frames", type=int, default=10, help="frames to examine (10)")
    c.add_argument("--json", action="store_true", help="print the result as JSON")
    c.add_argument(
        "--delay",
        action="store_true",
        help="also estimate how much later the right camera exposes (unsynchronised "
        "cameras); --frames frame triples",
    )
    c.set_defaults(func=_cmd_rig_check)


def _add(sub: Any, name: str, func: Command, help_text: str) -> argparse.ArgumentParser:
    p = sub.add_parser(name, help=help_text, description=help_text)
    p.set_defaults(func=func)
    return p


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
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
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--live", action="store_true", help="also show it in the live viewer")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")

    p = _add(sub, "synth", _cmd_synth, "render a stereo take of the gloved hand with truth")
    p.add_argument("--motion", required=True, help="motion name (see synth.MOTIONS)")
    p.add_argument("--frames", type=int, default=60, help="number of frames (default 60)")
    p.add_argument("--out", required=True, help="take folder to write (new or empty)")
    p.add_argument("--seed", type=int, default=0, help="seed of motion and image noise")
    p.add_argument("--fps", type=float, default=30.0)
    p.add_argument("--layout", choices=("png", "video", "sbs"), default="png")
    p.add_argument("--background", choices=("black", "grey", "clutter"), default=None)
    p.add_argument("--noise", type=float, default=None, help="sensor noise std [grey levels]")
    p.add_argument(
        "--camera",
        choices=("webcam", "machine-vision", "phone"),
        default=None,
        help="pass the render through a real camera's processing (synth.camera presets)",
    )
    p.add_argument(
        "--camera-quality",
        type=int,
        default=None,
        metavar="Q",
        help="JPEG quality 1..100 (H.264: CRF = (100 - Q) * 0.51)",
    )
    p.add_argument("--camera-codec", choices=("none", "jpeg", "h264"), default=None)
    p.add_argument("--camera-chroma", choices=("444", "422", "420"), default=None)
    p.add_argument(
        "--camera-wb",
        type=float,
        nargs=3,
        default=None,
        metavar=("R", "G", "B"),
        help="white-balance gains on linear R G B (the camera's error, e.g. 0.9 1 1.08)",
    )
    p.add_argument(
        "--bare-hand",
        action="store_true",
        help="the same hand without the glove: skin, no dots (for markerless trackers)",
    )
    p.add_argument(
        "--skin-tone",
        choices=("light", "medium", "dark"),
        default=None,
        help="with --bare-hand: the skin's colour (default medium)",
    )
    p.add_argument(
        "--right-delay-ms",
        type=float,
        default=0.0,
        metavar="MS",
        help="desynchronised cameras: the right sees the motion MS later (default 0)",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")

    p = _add(sub, "track", _cmd_track, "track a take (or a live stereo camera)")
    p.add_argument("take", nargs="?", help="take folder (PNG sequences, videos or SBS video)")
    p.add_argument("--out", default="out/track", help="output folder (default out/track)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run")
    p.add_argument("--glove", default=None, help="glove file (default: models/glove.json)")
    p.add_argument(
        "--overlay",
        choices=("video", "png"),
        default=None,
        help="also write the left images with dots, labels and skeleton",
    )
    p.add_argument("--no-kalman", action="store_true", help="fit every frame on its own")
    p.add_argument(
        "--dip-pip-prior",
        type=float,
        default=None,
        metavar="DEG",
        help="soft DIP = 2/3 PIP coupling with this spread [deg] (off by default)",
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
    p.add_argument("--frame", type=int, default=0, help="frame of a take to use (0)")
    p.add_argument("--out", required=True, help="glove file to write (JSON)")

    p = _add(sub, "view", _cmd_view, "write a tracked result as a self-contained HTML replay")
    p.add_argument("result", help="poses.jsonl or the folder holding it")
    p.add_argument("--html", required=True, help="the HTML file to write")
    p.add_argument("--take", default=None, help="the take (for the rig, truth ghost, colours)")
    p.add_argument("--rig", default=None, help="rig YAML, to draw the cameras (without --take)")
    p.add_argument("--color-mode", choices=("hue", "correct", "outlier"), default="hue")
    p.add_argument("--stride", type=int, default=1, help="keep every K-th frame")

    from dotglove import pattern, replay, study

    _register_calibration(sub)
    study.register(sub)
    pattern.register(sub)
    replay.register(sub)

    p = _add(sub, "eval", _cmd_eval, "score a result (poses.jsonl) against a take's truth")
    p.add_argument("result", help="poses.jsonl or the folder holding it")
    p.add_argument("truth", help="truth.npz or the take folder holding it")
    p.add_argument("--json", default=None, help="write the scores to this JSON file")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    from capture import CaptureError
    from identify import IdentifyError

    try:
        return int(args.func(args))
    except (DotGloveError, IdentifyError, CaptureError) as exc:
        sys.stderr.write(f"dotglove: error: {exc}\n")
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        sys.stderr.write("dotglove: interrupted\n")
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
