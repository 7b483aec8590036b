"""The package's single exception type."""

from __future__ import annotations

__all__ = ["IdentifyError"]


class IdentifyError(ValueError):
    """Invalid input to the ``identify`` package.

    Messages state what was received and what is allowed.
    """
