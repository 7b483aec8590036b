"""Synthetic stereo recordings of the dot glove with exact ground truth.

Modules: :mod:`synth.rig` (the calibrated pair and its YAML), :mod:`synth.skin` (linear
blend skinning of dots and skin), :mod:`synth.motions` (named motions),
:mod:`synth.render` (offscreen OpenGL renderer), :mod:`synth.take` (the recording format)
and :mod:`synth.record` (motion -> take).
"""

from synth.errors import RenderError, RigError, TakeError
from synth.motions import MOTIONS, POSES, motion_q
from synth.rig import StereoRig, load_rig, save_rig
from synth.skin import skin_dots, skin_mesh_vertices, skin_transforms

__all__ = [
    "MOTIONS",
    "POSES",
    "RenderError",
    "RigError",
    "StereoRig",
    "TakeError",
    "load_rig",
    "motion_q",
    "save_rig",
    "skin_dots",
    "skin_mesh_vertices",
    "skin_transforms",
]
