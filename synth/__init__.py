"""Synthetic stereo recordings of the dot glove with exact ground truth.

Modules: :mod:`synth.rig` (the calibrated pair and its YAML), :mod:`synth.skin` (linear
blend skinning of dots and skin), :mod:`synth.motions` (named motions),
:mod:`synth.render` (offscreen OpenGL renderer), :mod:`synth.take` (the recording format)
and :mod:`synth.recording` (motion -> take: :func:`record`, :func:`record_to`).
"""

from synth.errors import RenderError, RigError, TakeError
from synth.motions import MOTIONS, POSES, motion_q
from synth.recording import record, record_to
from synth.render import RenderedFrame, Renderer, RenderOptions
from synth.rig import StereoRig, load_rig, save_rig
from synth.skin import skin_dots, skin_mesh_vertices, skin_transforms
from synth.take import (
    LAYOUTS,
    Take,
    TakeWriter,
    Truth,
    load_truth,
    read_take,
    save_truth,
    write_take,
)

__all__ = [
    "LAYOUTS",
    "MOTIONS",
    "POSES",
    "RenderError",
    "RenderOptions",
    "RenderedFrame",
    "Renderer",
    "RigError",
    "StereoRig",
    "Take",
    "TakeError",
    "TakeWriter",
    "Truth",
    "load_rig",
    "load_truth",
    "motion_q",
    "read_take",
    "record",
    "record_to",
    "save_rig",
    "save_truth",
    "skin_dots",
    "skin_mesh_vertices",
    "skin_transforms",
    "write_take",
]
