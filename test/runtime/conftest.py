"""
The runtime's floor: the pure core alone, as ``pip install .`` gives it (no rclpy, no lab).

``.ci/runtime-tests`` runs this folder in a venv holding only the runtime's requirements and
an installed (not editable) copy of the package; the header says which copy was imported.
Each test fails if it imported the lab, a node or ROS on the way (the lab's code installs
with the runtime's, so only this check would notice a runtime test leaning on it).
"""

import sys

import binaural_ssl
import pytest

LAB_PACKAGES = ('slab', 'pyroomacoustics', 'h5py', 'matplotlib')


def off_floor(name: str) -> bool:
    """Tell if a module is beyond the runtime's floor: the lab, a node, rclpy or a ROS message."""
    top = name.split('.')[0]
    return (name.startswith(('binaural_ssl.lab', 'binaural_ssl.nodes')) or top in LAB_PACKAGES
            or top.startswith(('rclpy', 'rcl_', 'rmw', 'rosidl'))
            or top.endswith(('_msgs', '_srvs', '_interfaces')))


def pytest_report_header(config):
    """Say which binaural_ssl the tests import (the checkout, or an installed copy)."""
    return f'binaural_ssl imported from {binaural_ssl.__file__}'


@pytest.fixture(autouse=True)
def stays_on_the_runtime_floor():
    """Fail a test that imported the lab, a node or ROS (what the session had already, aside)."""
    before = set(sys.modules)
    yield
    beyond = sorted(name for name in set(sys.modules) - before if off_floor(name))
    assert not beyond, f'a runtime test imported beyond its floor: {", ".join(beyond[:8])}'
