"""Errors of :mod:`capture`: what real cameras, rigs and recordings can get wrong.

``capture`` depends on nothing else of the project, so its errors have their own root,
:class:`CaptureError` (a ``ValueError``, like :class:`identify.IdentifyError`); the
application reports every one of them as a user error.
"""

from __future__ import annotations


class CaptureError(ValueError):
    """Root of the capture errors."""


class RigError(CaptureError):
    """A stereo rig or its calibration file is missing, malformed or inconsistent."""


class TakeError(CaptureError):
    """A take (a recording folder) is missing, incomplete or has an unreadable frame."""


class CalibrationError(CaptureError):
    """Calibration refused (too few boards, mismatched images, high error) or bad input."""


class CameraError(CaptureError):
    """A camera could not be opened or stopped delivering frames."""
