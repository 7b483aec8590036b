"""Errors of the fitting package."""

from __future__ import annotations

from typing import TYPE_CHECKING

from handmodel.errors import DotGloveError

if TYPE_CHECKING:
    from fitting.solve import FitResult


class FitError(DotGloveError, ValueError):
    """Invalid input to a fit (shapes, NaN, unknown dot ids, bad options)."""


class NoSolutionFound(FitError):
    """The fit did not produce a usable pose; ``result`` is the solver's last answer."""

    def __init__(self, message: str, result: FitResult) -> None:
        super().__init__(message)
        self.result = result
