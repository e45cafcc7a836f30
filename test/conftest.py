"""Shared fixtures: a seeded rng (as librosa's tests) and paths to shipped data."""

from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def rng() -> np.random.Generator:
    """Give a fresh, seeded generator per test, so tests are repeatable and independent."""
    return np.random.default_rng(20180604)


@pytest.fixture(scope='session')
def repo_root() -> Path:
    """Return the repository root (config/, test/data/ live under it)."""
    return REPO
