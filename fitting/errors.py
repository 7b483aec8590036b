"""Errors of the fitting package (:class:`~fitting.result.NoSolutionFound` lives beside the
result it carries)."""

from __future__ import annotations

from handmodel.errors import DotGloveError


class FitError(DotGloveError, ValueError):
    """Invalid input to a fit (shapes, NaN, unknown dot ids, bad options)."""
