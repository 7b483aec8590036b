"""Shared fixtures: the committed hand and glove, loaded once per test session.

Tests must not modify them (their arrays are shared).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from handmodel import Glove, HandModel, load_glove, load_hand


@pytest.fixture(scope="session")
def hand() -> HandModel:
    return load_hand()


@pytest.fixture(scope="session")
def glove() -> Glove:
    return load_glove()


def _find_real_data() -> Path | None:
    """``shared/data/real`` beside the checkout or one of its parents (DOTGLOVE_REAL_DATA wins)."""
    env = os.environ.get("DOTGLOVE_REAL_DATA")
    if env:
        return Path(env) if Path(env).is_dir() else None
    for parent in Path(__file__).resolve().parents:
        candidate = parent / "shared" / "data" / "real"
        if candidate.is_dir():
            return candidate
    return None


@pytest.fixture(scope="session")
def real_data() -> Path:
    """The small real recordings (README, "Real recordings"); skips when they are absent."""
    root = _find_real_data()
    if root is None:
        pytest.skip(
            "the real recordings (shared/data/real beside the checkout, or DOTGLOVE_REAL_DATA) "
            "are not on this machine"
        )
    return root
