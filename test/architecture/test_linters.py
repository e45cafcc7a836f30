"""The ament linters (flake8, pep257) with ROS 2's settings, as a colcon build runs them."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FOLDERS = ('binaural_ssl', 'launch', 'launch_scripts', 'test', 'setup.py')
PATHS = [str(ROOT / name) for name in FOLDERS if (ROOT / name).exists()]


@pytest.mark.linter
def test_flake8():
    from ament_flake8.main import main_with_errors

    rc, errors = main_with_errors(argv=PATHS)
    assert rc == 0, f'{len(errors)} flake8 error(s):\n' + '\n'.join(errors)


@pytest.mark.linter
def test_pep257():
    from ament_pep257.main import main

    rc = main(argv=PATHS)
    assert rc == 0, 'pep257 found docstring errors (see output above)'
