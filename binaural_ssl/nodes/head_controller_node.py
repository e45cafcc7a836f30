"""
The head controller node: ``/ssl/azimuth`` + ``/joint_states`` + ``/head/goal`` -> neck trajectory.

A thin wrapper of :class:`binaural_ssl.control.HeadController` (track / listen / hold, paper
Sec. IV-B). Each estimate is read with the neck yaw at the end of its audio window (its
``header.stamp``), interpolated from a short history of ``/joint_states``. Targets go out as a
one-point ``trajectory_msgs/JointTrajectory`` on ``/head_controller/joint_trajectory`` (the
ros2_control JointTrajectoryController interface) timed by ``max_velocity_deg_s``.

Every field of ``HeadControllerConfig`` is a runtime parameter, validated by the same
dataclass when set (``ros2 param set`` or the teleop). The state goes out as a JSON object on
``/head_controller/status`` (std_msgs/String, latched) on every change and periodically:
``mode, state, locked, iterations, iterations_to_lock, locks, target_deg, talker_world_deg, ear,
commands, reason, drops, yaw_deg, joint_state_age_s, ssl_age_s`` and the front/back decision
(``front_back, front_back_world_deg, front_back_score, front_back_decisions, explorations``).

Watchdogs: with no ``/joint_states`` for ``joint_state_timeout_s`` every estimate and goal is
dropped (the head holds still; the neck finishes its last trajectory) and ``reason`` says so;
no ``/ssl/azimuth`` for ``ssl_timeout_s`` is reported the same way.

``/joint_states`` (100 Hz or more) is read in batches by a thread of its own
(``polled_subscription``), not by the executor, whose wake-up per message cost more CPU than
the rest of the node at rest; every other callback takes the queued joint states first. The
watchdog and the periodic status run on that thread too (on the monotonic clock; the ages
they report are on the node clock), so at rest no executor timer wakes the node.
"""

import functools
import json
import math
import time

from binaural_ssl.angles import wrap_rad
from binaural_ssl.control import (
    goal_direction_rad, HeadController, HeadControllerConfig, with_changes, YawHistory)
from binaural_ssl.control.config import EARS, LISTENING_POLICIES, MODES, RANGES
from binaural_ssl.control.controller import SAME_TARGET_RAD
from binaural_ssl.errors import ParameterError
from binaural_ssl.nodes.conversions import azimuth_of_pose
from binaural_ssl.nodes.node_main import spin_node
from binaural_ssl.nodes.parameters import descriptor
from binaural_ssl.nodes.polled_subscription import PolledSubscription
from binaural_ssl.nodes.startup import log_when_matched, StartupTimer
from binaural_ssl.nodes.topics import (COMMAND_QOS, ESTIMATE_QOS, HEAD_GOAL, HEAD_STATUS,
                                       JOINT_STATE_QOS, JOINT_STATES, JOINT_TRAJECTORY,
                                       RVIZ_GOAL, SSL_AZIMUTH, SSL_NOISE_AZIMUTH, STATUS_QOS)
from binaural_ssl.ranges import Range
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint


NODE_NAME = 'head_controller_node'
WATCHDOG_PERIOD_S = 0.1
JOINT_POLL_S = 0.05     # JOINT_STATE_QOS's depth of 50 holds 50 ms of joint states at 1 kHz
LOG_THROTTLE_S = 5.0
GOAL_INTERVAL_S = 0.1   # at most one trajectory per 100 ms from goals; the latest goal wins


# The node's own parameters beside HeadControllerConfig's (``binaural_ssl.ranges``).
NODE_RANGES = {
    'status_rate_hz': Range(0.1, 50.0, 'Hz',
                            'periodic /head_controller/status rate; also sent on change'),
    'history_s': Range(1.0, 60.0, 's', 'length of the neck yaw history'),
}


def _descriptor(name: str) -> ParameterDescriptor:
    """Build the descriptor of a config field from the core's RANGES table."""
    if name == 'mode':
        return descriptor(description='track | listen | hold', choices=MODES)
    if name == 'listening_policy':
        return descriptor(description='where listen mode holds the head: offset (the talker '
                                      'at listening_offset_deg) | snr (the yaw of the best '
                                      'predicted better-ear SNR)', choices=LISTENING_POLICIES)
    if name == 'preferred_ear':
        return descriptor(description='ear presented in listen mode: auto (smaller turn within '
                                      'the limits) | left | right', choices=EARS)
    return descriptor(RANGES[name])


def _stamp_s(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def _after_joint_states(method):
    """Run a callback with every queued /joint_states taken first, under their lock."""
    @functools.wraps(method)
    def wrapper(self, *args):
        with self._joints.drained():
            return method(self, *args)
    return wrapper


class HeadControllerNode(Node):
    """Turn the head toward the talker, lock, present an ear; obey goals and limits."""

    def __init__(self, **kwargs):
        self._startup = StartupTimer()
        super().__init__(NODE_NAME, **kwargs)
        defaults = HeadControllerConfig()
        self.declare_parameters('', [
            (name, getattr(defaults, name), _descriptor(name))
            for name in HeadControllerConfig.field_names()
        ] + [
            ('joint_name', 'neck_yaw', descriptor(
                description='neck yaw joint in /joint_states and the trajectory',
                read_only=True)),
            ('status_rate_hz', 2.0, descriptor(NODE_RANGES['status_rate_hz'], read_only=True)),
            ('history_s', 5.0, descriptor(NODE_RANGES['history_s'], read_only=True)),
        ])
        self.joint_name = self.get_parameter('joint_name').value
        if not self.joint_name:
            raise ParameterError('joint_name must not be empty')
        self.core = HeadController(self._config_from_parameters())
        self.history = YawHistory(self.get_parameter('history_s').value)
        self.counts = {'estimates': 0, 'noise_estimates': 0, 'goals': 0, 'trajectories': 0,
                       'dropped_joint_states': 0, 'dropped_goals': 0, 'repeated_goals': 0,
                       'deferred_goals': 0}
        self._last_goal_sent_s = -math.inf       # monotonic time of the last goal trajectory
        self._pending_goal_rad: float | None = None
        self._start_s = self._now_s()
        self._last_joint_state_s: float | None = None
        self._last_ssl_s: float | None = None
        self._last_reason = None

        self._trajectory_pub = self.create_publisher(
            JointTrajectory, JOINT_TRAJECTORY, COMMAND_QOS)
        self._status_pub = self.create_publisher(String, HEAD_STATUS, STATUS_QOS)
        status_period_s = 1.0 / self.get_parameter('status_rate_hz').value
        self._joints = PolledSubscription(
            self, JointState, JOINT_STATES, self._on_joint_state, JOINT_STATE_QOS,
            period_s=min(JOINT_POLL_S, status_period_s),
            every=((WATCHDOG_PERIOD_S, self._on_watchdog),
                   (status_period_s, self._publish_status)))
        self._joint_sub = self._joints.subscription
        self._azimuth_sub = self.create_subscription(
            PoseWithCovarianceStamped, SSL_AZIMUTH, self._on_azimuth, ESTIMATE_QOS)
        self._noise_sub = self.create_subscription(
            PoseWithCovarianceStamped, SSL_NOISE_AZIMUTH, self._on_noise, ESTIMATE_QOS)
        self._goal_sub = self.create_subscription(
            PoseStamped, HEAD_GOAL, self._on_goal, COMMAND_QOS)
        self._rviz_goal_sub = self.create_subscription(
            PoseStamped, RVIZ_GOAL, self._on_goal, COMMAND_QOS)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        cfg = self.core.config
        self.get_logger().info(
            f'mode {cfg.mode}, joint {self.joint_name}, limits [{cfg.yaw_min_deg}, '
            f'{cfg.yaw_max_deg}] deg, {cfg.max_velocity_deg_s} deg/s, dead band '
            f'{cfg.dead_band_deg} deg, listening offset {cfg.listening_offset_deg} deg')
        self._startup.mark('setup')
        log_when_matched(self, self._startup, lambda: all(
            sub.get_publisher_count() > 0 for sub in (self._joint_sub, self._azimuth_sub)))

    # -- parameters --------------------------------------------------------------------------

    def _config_from_parameters(self) -> HeadControllerConfig:
        values = {name: self.get_parameter(name).value
                  for name in HeadControllerConfig.field_names()}
        return HeadControllerConfig(**values)

    def _validate_parameters(self, parameters) -> SetParametersResult:
        changes = {p.name: p.value for p in parameters
                   if p.name in HeadControllerConfig.field_names()}
        try:
            with_changes(self.core.config, **changes)
        except ParameterError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    @_after_joint_states
    def _apply_parameters(self, parameters) -> None:
        if not any(p.name in HeadControllerConfig.field_names() for p in parameters):
            return
        target = self.core.set_config(self._config_from_parameters(), now_s=self._now_s())
        changed = ', '.join(f'{p.name}={p.value}' for p in parameters)
        self.get_logger().info(f'parameters set: {changed}')
        if target is not None:
            self._send(target, 'parameter change')
        self._publish_status()

    # -- callbacks ---------------------------------------------------------------------------

    def _on_joint_state(self, msg: JointState) -> None:
        now_s = self._now_s()
        try:
            yaw_rad = float(msg.position[list(msg.name).index(self.joint_name)])
        except (ValueError, IndexError):
            self._drop_joint_state(f'/joint_states without a position for {self.joint_name}')
            return
        stamp_s = _stamp_s(msg.header.stamp) or now_s
        if not math.isfinite(yaw_rad) or not self.history.add(stamp_s, yaw_rad):
            self._drop_joint_state(f'/joint_states sample rejected (yaw {yaw_rad}, stamp '
                                   f'{stamp_s:.3f} s not newer than the last)')
            return
        self._last_joint_state_s = now_s

    @_after_joint_states
    def _on_azimuth(self, msg: PoseWithCovarianceStamped) -> None:
        now_s = self._now_s()
        self._last_ssl_s = now_s
        self.counts['estimates'] += 1
        self._update_watchdog(now_s)
        stamp_s = _stamp_s(msg.header.stamp)
        try:
            azimuth_rad = azimuth_of_pose(msg)
        except ParameterError as exc:
            self.core.drop('invalid')
            self._warn(f'/ssl/azimuth dropped: {exc}')
            return
        yaw_rad = self.history.at(stamp_s)
        if yaw_rad is None and not self.core.joint_states_stale:
            self.core.drop('no_yaw_at_window')
            self._warn(f'/ssl/azimuth dropped: no neck yaw known at its stamp {stamp_s:.3f} s '
                       '(estimate older than the yaw history, or clocks differ?)')
            return
        sweep = self.history.sweep(stamp_s - self.core.config.ssl_window_s, stamp_s)
        locks, was_locked = self.core.locks, self.core.locked
        target = self.core.on_estimate(
            azimuth_rad, yaw_at_window_rad=yaw_rad or 0.0, stamp_s=stamp_s,
            yaw_sweep_rad=sweep or 0.0, variance_rad2=float(msg.pose.covariance[35]),
            now_s=now_s)
        if self.core.locks > locks:
            self.get_logger().info(
                f'locked on the talker at {math.degrees(self.core.talker_world_rad):+.1f} deg '
                f'(world) after {self.core.iterations_to_lock} SSL iteration(s)')
        elif was_locked and not self.core.locked:
            self.get_logger().info('talker moved: re-acquiring')
        if target is not None:
            self._send(target, f'talker at {math.degrees(azimuth_rad):+.1f} deg')
        self._publish_status()

    @_after_joint_states
    def _on_noise(self, msg: PoseWithCovarianceStamped) -> None:
        """Take where the SSL heard the steady noise in a pause (the snr listening policy)."""
        stamp_s = _stamp_s(msg.header.stamp)
        yaw_rad = self.history.at(stamp_s)
        try:
            azimuth_rad = azimuth_of_pose(msg)
        except ParameterError as exc:
            self._warn(f'/ssl/noise_azimuth dropped: {exc}')
            return
        if yaw_rad is None:
            return                   # no yaw known at its window: it cannot be placed
        self.counts['noise_estimates'] += 1
        target = self.core.on_noise_estimate(azimuth_rad, yaw_at_window_rad=yaw_rad,
                                             stamp_s=stamp_s, now_s=self._now_s())
        if target is not None:
            source_rad = self.core.noise_field.summary()[0]
            self._send(target, f'noise source at {math.degrees(source_rad):+.1f} deg (world)')
        self._publish_status()

    @_after_joint_states
    def _on_goal(self, msg: PoseStamped) -> None:
        """
        Turn toward a goal; a flood is throttled (warnings) and rate-limited (trajectories).

        A goal on the target already in flight sends nothing; goals closer than
        ``GOAL_INTERVAL_S`` to the last goal trajectory wait, the latest replacing the earlier,
        and the watchdog tick sends it.
        """
        now_s = self._now_s()
        self._update_watchdog(now_s)
        self.counts['goals'] += 1
        p, q = msg.pose.position, msg.pose.orientation
        try:
            direction_rad = goal_direction_rad((p.x, p.y), (q.x, q.y, q.z, q.w))
        except ParameterError as exc:
            self.counts['dropped_goals'] += 1
            self._warn(f'/head/goal ignored: {exc}')
            return
        if self.core.joint_states_stale:
            self.counts['dropped_goals'] += 1
            self._warn(f'/head/goal ignored: {self.core.watchdog_reason}')
            return
        if time.monotonic() - self._last_goal_sent_s < GOAL_INTERVAL_S:
            if self._pending_goal_rad is not None:
                self.counts['deferred_goals'] += 1      # replaced by this one, never sent
            self._pending_goal_rad = direction_rad
            return
        self._pending_goal_rad = None
        self._turn_to_goal(direction_rad)

    def _turn_to_goal(self, direction_rad: float) -> None:
        in_flight = self.core.target_rad if self.core.state in ('goal', 'hold') else None
        target = self.core.config.clamp_rad(float(wrap_rad(direction_rad)))
        if in_flight is not None and abs(target - in_flight) <= SAME_TARGET_RAD:
            self.counts['repeated_goals'] += 1      # the head is already going there
            return
        target = self.core.on_goal(direction_rad, now_s=self._now_s())
        self._last_goal_sent_s = time.monotonic()
        self._send(target, f'goal {math.degrees(direction_rad):+.1f} deg')
        self._publish_status()

    @_after_joint_states
    def _on_watchdog(self) -> None:
        self._update_watchdog(self._now_s())
        if self._pending_goal_rad is not None and \
                time.monotonic() - self._last_goal_sent_s >= GOAL_INTERVAL_S:
            direction_rad, self._pending_goal_rad = self._pending_goal_rad, None
            if not self.core.joint_states_stale:
                self._turn_to_goal(direction_rad)
        reason = self.core.watchdog_reason
        kind = None if reason is None else reason.split(':')[0]
        if kind != self._last_reason:
            if reason is None:
                self.get_logger().info('inputs fresh again: resuming')
            else:
                self.get_logger().warning(reason)
            self._last_reason = kind
            self._publish_status()

    # -- helpers -----------------------------------------------------------------------------

    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _update_watchdog(self, now_s: float) -> None:
        joint_age = None if self._last_joint_state_s is None else \
            now_s - self._last_joint_state_s
        # No estimate yet: silent since start-up (reported once ssl_timeout_s has passed).
        ssl_age = now_s - (self._start_s if self._last_ssl_s is None else self._last_ssl_s)
        if self._last_ssl_s is None and ssl_age > self.core.config.ssl_timeout_s:
            ssl_age = None
        self.core.update_watchdog(joint_state_age_s=joint_age, ssl_age_s=ssl_age)

    def _send(self, target_rad: float, why: str) -> None:
        latest = self.history.latest()
        current_rad = latest[1] if latest is not None else target_rad
        duration_s = self.core.move_duration_s(target_rad, current_rad)
        msg = JointTrajectory()
        msg.joint_names = [self.joint_name]   # header.stamp 0 = start now (ros2_control)
        seconds = int(duration_s)
        msg.points = [JointTrajectoryPoint(
            positions=[float(target_rad)], velocities=[0.0],
            time_from_start=Duration(sec=seconds, nanosec=int((duration_s - seconds) * 1e9)))]
        self._trajectory_pub.publish(msg)
        self.counts['trajectories'] += 1
        self.get_logger().info(
            f'{why}: turning to {math.degrees(target_rad):+.1f} deg in {duration_s:.2f} s '
            f'[{self.core.state}]')

    @_after_joint_states
    def status(self) -> dict:
        """Return the JSON-ready state: the core's plus the yaw and the ages of the inputs."""
        now_s = self._now_s()
        latest = self.history.latest()
        status = self.core.status()
        status.update({
            'yaw_deg': None if latest is None else round(math.degrees(latest[1]), 2),
            'joint_state_age_s': None if self._last_joint_state_s is None else
            round(now_s - self._last_joint_state_s, 3),
            'ssl_age_s': None if self._last_ssl_s is None else round(now_s - self._last_ssl_s, 3),
        })
        return status

    @_after_joint_states
    def _publish_status(self) -> None:
        self._status_pub.publish(String(data=json.dumps(self.status())))

    def _drop_joint_state(self, text: str) -> None:
        self.counts['dropped_joint_states'] += 1
        self._warn(text)

    def _warn(self, text: str) -> None:
        self.get_logger().warning(text, throttle_duration_sec=LOG_THROTTLE_S)

    def destroy_node(self) -> None:
        """Stop the joint-state thread, then destroy the node."""
        self._joints.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Run the head controller (``head_controller_node --ros-args --params-file ...``)."""
    return spin_node(HeadControllerNode, name=NODE_NAME, args=args)


if __name__ == '__main__':
    raise SystemExit(main())
