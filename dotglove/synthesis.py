"""The ``dotglove synth`` command: rendered takes with truth, through an optional camera.

Renders with :mod:`synth` into :mod:`capture`'s take format (imported only when the
command runs, so the real path never loads the renderer).
"""

from __future__ import annotations

import argparse
from typing import Any

from dotglove.cli import (
    _out,
    _user_error,
    add_hands_argument,
    nonneg_float,
    positive_float,
    positive_int,
    seed_int,
)


def _render_options(args: argparse.Namespace) -> Any:
    from synth import RenderOptions
    from synth.render import SKIN_TONES

    kw: dict[str, Any] = {"seed": args.seed}
    if args.background:
        kw["background"] = args.background
    if args.background_take:
        kw["background"], kw["background_take"] = "real", str(args.background_take)
    if args.noise is not None:
        kw["noise_sigma_dn"] = args.noise
    camera = _camera_model(args)
    if camera is not None:
        kw["camera"] = camera
    if args.skin_tone is not None and not args.bare_hand:
        raise _user_error("--skin-tone needs --bare-hand (the glove is white)")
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


def _synth_hand(args: argparse.Namespace) -> tuple[Any, Any, dict[str, Any]]:
    """The rendered hand and its glove from ``synth``'s hand options (and take.json notes)."""
    import numpy as np

    from handmodel import HandDimensions, HandShape, Worn, WornShift
    from handmodel.hand import DEFAULT_BREADTH_M, DEFAULT_LENGTH_M
    from synth import worn_hand

    length = DEFAULT_LENGTH_M if args.hand_length_mm is None else args.hand_length_mm * 1e-3
    breadth = (
        length * DEFAULT_BREADTH_M / DEFAULT_LENGTH_M
        if args.hand_breadth_mm is None
        else args.hand_breadth_mm * 1e-3
    )
    shape = HandShape.from_digit_scale(HandShape.parse_digit_scale(args.digit_scale or ""))
    worn = None
    if args.worn_seed is not None:
        if args.glove_fit != "stretched":
            raise _user_error("--worn-seed needs --glove-fit stretched")
        worn = Worn.random(WornShift(), np.random.default_rng(args.worn_seed))
    dims = HandDimensions(length, breadth, shape)
    hand, glove = worn_hand(dims, args.glove_fit, worn, side=args.hands)
    note: dict[str, Any] = {"fit": args.glove_fit}
    if worn is not None:
        note["worn"] = [round(float(v), 9) for v in worn.vector()]
    return hand, glove, {"glove": note}


def _cmd_synth(args: argparse.Namespace) -> int:
    from synth import record_to
    from synth.motions import CALIBRATION_SECONDS

    frames = args.frames
    if frames is None:
        frames = round(CALIBRATION_SECONDS * args.fps) if args.motion == "calibration" else 60
    if args.hands == "both":
        return _synth_both(args, frames)
    from synth import CONTACT_MOTIONS

    if args.motion in CONTACT_MOTIONS:
        raise _user_error(f"--motion {args.motion} is a two-hand motion: add --hands both")
    hand, glove, meta = _synth_hand(args)
    rig = None
    if args.background_take:
        from capture import read_take

        rig = read_take(args.background_take).rig  # the glove seen by those cameras
    path = record_to(
        args.out,
        args.motion,
        frames,
        seed=args.seed,
        fps=args.fps,
        options=_render_options(args),
        hand=hand,
        glove=glove,
        rig=rig,
        layout=args.layout,
        progress=not args.quiet,
        right_delay_s=args.right_delay_ms * 1e-3,
        meta=meta,
    )
    _out(f"wrote take {path} ({frames} frames of {args.motion!r}, {args.hands} hand)")
    return 0


def _synth_both(args: argparse.Namespace, frames: int) -> int:
    """``synth --hands both``: both hands side by side or in contact
    (synth.record_two_hands_to)."""
    from synth import CONTACT_MOTIONS, record_two_hands_to

    one_hand = {
        "--hand-length-mm": args.hand_length_mm is not None,
        "--hand-breadth-mm": args.hand_breadth_mm is not None,
        "--digit-scale": bool(args.digit_scale),
        "--glove-fit stretched": args.glove_fit != "own",
        "--worn-seed": args.worn_seed is not None,
        "--right-delay-ms": bool(args.right_delay_ms),
        "--background-take": bool(args.background_take),
        "--bare-hand": bool(getattr(args, "bare_hand", False)),
    }
    for flag, given in one_hand.items():
        if given:
            raise _user_error(f"{flag} is not built for --hands both yet")
    path = record_two_hands_to(
        args.out,
        args.motion,
        frames,
        seed=args.seed,
        fps=args.fps,
        options=_render_options(args),
        layout=args.layout,
        progress=not args.quiet,
    )
    how = "in contact" if args.motion in CONTACT_MOTIONS else "apart"
    _out(f"wrote take {path} ({frames} frames of {args.motion!r}, both hands {how})")
    return 0


def register(sub: Any) -> None:
    """Add the ``synth`` subcommand to argparse subparsers ``sub``."""
    text = "render a stereo take of the gloved hand with truth"
    p = sub.add_parser("synth", help=text, description=text)
    p.set_defaults(func=_cmd_synth)
    p.add_argument(
        "--motion",
        required=True,
        help="motion name (see synth.MOTIONS; with --hands both also clapping, interlaced, pass)",
    )
    p.add_argument(
        "--frames",
        type=positive_int,
        default=None,
        help="number of frames (default 60; the whole sequence for --motion calibration)",
    )
    p.add_argument("--out", required=True, help="take folder to write (new or empty)")
    p.add_argument("--seed", type=seed_int, default=0, help="seed of motion and image noise")
    p.add_argument("--fps", type=positive_float, default=30.0)
    p.add_argument("--layout", choices=("png", "video", "sbs"), default="png")
    p.add_argument("--background", choices=("black", "grey", "clutter"), default=None)
    p.add_argument(
        "--background-take",
        default=None,
        metavar="TAKE",
        help="composite a real take's frames behind the glove, rendered through its rig",
    )
    p.add_argument("--noise", type=nonneg_float, default=None, help="sensor noise std [DN]")
    p.add_argument(
        "--camera",
        choices=("webcam", "machine-vision", "phone"),
        default=None,
        help="pass the render through a real camera's processing (synth.camera presets)",
    )
    p.add_argument(
        "--camera-quality",
        type=positive_int,
        default=None,
        metavar="Q",
        help="JPEG quality 1..100 (H.264: CRF = (100 - Q) * 0.51)",
    )
    p.add_argument("--camera-codec", choices=("none", "jpeg", "h264"), default=None)
    p.add_argument("--camera-chroma", choices=("444", "422", "420"), default=None)
    p.add_argument(
        "--camera-wb",
        type=positive_float,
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
    p.add_argument(
        "--hand-length-mm", type=positive_float, default=None, help="hand length (default 193.3)"
    )
    p.add_argument(
        "--hand-breadth-mm",
        type=positive_float,
        default=None,
        help="hand breadth (default: in the default hand's proportion to the length)",
    )
    p.add_argument(
        "--digit-scale",
        default=None,
        metavar="DIGIT=F,...",
        help="length factor per digit, e.g. thumb=1.05,index=0.97 (default 1)",
    )
    p.add_argument(
        "--glove-fit",
        choices=("own", "stretched"),
        default="own",
        help="the glove printed for this hand (own) or the default glove stretched onto it",
    )
    p.add_argument(
        "--worn-seed",
        type=seed_int,
        default=None,
        help="with --glove-fit stretched: the glove sits shifted as worn (seed of the shift)",
    )
    add_hands_argument(p, "to render (the left makes the right's motion mirrored)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")


__all__ = ["register"]
