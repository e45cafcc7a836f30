"""
Teleop for the head: a keyboard UI, or one-shot commands for scripts.

``teleop`` (no options, in a terminal): nudge left/right (arrows or a/d), type an angle and
Enter, ``c`` centre, ``m`` cycle the mode, ``e`` cycle the preferred ear, ``q`` quit; the screen
shows the controller's ``/head_controller/status`` and the neck yaw from ``/joint_states``.

``teleop --goal-deg 30``, ``teleop --mode listen``, ``teleop --listening-offset-deg 45``,
``teleop --preferred-ear left`` (combinable): set the parameters through the controller's
parameter service (``/<controller>/set_parameters``), then publish the goal on ``/head/goal``
(world frame, orientation = yaw). It waits for the service / the goal subscriber (not a fixed
sleep) up to ``--timeout-s`` and exits 1 with one line when the controller is not running or
rejects a value.
"""

import argparse
import json
import math
import os
import select
import sys
import time
from typing import Callable

from binaural_ssl.control.config import EARS, MODES
from binaural_ssl.control.geometry import quaternion_from_yaw
from binaural_ssl.control.teleop_keys import decode_keys, TeleopState
from binaural_ssl.errors import AuditionError
from binaural_ssl.nodes.topics import (COMMAND_QOS, HEAD_GOAL, HEAD_STATUS, JOINT_STATE_QOS,
                                       JOINT_STATES, STATUS_QOS)
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.utilities import remove_ros_args
from sensor_msgs.msg import JointState
from std_msgs.msg import String


EXIT_ERROR = 1
EXIT_USAGE = 2


class ControllerUnavailable(AuditionError):
    """The head controller did not answer (not running, wrong name, other ROS domain)."""


class TeleopNode(Node):
    """
    Publish goals and set the controller's parameters; follow its status.

    Parameters
    ----------
    controller
        Name of the head controller node (its parameter service is
        ``/<controller>/set_parameters``).
    joint_name
        Joint shown from ``/joint_states``.
    spin
        ``spin(timeout_s)`` processes callbacks while a method waits; default spins this node
        (tests that spin it elsewhere pass a sleep).

    """

    def __init__(self, *, controller: str = 'head_controller_node',
                 joint_name: str = 'neck_yaw', spin: Callable[[float], None] | None = None,
                 **kwargs):
        super().__init__('teleop', **kwargs)
        self.controller = controller.strip('/')
        self.joint_name = joint_name
        self.status: dict = {}
        self.yaw_deg: float | None = None
        self._spin = spin or (lambda timeout_s: rclpy.spin_once(self, timeout_sec=timeout_s))
        self._goal_pub = self.create_publisher(PoseStamped, HEAD_GOAL, COMMAND_QOS)
        self._client = self.create_client(
            SetParameters, f'/{self.controller}/set_parameters')
        self._status_sub = self.create_subscription(
            String, HEAD_STATUS, self._on_status, STATUS_QOS)
        self._joint_sub = self.create_subscription(
            JointState, JOINT_STATES, self._on_joint_state, JOINT_STATE_QOS)

    def _on_status(self, msg: String) -> None:
        try:
            self.status = json.loads(msg.data)
        except ValueError:
            self.get_logger().warning('unreadable /head_controller/status',
                                      throttle_duration_sec=5.0)

    def _on_joint_state(self, msg: JointState) -> None:
        if self.joint_name in msg.name:
            position = msg.position[list(msg.name).index(self.joint_name)]
            self.yaw_deg = math.degrees(position)

    def wait_until(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        """Process callbacks until ``predicate()`` holds; False on timeout."""
        deadline = time.monotonic() + timeout_s
        while not predicate():
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                return False
            self._spin(min(0.05, remaining))
        return True

    def goal_subscribers(self) -> int:
        """Return how many nodes subscribe to ``/head/goal``."""
        return self._goal_pub.get_subscription_count()

    def publish_goal(self, goal_deg: float) -> None:
        """Publish a world-frame goal (orientation = yaw) without waiting."""
        msg = PoseStamped()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = 'base_link'
        q = msg.pose.orientation
        q.x, q.y, q.z, q.w = quaternion_from_yaw(math.radians(goal_deg))
        self._goal_pub.publish(msg)

    def send_goal(self, goal_deg: float, *, timeout_s: float = 5.0) -> None:
        """Wait for a subscriber, publish the goal and wait until it was delivered."""
        if not self.wait_until(lambda: self.goal_subscribers() > 0, timeout_s):
            raise ControllerUnavailable(
                f'no subscriber on /head/goal after {timeout_s} s: is {self.controller} '
                'running (same ROS_DOMAIN_ID)?')
        self.publish_goal(goal_deg)
        if not self._goal_pub.wait_for_all_acked(Duration(seconds=timeout_s)):
            raise ControllerUnavailable(f'goal not acknowledged within {timeout_s} s')

    def controller_ready(self) -> bool:
        """Return True when the controller's parameter service is available."""
        return self._client.service_is_ready()

    def request_parameters(self, values: dict):
        """Send a SetParameters request without waiting; return the future."""
        request = SetParameters.Request()
        for name, value in values.items():
            request.parameters.append(ParameterMsg(name=name, value=_parameter_value(value)))
        return self._client.call_async(request)

    def set_parameters_on_controller(self, values: dict, *, timeout_s: float = 5.0) -> None:
        """Set controller parameters; raise ControllerUnavailable or AuditionError on failure."""
        if not self.wait_until(self.controller_ready, timeout_s):
            raise ControllerUnavailable(
                f'parameter service /{self.controller}/set_parameters not available after '
                f'{timeout_s} s: is {self.controller} running (same ROS_DOMAIN_ID)?')
        future = self.request_parameters(values)
        if not self.wait_until(future.done, timeout_s):
            raise ControllerUnavailable(f'{self.controller} did not answer within {timeout_s} s')
        failures = describe_failures(values, future.result())
        if failures:
            raise AuditionError(f'{self.controller} rejected {failures}')


def _parameter_value(value) -> ParameterValue:
    if isinstance(value, str):
        return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
    if isinstance(value, bool):
        return ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
    if isinstance(value, int):
        return ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
    return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(value))


def describe_failures(values: dict, response) -> str:
    """Return ``'name=value: reason; ...'`` for the rejected parameters ('' when all passed)."""
    return '; '.join(f'{name}={value!r}: {result.reason or "rejected"}'
                     for (name, value), result in zip(values.items(), response.results)
                     if not result.successful)


def build_parser() -> argparse.ArgumentParser:
    """Return the teleop's argument parser."""
    parser = argparse.ArgumentParser(
        prog='teleop', description='Keyboard teleop for the robot head (no options), or '
        'one-shot goals and controller parameters for scripts.')
    parser.add_argument('--goal-deg', type=float, help='look toward this world azimuth (deg)')
    parser.add_argument('--mode', choices=MODES, help='set the controller mode')
    parser.add_argument('--listening-offset-deg', type=float,
                        help='set the listening offset (deg)')
    parser.add_argument('--preferred-ear', choices=EARS, help='set the preferred ear')
    parser.add_argument('--controller', default='head_controller_node',
                        help='head controller node name (default: %(default)s)')
    parser.add_argument('--joint-name', default='neck_yaw',
                        help='joint shown from /joint_states (default: %(default)s)')
    parser.add_argument('--step-deg', type=float, default=10.0,
                        help='nudge per key press in the keyboard UI (default: %(default)s)')
    parser.add_argument('--timeout-s', type=float, default=5.0,
                        help='how long to wait for the controller (default: %(default)s)')
    return parser


def run_once(node: TeleopNode, args: argparse.Namespace) -> None:
    """Apply the one-shot options: parameters first, then the goal."""
    if args.goal_deg is not None and not math.isfinite(args.goal_deg):
        raise AuditionError(f'--goal-deg must be a finite angle, got {args.goal_deg}')
    if args.goal_deg is not None and not -180.0 <= args.goal_deg <= 180.0:
        # A quaternion keeps only the angle modulo 360: 999 deg would silently become -81.
        raise AuditionError(f'--goal-deg must be between -180 and 180 deg, got {args.goal_deg:g}')
    values = {}
    if args.mode is not None:
        values['mode'] = args.mode
    if args.listening_offset_deg is not None:
        values['listening_offset_deg'] = args.listening_offset_deg
    if args.preferred_ear is not None:
        values['preferred_ear'] = args.preferred_ear
    if values:
        node.set_parameters_on_controller(values, timeout_s=args.timeout_s)
        print(f'teleop: set {", ".join(f"{k}={v}" for k, v in values.items())} on '
              f'{node.controller}', flush=True)
    if args.goal_deg is not None:
        node.send_goal(args.goal_deg, timeout_s=args.timeout_s)
        print(f'teleop: goal {args.goal_deg:+.1f} deg sent on /head/goal', flush=True)


def run_interactive(node: TeleopNode, args: argparse.Namespace, *, fd: int,
                    out=sys.stdout) -> int:
    """Run the keyboard UI on terminal ``fd`` until quit; return the exit code."""
    import termios
    import tty

    state = TeleopState(step_deg=args.step_deg, controller=node.controller)
    pending = []   # (future, values, deadline)
    old = termios.tcgetattr(fd)
    tty.setcbreak(fd)
    last_screen, last_draw = None, 0.0
    try:
        while True:
            node.wait_until(lambda: False, 0.02)
            state.update_status(node.status)
            state.yaw_deg = node.yaw_deg
            ready, _, _ = select.select([fd], [], [], 0.03)
            keys = decode_keys(os.read(fd, 64)) if ready else []
            for key in keys:
                for command in state.handle_key(key):
                    if command.kind == 'quit':
                        return 0
                    if command.kind == 'goal':
                        if node.goal_subscribers() == 0:
                            state.message = (f'no subscriber on /head/goal: is '
                                             f'{node.controller} running?')
                        node.publish_goal(command.goal_deg)
                    else:
                        pending.append(_request(node, state, command.parameters,
                                                args.timeout_s))
            pending = [p for p in pending if not _settle(state, *p)]
            screen = '\r\n'.join(state.render())
            now = time.monotonic()
            if screen != last_screen or now - last_draw > 1.0:
                out.write('\x1b[H\x1b[2J' + screen + '\r\n')
                out.flush()
                last_screen, last_draw = screen, now
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, old)


def _request(node: TeleopNode, state: TeleopState, values: dict, timeout_s: float):
    if not node.controller_ready():
        state.message = (f'parameter service /{node.controller}/set_parameters not available: '
                         f'is {node.controller} running?')
        return None, values, 0.0
    return node.request_parameters(values), values, time.monotonic() + timeout_s


def _settle(state: TeleopState, future, values: dict, deadline: float) -> bool:
    """Report a finished (or timed-out) parameter request; return True when it is done."""
    if future is None:
        return True
    if future.done():
        failures = describe_failures(values, future.result())
        state.message = f'rejected {failures}' if failures else \
            'set ' + ', '.join(f'{k}={v}' for k, v in values.items())
        return True
    if time.monotonic() > deadline:
        state.message = f'no answer to {values} from the controller'
        return True
    return False


def main(args: list[str] | None = None) -> int:
    """Run the teleop (keyboard UI without options, one-shot with them)."""
    argv = sys.argv if args is None else ['teleop'] + list(args)
    parsed = build_parser().parse_args(remove_ros_args(argv)[1:])
    one_shot = any(value is not None for value in (
        parsed.goal_deg, parsed.mode, parsed.listening_offset_deg, parsed.preferred_ear))
    if not one_shot and not os.isatty(sys.stdin.fileno()):
        print('teleop: error: the keyboard UI needs a terminal; for scripts use --goal-deg, '
              '--mode, --listening-offset-deg or --preferred-ear', file=sys.stderr)
        return EXIT_USAGE
    rclpy.init(args=argv)
    node = None
    code = 0
    try:
        node = TeleopNode(controller=parsed.controller, joint_name=parsed.joint_name)
        if one_shot:
            run_once(node, parsed)
        else:
            code = run_interactive(node, parsed, fd=sys.stdin.fileno())
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except AuditionError as exc:
        print(f'teleop: error: {exc}', file=sys.stderr, flush=True)
        code = EXIT_ERROR
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


def main_by_old_name() -> int:
    """Console script ``teleop``, the old name of ``binaural_ssl_teleop``."""
    from binaural_ssl.nodes.node_main import run_by_old_name
    return run_by_old_name('teleop', 'binaural_ssl_teleop', main)


if __name__ == '__main__':
    raise SystemExit(main())
