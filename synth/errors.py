"""Errors raised by :mod:`synth` (all derive from :class:`handmodel.errors.DotGloveError`)."""

from __future__ import annotations

from handmodel.errors import DotGloveError


class RigError(DotGloveError, ValueError):
    """A stereo rig or its calibration file is missing, malformed or inconsistent."""


class TakeError(DotGloveError, ValueError):
    """A take (a recording folder) is missing, incomplete or has an unreadable frame."""


class RenderError(DotGloveError, RuntimeError):
    """Rendering failed: no OpenGL context, bad render options or bad inputs."""
