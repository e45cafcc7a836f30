"""
What every floor's tests share: a seeded rng (as librosa's tests) and the repository root.

The tests sit by floor, each folder with its own ``conftest.py``: ``runtime/`` (the pure
core, as ``pip install .`` gives it), ``nodes/`` (the runtime's nodes in-process),
``lab/``, ``integration/`` (nodes as processes over DDS) and ``architecture/`` (the tree as
a whole). Helpers shared across folders sit here: ``ros_test_utils.py``,
``scene_test_utils.py``; data in ``data/``.
"""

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
