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
from capture.take import ROOT_COORDS, Take, TakeWriter, Truth
from handmodel import Glove, HandDimensions, HandModel, generate_glove, load_glove, load_hand
from synth.errors import RenderError
from synth.motions import stereo_motion_q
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


@cache
def _generated_glove(length_m: float, breadth_m: float) -> Glove:
    # Generating a glove takes about a second; a Glove is immutable (read-only arrays),
    # so one per hand size can be shared.
    dims = HandDimensions(length_m, breadth_m)
    log.info("generating a glove for a %s hand", dims)
    return generate_glove(dims)


def _hand_and_glove(length_m: float | None, breadth_m: float | None) -> tuple[HandModel, Glove]:
    if length_m is None and breadth_m is None:
        return load_hand(), load_glove()
    dims = _dims(length_m, breadth_m)
    # A fresh HandModel each time (a few ms): it wraps a mutable Pinocchio model.
    return load_hand(dims=dims), _generated_glove(dims.length_m, dims.breadth_m)


def _setup(
    options: RenderOptions | None,
    rig: StereoRig | None,
    hand: HandModel | None,
    glove: Glove | None,
) -> _Setup:
    options = options or RenderOptions()
    if hand is None or glove is None:
        h, g = _hand_and_glove(options.hand_length_m, options.hand_breadth_m)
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


def _meta(s: _Setup, motion: str, seed: int, right_delay_s: float = 0.0) -> dict[str, Any]:
    delay = {"right_delay_ms": float(right_delay_s) * 1e3} if right_delay_s else {}
    meta: dict[str, Any] = {
        "source": "synth",
        "motion": motion,
        "seed": int(seed),
        # The right camera sees the motion this much later than the left [ms] (truth: left).
        **delay,
        "hand": {"length_m": s.hand.dims.length_m, "breadth_m": s.hand.dims.breadth_m},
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
        Default: the committed hand and glove (or ones of ``options``' hand size).
    right_delay_s : float
        Desynchronised cameras: the right camera sees the motion at ``t + right_delay_s``
        [s] (:func:`synth.motions.stereo_motion_q`); the truth is the left's, and
        ``take.meta["right_delay_ms"]`` records the delay.

    Returns
    -------
    Take
        Frames held as arrays (about 1.8 MB per stereo frame at 640x480) and ``truth``.
    """
    s = _setup(options, rig, hand, glove)
    frames = list(_frames(s, motion, n_frames, seed, fps, right_delay_s))
    truth = Truth.stack(_joint_names(s.hand), s.glove.ids, frames)
    return Take.from_arrays(
        s.rig,
        [f.left_bgr for _, f in frames],
        [f.right_bgr for _, f in frames],
        fps,
        truth,
        _meta(s, motion, seed, right_delay_s),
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
) -> Path:
    """Render a motion straight into a take folder, with a progress bar.

    Same parameters as :func:`record`, plus ``path`` (a new or empty folder), ``layout``
    (``"png"``, ``"video"`` or ``"sbs"``) and ``progress`` (show a tqdm bar on stderr).
    Frames are streamed to disk, so long takes need little memory. Returns the folder.
    """
    s = _setup(options, rig, hand, glove)
    writer = TakeWriter(path, s.rig, fps, layout, _meta(s, motion, seed, right_delay_s))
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
