"""Render a named motion into a take: in memory (:func:`record`) or on disk (:func:`record_to`)."""

from __future__ import annotations

import logging
from collections.abc import Iterator
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from capture.rig import StereoRig
from capture.take import LEFT_TRUTH_FILE, ROOT_COORDS, Take, TakeWriter, Truth, save_truth
from handmodel import (
    Glove,
    HandDimensions,
    HandModel,
    Worn,
    generate_glove,
    load_glove,
    load_hand,
    stretch_glove,
)
from handmodel.glove import LEFT_FIRST_ID, LEFT_GLOVE_SEED, hand_document
from synth.errors import RenderError
from synth.motions import stereo_motion_q
from synth.pairs import CONTACT_MOTIONS, two_hands_q
from synth.render import RenderedFrame, Renderer, RenderOptions

log = logging.getLogger(__name__)

_BARE_HAND_KNOBS = ("bare_hand", "skin_rgb")


@dataclass(frozen=True, eq=False)
class _Setup:
    hand: HandModel
    glove: Glove
    rig: StereoRig
    options: RenderOptions


def _dims(length_m: float | None, breadth_m: float | None) -> HandDimensions:
    default = HandDimensions()
    return HandDimensions(length_m or default.length_m, breadth_m or default.breadth_m)


def own_glove_dots(dims: HandDimensions, n_default: int = 1000) -> int:
    """Dots of a glove printed for this hand: the default count, fewer on a smaller palm.

    The default 1000 dots keep 5.3 mm apart only on a hand about the default's size; a
    glove made for a smaller hand has the default's density (count × area ratio).
    """
    default = HandDimensions()
    ratio = (dims.length_m * dims.breadth_m) / (default.length_m * default.breadth_m)
    return min(n_default, int(n_default * ratio))


@cache
def _generated_glove(dims: HandDimensions, side: str = "right") -> Glove:
    # Generating a glove takes about a second; a Glove is immutable (read-only arrays),
    # so one per hand can be shared.
    log.info("generating a %s glove for a %s hand", side, dims)
    n = own_glove_dots(dims)
    if side == "left":  # as the committed left glove: its own seed and ids
        return generate_glove(dims, n, seed=LEFT_GLOVE_SEED, side=side, first_id=LEFT_FIRST_ID)
    return generate_glove(dims, n_dots=n)


GLOVE_FITS = ("own", "stretched")


def worn_hand(
    dims: HandDimensions | None = None,
    glove: str = "own",
    worn: Worn | None = None,
    side: str = "right",
) -> tuple[HandModel, Glove]:
    """A hand of size and shape ``dims`` and the glove it wears.

    Parameters
    ----------
    dims : HandDimensions, optional
        Default: the committed hand.
    glove : {"own", "stretched"}
        ``"own"``: a glove printed for this hand (:func:`handmodel.generate_glove`, fewer
        dots on a small hand, :func:`own_glove_dots`); ``"stretched"``: the committed
        glove stretched onto it (:func:`handmodel.stretch_glove`), as one printed glove is
        worn by many hands (the right hand only, so far).
    worn : Worn, optional
        With ``"stretched"``: how the glove sits (slid, turned, shifted).
    side : {"right", "left"}
        Which hand.
    """
    if glove not in GLOVE_FITS:
        raise RenderError(f"glove must be one of {GLOVE_FITS}, got {glove!r}")
    dims = dims or HandDimensions()
    # A fresh HandModel each time (a few ms): it wraps a mutable Pinocchio model.
    hand = load_hand(dims=dims, side=side)
    if glove == "stretched":
        if side != "right":
            raise RenderError("a stretched glove is made for the right hand only, so far")
        return hand, stretch_glove(load_glove(), dims, worn)
    if worn is not None:
        raise RenderError("a worn shift applies to the stretched glove only")
    if dims == HandDimensions():
        return hand, load_glove(side=side)
    return hand, _generated_glove(dims, side)


def _hand_and_glove(
    length_m: float | None, breadth_m: float | None, side: str = "right"
) -> tuple[HandModel, Glove]:
    if length_m is None and breadth_m is None:
        return load_hand(side=side), load_glove(side=side)
    return worn_hand(_dims(length_m, breadth_m), side=side)


def _setup(
    options: RenderOptions | None,
    rig: StereoRig | None,
    hand: HandModel | None,
    glove: Glove | None,
    side: str | None = None,
) -> _Setup:
    options = options or RenderOptions()
    if hand is None or glove is None:
        # The missing one is the other one's side (``side``, else the right hand).
        side = hand.side if hand is not None else glove.hand_side if glove else side or "right"
        h, g = _hand_and_glove(options.hand_length_m, options.hand_breadth_m, side)
        hand, glove = hand or h, glove or g
    return _Setup(hand, glove, rig or StereoRig.default(), options)


def _frames(
    s: _Setup, motion: str, n_frames: int, seed: int, fps: float, right_delay_s: float
) -> Iterator[tuple[np.ndarray, RenderedFrame]]:
    Q, Q_right = stereo_motion_q(
        motion, n_frames, fps=fps, seed=seed, hand=s.hand, rig=s.rig, right_delay_s=right_delay_s
    )
    with Renderer(s.hand, s.glove, s.rig, s.options) as renderer:
        for i, q in enumerate(Q):
            kw: dict[str, Any] = {}
            if right_delay_s:
                kw = {"q_right": Q_right[i], "q_right_prev": Q_right[i - 1] if i else None}
            yield q, renderer.render(q, q_prev=Q[i - 1] if i else None, frame_index=i, **kw)


def _meta(
    s: _Setup,
    motion: str,
    seed: int,
    right_delay_s: float = 0.0,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    delay = {"right_delay_ms": float(right_delay_s) * 1e3} if right_delay_s else {}
    meta: dict[str, Any] = {
        "source": "synth",
        "motion": motion,
        "seed": int(seed),
        # The right camera sees the motion this much later than the left [ms] (truth: left).
        **delay,
        "hand": {
            **hand_document(s.hand.dims),
            # Only for the left: right-hand takes keep their bytes.
            **({"side": s.hand.side} if s.hand.side != "right" else {}),
        },
        "glove": {"dots": len(s.glove), "seed": s.glove.seed, "dot_radius_m": s.glove.dot_radius_m},
        "options": {
            k: (list(v) if isinstance(v, tuple) else v)
            for k, v in vars(s.options).items()
            # A gloved take does not list the bare-hand knobs: its take.json keeps its bytes.
            if k != "camera" and (s.options.bare_hand or k not in _BARE_HAND_KNOBS)
        },
    }
    # Only when set, so that takes rendered without a camera model keep their bytes.
    if s.options.camera is not None and not s.options.camera.is_identity:
        meta["camera"] = s.options.camera.to_json()
    for key, value in (extra or {}).items():
        meta[key] = {**meta[key], **value} if isinstance(meta.get(key), dict) else value
    return meta


def _joint_names(hand: HandModel) -> tuple[str, ...]:
    return (*ROOT_COORDS, *hand.joint_names)


def record(
    motion: str,
    n_frames: int,
    *,
    seed: int = 0,
    fps: float = 30.0,
    options: RenderOptions | None = None,
    rig: StereoRig | None = None,
    hand: HandModel | None = None,
    glove: Glove | None = None,
    right_delay_s: float = 0.0,
    meta: dict[str, Any] | None = None,
    side: str | None = None,
) -> Take:
    """Render a motion into an in-memory take with ground truth.

    Parameters
    ----------
    motion : str
        One of :data:`synth.motions.MOTIONS`.
    n_frames : int
        Number of stereo frames.
    seed : int
        Seed of the motion's random parts. Image randomness uses ``options.seed``.
    fps : float
        Frame rate [Hz].
    options : RenderOptions, optional
    rig : StereoRig, optional
        Default: :meth:`StereoRig.default`.
    hand, glove : optional
        Default: the committed hand and glove (or ones of ``options``' hand size), of the
        other one's side when one is given, else the right hand's; see :func:`worn_hand`
        for other hands and how they wear a glove.
    right_delay_s : float
        Desynchronised cameras: the right camera sees the motion at ``t + right_delay_s``
        [s] (:func:`synth.motions.stereo_motion_q`); the truth is the left's, and
        ``take.meta["right_delay_ms"]`` records the delay.
    meta : dict, optional
        More for ``take.json`` (merged into its objects, e.g. ``{"glove": {"fit": …}}``).
    side : {"right", "left"}, optional
        The hand to render when ``hand`` and ``glove`` are not given (default right): the
        left hand makes the right's motion mirrored (:mod:`synth.motions`), wearing the
        left glove; ``take.meta["hand"]["side"]`` says so (right-hand takes keep their
        bytes).

    Returns
    -------
    Take
        Frames held as arrays (about 1.8 MB per stereo frame at 640x480) and ``truth``.
    """
    s = _setup(options, rig, hand, glove, side)
    frames = list(_frames(s, motion, n_frames, seed, fps, right_delay_s))
    truth = Truth.stack(_joint_names(s.hand), s.glove.ids, frames)
    return Take.from_arrays(
        s.rig,
        [f.left_bgr for _, f in frames],
        [f.right_bgr for _, f in frames],
        fps,
        truth,
        _meta(s, motion, seed, right_delay_s, meta),
    )


def record_to(
    path: str | Path,
    motion: str,
    n_frames: int,
    *,
    seed: int = 0,
    fps: float = 30.0,
    options: RenderOptions | None = None,
    rig: StereoRig | None = None,
    hand: HandModel | None = None,
    glove: Glove | None = None,
    layout: str = "png",
    progress: bool = True,
    right_delay_s: float = 0.0,
    meta: dict[str, Any] | None = None,
    side: str | None = None,
) -> Path:
    """Render a motion straight into a take folder, with a progress bar.

    Same parameters as :func:`record`, plus ``path`` (a new or empty folder), ``layout``
    (``"png"``, ``"video"`` or ``"sbs"``) and ``progress`` (show a tqdm bar on stderr).
    Frames are streamed to disk, so long takes need little memory. Returns the folder.
    """
    s = _setup(options, rig, hand, glove, side)
    writer = TakeWriter(path, s.rig, fps, layout, _meta(s, motion, seed, right_delay_s, meta))
    kept: list[tuple[np.ndarray, Any]] = []
    bar = tqdm(total=n_frames, desc=f"synth {motion}", unit="frame", disable=not progress)
    try:
        for q, f in _frames(s, motion, n_frames, seed, fps, right_delay_s):
            writer.add(f.left_bgr, f.right_bgr)
            # Keep only the truth; drop the images.
            kept.append((q, _TruthOnly(f)))
            bar.update(1)
    finally:
        bar.close()
    if not kept:
        raise RenderError("no frames rendered")
    return writer.close(Truth.stack(_joint_names(s.hand), s.glove.ids, kept))


class _TruthOnly:
    """The truth fields of a rendered frame, without its images."""

    def __init__(self, f: RenderedFrame) -> None:
        self.xyz_cam_m = f.xyz_cam_m
        self.visible_left, self.visible_right = f.visible_left, f.visible_right
        self.uv_left_px, self.uv_right_px = f.uv_left_px, f.uv_right_px


def record_two_hands_to(
    path: str | Path,
    motion: str,
    n_frames: int,
    *,
    seed: int = 0,
    fps: float = 30.0,
    options: RenderOptions | None = None,
    rig: StereoRig | None = None,
    layout: str = "png",
    progress: bool = True,
    apart_m: float = 0.16,
) -> Path:
    """Render both hands into a take folder, each hand with its own truth: a one-hand
    motion side by side ("both apart") or a contact motion (``clapping``,
    ``interlaced``, ``pass``; :func:`synth.two_hands_q`).

    The right hand wears the committed glove, the left the left glove (ids 1000–1999),
    in one view (one depth buffer: either hand occludes the other's dots). ``truth.npz``
    holds the right hand's truth, :data:`LEFT_TRUTH_FILE` the left's (same format), and
    ``take.json``'s ``hand.side`` is ``"both"`` with ``glove_left`` describing the left
    glove. Other parameters as for :func:`record_to`; ``apart_m`` [m] as for
    :func:`synth.two_hands_q`.
    """
    s = _setup(options, rig, None, None, "right")
    left = _setup(options, s.rig, None, None, "left")
    Q = two_hands_q(
        motion, n_frames, fps=fps, seed=seed, hands=(s.hand, left.hand), rig=s.rig, apart_m=apart_m
    )
    meta = _meta(s, motion, seed, extra={"hand": {"side": "both"}})
    meta["glove_left"] = {
        "dots": len(left.glove),
        "seed": left.glove.seed,
        "dot_radius_m": left.glove.dot_radius_m,
    }
    if motion in CONTACT_MOTIONS:
        meta["contact"] = True  # the hands move as a pair: apart_m does not apply
    else:
        meta["apart_m"] = float(apart_m)
    writer = TakeWriter(path, s.rig, fps, layout, meta)
    kept: dict[str, list] = {"right": [], "left": []}
    bar = tqdm(
        total=n_frames, desc=f"synth {motion} (two hands)", unit="frame", disable=not progress
    )
    try:
        with Renderer(s.hand, s.glove, s.rig, s.options, second=(left.hand, left.glove)) as r:
            for i in range(len(Q[0])):
                prev = (Q[0][i - 1], Q[1][i - 1]) if i else (None, None)
                f = r.render(
                    Q[0][i], q_prev=prev[0], q_second=Q[1][i], q_second_prev=prev[1], frame_index=i
                )
                writer.add(f.left_bgr, f.right_bgr)
                kept["right"].append((Q[0][i], _TruthOnly(f)))
                kept["left"].append((Q[1][i], f.second))
                bar.update(1)
    finally:
        bar.close()
    root = writer.close(Truth.stack(_joint_names(s.hand), s.glove.ids, kept["right"]))
    save_truth(
        Truth.stack(_joint_names(left.hand), left.glove.ids, kept["left"]), root / LEFT_TRUTH_FILE
    )
    return root
