"""Synthetic stereo recordings of the dot glove with exact ground truth.

Renders *into* :mod:`capture`'s formats (the rig, the take and its truth live there).
Modules: :mod:`synth.skin` (linear blend skinning of dots and skin), :mod:`synth.motions`
(named motions), :mod:`synth.pairs` (both hands: :func:`two_hands_q`, side by side or in
contact), :mod:`synth.render` (offscreen
OpenGL renderer, one hand or two), :mod:`synth.camera`
(what a real camera does to the rendered colours), :mod:`synth.chessboard`
(calibration boards) and :mod:`synth.recording` (motion -> take: :func:`record`,
:func:`record_to`).
"""

from synth.camera import CAMERA_PRESETS, CameraModel, CameraStream, camera_preset
from synth.errors import RenderError
from synth.motions import MOTIONS, POSES, motion_q
from synth.pairs import CONTACT_MOTIONS, two_hands_q
from synth.recording import (
    GLOVE_FITS,
    own_glove_dots,
    record,
    record_to,
    record_two_hands_to,
    worn_hand,
)
from synth.render import HandTruth, RenderedFrame, Renderer, RenderOptions
from synth.skin import skin_dots, skin_mesh_vertices, skin_transforms

__all__ = [
    "CAMERA_PRESETS",
    "CONTACT_MOTIONS",
    "GLOVE_FITS",
    "MOTIONS",
    "POSES",
    "CameraModel",
    "CameraStream",
    "HandTruth",
    "RenderError",
    "RenderOptions",
    "RenderedFrame",
    "Renderer",
    "camera_preset",
    "motion_q",
    "own_glove_dots",
    "record",
    "record_to",
    "record_two_hands_to",
    "skin_dots",
    "skin_mesh_vertices",
    "skin_transforms",
    "two_hands_q",
    "worn_hand",
]
