"""The runtime's floor: the pure core alone, as `pip install .` gives it (no rclpy, no lab)."""

import binaural_ssl


def pytest_report_header(config):
    """Say which binaural_ssl the tests import (the checkout, or an installed copy)."""
    return f'binaural_ssl imported from {binaural_ssl.__file__}'
