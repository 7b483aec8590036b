"""The project's exception hierarchy.

Every error a user can cause derives from :class:`DotGloveError`, so the command line can
turn it into one clear line and a non-zero exit code. ``identify`` stands alone and has its
own base (``identify.IdentifyError``); the application layer catches both.
"""

from __future__ import annotations


class DotGloveError(Exception):
    """Base of every error dotglove raises on purpose."""


class HandModelError(DotGloveError, ValueError):
    """A hand model, its dimensions, a joint name or a configuration is invalid."""


class GloveFileError(DotGloveError, ValueError):
    """A glove file is missing, malformed or of an unsupported version."""
