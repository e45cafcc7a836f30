"""Teleop: the node against a controller, the command line, the keyboard UI in a pty."""

import contextlib
import math
import os
import pty
import select
import subprocess
import sys
import threading
import time

from binaural_ssl.errors import AuditionError
from binaural_ssl.nodes.head_controller_node import HeadControllerNode
from binaural_ssl.nodes.teleop import ControllerUnavailable, TeleopNode
import pytest
from rclpy.parameter import Parameter
from ros_test_utils import domain_id, wait_until
from sensor_msgs.msg import JointState
from test_head_controller_node import joint_state


@contextlib.contextmanager
def feeding_joint_states(ros, yaw_deg=0.0):
    """Publish fresh /joint_states at 50 Hz from the probe while inside the block."""
    pub = ros.probe.create_publisher(JointState, '/joint_states', 10)
    stop = threading.Event()

    def feed():
        while not stop.is_set():
            pub.publish(joint_state(ros.now_s(), yaw_deg))
            time.sleep(0.02)

    thread = threading.Thread(target=feed)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


def sleep_spin(timeout_s):
    """Wait while the harness executor spins the teleop node."""
    time.sleep(timeout_s)


@pytest.mark.ros
def test_node_sends_goals_and_parameters_to_the_controller(ros):
    """A goal turns the head (clamped at the limit); a mode change takes effect."""
    controller = ros.add(HeadControllerNode(context=ros.context, parameter_overrides=[
        Parameter('mode', value='hold')]))
    teleop = ros.add(TeleopNode(context=ros.context, spin=sleep_spin))
    with feeding_joint_states(ros):
        assert wait_until(lambda: not controller.core.joint_states_stale, 5.0)
        teleop.send_goal(120.0, timeout_s=5.0)
        assert wait_until(lambda: controller.core.target_rad is not None)
        assert math.degrees(controller.core.target_rad) == pytest.approx(90.0)
        teleop.set_parameters_on_controller({'mode': 'listen', 'listening_offset_deg': 45.0})
        assert controller.core.config.mode == 'listen'
        assert controller.core.config.listening_offset_deg == 45.0
        with pytest.raises(AuditionError, match="mode='dance': mode must be one of"):
            teleop.set_parameters_on_controller({'mode': 'dance'})
        assert wait_until(lambda: teleop.status.get('mode') == 'listen', 5.0)


@pytest.mark.ros
def test_node_fails_clearly_without_a_controller(ros):
    """No controller: both forms time out with ControllerUnavailable."""
    teleop = ros.add(TeleopNode(context=ros.context, controller='nobody', spin=sleep_spin))
    with pytest.raises(ControllerUnavailable, match='/nobody/set_parameters not available'):
        teleop.set_parameters_on_controller({'mode': 'hold'}, timeout_s=0.3)
    with pytest.raises(ControllerUnavailable, match='no subscriber on /head/goal'):
        teleop.send_goal(10.0, timeout_s=0.3)


def private_env():
    """Return an environment on the harness's private ROS domain, localhost only."""
    return dict(os.environ, ROS_DOMAIN_ID=str(domain_id()),
                ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')


def test_cli_without_controller_exits_non_zero():
    """`teleop --goal-deg 30` with nobody listening: one error line, exit 1."""
    proc = subprocess.run(
        [sys.executable, '-m', 'binaural_ssl.nodes.teleop', '--goal-deg', '30', '--timeout-s',
         '0.5'], capture_output=True, text=True, timeout=60, env=private_env(),
        stdin=subprocess.DEVNULL)
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert lines == ['teleop: error: no subscriber on /head/goal after 0.5 s: is '
                     'head_controller_node running (same ROS_DOMAIN_ID)?']


def test_cli_rejects_a_non_finite_goal():
    """`teleop --goal-deg nan` is refused before anything is sent."""
    proc = subprocess.run(
        [sys.executable, '-m', 'binaural_ssl.nodes.teleop', '--goal-deg', 'nan'],
        capture_output=True, text=True, timeout=60, env=private_env(), stdin=subprocess.DEVNULL)
    assert proc.returncode == 1
    assert proc.stderr.strip() == 'teleop: error: --goal-deg must be a finite angle, got nan'


def test_cli_rejects_a_goal_beyond_half_a_turn():
    """`teleop --goal-deg 999` is refused, not wrapped silently to -81 deg."""
    proc = subprocess.run(
        [sys.executable, '-m', 'binaural_ssl.nodes.teleop', '--goal-deg', '999'],
        capture_output=True, text=True, timeout=60, env=private_env(), stdin=subprocess.DEVNULL)
    assert proc.returncode == 1
    assert proc.stderr.strip() == ('teleop: error: --goal-deg must be between -180 and 180 deg, '
                                   'got 999')


def test_keyboard_ui_needs_a_terminal():
    """Without options and without a terminal the teleop says what to do and exits 2."""
    proc = subprocess.run([sys.executable, '-m', 'binaural_ssl.nodes.teleop'],
                          capture_output=True, text=True, timeout=60, env=private_env(),
                          stdin=subprocess.DEVNULL)
    assert proc.returncode == 2 and 'needs a terminal' in proc.stderr


class PtyTeleop:
    """The interactive teleop as a subprocess on a pseudo-terminal."""

    def __init__(self):
        self.master, slave = pty.openpty()
        self.proc = subprocess.Popen(
            [sys.executable, '-m', 'binaural_ssl.nodes.teleop', '--step-deg', '10'],
            stdin=slave, stdout=slave, stderr=slave, env=private_env(), close_fds=True)
        os.close(slave)
        self.output = b''

    def read_until(self, text: bytes, timeout_s: float = 15.0) -> bool:
        """Read the screen until ``text`` appears after the last clear."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if text in self.output.rsplit(b'\x1b[2J', 1)[-1]:
                return True
            ready, _, _ = select.select([self.master], [], [], 0.05)
            if ready:
                try:
                    self.output += os.read(self.master, 4096)
                except OSError:
                    break
        return text in self.output.rsplit(b'\x1b[2J', 1)[-1]

    def press(self, keys: bytes) -> None:
        """Send key presses."""
        os.write(self.master, keys)

    def close(self) -> int:
        """Wait for the process (kill it if it hangs); return its exit code."""
        try:
            return self.proc.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.wait()
        finally:
            os.close(self.master)


@pytest.mark.ros
def test_keyboard_ui_in_a_pty_drives_the_controller(ros):
    """Keys in a real terminal: m changes the mode, an angle + Enter moves the head, q quits."""
    controller = ros.add(HeadControllerNode(context=ros.context))
    with feeding_joint_states(ros):
        ui = PtyTeleop()
        try:
            assert ui.read_until(b'mode: track'), ui.output.decode(errors='replace')
            # Discovery of the controller's service across processes takes a moment.
            assert wait_until(lambda: controller.count_subscribers('/head/goal') >= 1, 10.0)
            deadline = time.monotonic() + 15.0
            while controller.core.config.mode != 'listen' and time.monotonic() < deadline:
                ui.press(b'm')
                wait_until(lambda: controller.core.config.mode == 'listen', 1.0)
            assert controller.core.config.mode == 'listen'
            assert ui.read_until(b'mode: listen')
            ui.press(b'-25\r')
            assert wait_until(lambda: controller.core.target_rad is not None, 10.0)
            assert math.degrees(controller.core.target_rad) == pytest.approx(-25.0)
            assert ui.read_until(b'target: -25.0 deg')
            ui.press(b'\x1b[D')   # nudge left from the target: -15
            assert wait_until(lambda: abs(math.degrees(controller.core.target_rad) + 15.0) < 1e-6)
            ui.press(b'q')
        finally:
            code = ui.close()
    assert code == 0
