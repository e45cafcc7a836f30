"""The fault table: every hostile file gets one line, nothing hangs, nothing prints a traceback."""

from binaural_ssl.lab.benchmarks import faults
import pytest

pytestmark = pytest.mark.integration


def test_every_hostile_input_gets_a_clear_answer(capsys):
    """The fault benchmark without its ROS case (test_integration_faults kills a recognizer)."""
    assert faults.main(['--no-ros']) == 0, capsys.readouterr().out
    out = capsys.readouterr().out
    assert '0 hangs, 0 tracebacks, 0 wrong outcomes' in out
