"""node_main.spin_node: a package outside its range refuses first; a stop signal ends a node."""

import signal
import subprocess
import sys
import time

from binaural_ssl import dependencies
import pytest
from ros_test_utils import unique_domain_env

pytestmark = pytest.mark.ros

BARE_NODE = """
from binaural_ssl.nodes.node_main import spin_node
from rclpy.node import Node
raise SystemExit(spin_node(lambda: Node('bare'), name='bare', before_spin=lambda node: print(
    'timers', len(list(node.timers)), flush=True)))
"""


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_a_node_with_no_timer_ends_on_a_stop_signal_within_2_s(signum):
    """The executor waits with nothing to wake it but the signal, and returns exit code 0."""
    proc = subprocess.Popen([sys.executable, '-c', BARE_NODE], env=unique_domain_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert proc.stdout.readline().strip() == 'timers 0'
        started = time.monotonic()
        proc.send_signal(signum)
        code = proc.wait(timeout=30.0)
        assert time.monotonic() - started < 2.0 and code == 0, proc.stdout.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_a_node_refuses_before_rclpy_init(monkeypatch, capsys):
    from binaural_ssl.nodes.node_main import spin_node

    monkeypatch.setitem(dependencies.REQUIRED, 'tokenizers', '<0')
    built = []
    assert spin_node(lambda: built.append(1), name='ssl_node', args=[]) == 1
    assert built == []
    assert capsys.readouterr().out.startswith('ssl_node: error: tokenizers ')


def test_an_old_console_name_says_it_is_deprecated_then_runs(capsys):
    """The aliases teleop and bag_player: one line on stderr, then the node's main."""
    from binaural_ssl.nodes.node_main import run_by_old_name
    assert run_by_old_name('teleop', 'binaural_ssl_teleop', lambda: 3) == 3
    err = capsys.readouterr().err
    assert err == ('teleop: this name is deprecated and goes in the next release: use '
                   'binaural_ssl_teleop\n')
