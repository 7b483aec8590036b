"""Shared fixtures: the committed hand and glove, loaded once per test session.

Tests must not modify them (their arrays are shared).
"""

from __future__ import annotations

import pytest

from handmodel import Glove, HandModel, load_glove, load_hand


@pytest.fixture(scope="session")
def hand() -> HandModel:
    return load_hand()


@pytest.fixture(scope="session")
def glove() -> Glove:
    return load_glove()
