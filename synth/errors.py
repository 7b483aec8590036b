"""Errors raised by :mod:`synth` (rig and take errors are :mod:`capture`'s)."""

from __future__ import annotations

from handmodel.errors import DotGloveError


class RenderError(DotGloveError, RuntimeError):
    """Rendering failed: no OpenGL context, bad render options or bad inputs."""
