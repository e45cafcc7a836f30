"""head_controller_node in-process: trajectories, window-time yaw, parameters, goals, watchdogs."""

import json
import math
import os
import subprocess
import sys
import threading
import time

from binaural_ssl.control import quaternion_from_yaw
from binaural_ssl.errors import ParameterError
from binaural_ssl.nodes.head_controller_node import HeadControllerNode
from binaural_ssl.nodes.mock_neck_node import MockNeckNode
from binaural_ssl.nodes.polled_subscription import PolledSubscription
from binaural_ssl.nodes.topics import COMMAND_QOS
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
import rclpy
from rclpy.context import Context
from rclpy.exceptions import ParameterException
from rclpy.parameter import Parameter
from rclpy.time import Time
from ros_test_utils import domain_id, wait_until
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory

pytestmark = pytest.mark.ros


def stamp(t_s):
    """Return a builtin_interfaces Time for ``t_s`` seconds."""
    return Time(nanoseconds=int(round(t_s * 1e9))).to_msg()


def joint_state(t_s, yaw_deg, name='neck_yaw'):
    """Build a JointState with one joint."""
    msg = JointState()
    msg.header.stamp = stamp(t_s)
    msg.name = [name]
    msg.position = [math.radians(yaw_deg)]
    return msg


def estimate(t_s, azimuth_deg, std_deg=3.0):
    """Build an /ssl/azimuth message stamped at the end of its window."""
    msg = PoseWithCovarianceStamped()
    msg.header.stamp = stamp(t_s)
    msg.header.frame_id = 'head_link'
    x, y, z, w = quaternion_from_yaw(math.radians(azimuth_deg))
    q = msg.pose.pose.orientation
    q.x, q.y, q.z, q.w = x, y, z, w
    msg.pose.covariance[35] = math.radians(std_deg) ** 2
    return msg


def goal(yaw_deg=None, xy=None):
    """Build a /head/goal from a yaw or a position."""
    msg = PoseStamped()
    if xy is not None:
        msg.pose.position.x, msg.pose.position.y = xy
    else:
        x, y, z, w = quaternion_from_yaw(math.radians(yaw_deg))
        q = msg.pose.orientation
        q.x, q.y, q.z, q.w = x, y, z, w
    return msg


class Probe:
    """Publishers of the controller's inputs and collectors of its outputs."""

    def __init__(self, ros, node):
        self.ros = ros
        self.node = node
        self.joints = ros.publisher(JointState, '/joint_states')
        self.azimuth = ros.publisher(PoseWithCovarianceStamped, '/ssl/azimuth')
        self.goal = ros.publisher(PoseStamped, '/head/goal')
        self.trajectories = ros.collect(JointTrajectory, '/head_controller/joint_trajectory')
        qos = rclpy.qos.QoSProfile(depth=1,
                                   durability=rclpy.qos.DurabilityPolicy.TRANSIENT_LOCAL)
        self.statuses = ros.collect(String, '/head_controller/status', qos)
        assert wait_until(lambda: self.node.count_subscribers(
            '/head_controller/joint_trajectory') > 0)

    def hold_yaw(self, yaw_deg, *, from_s, to_s, step_s=0.02):
        """
        Publish a constant yaw from ``from_s`` to ``to_s`` and wait until it arrived.

        /joint_states is best effort: the last sample is sent again until the node has it.
        """
        t = from_s
        while t <= to_s + 1e-9:
            self.joints.publish(joint_state(t, yaw_deg))
            t += step_s

        def arrived():
            latest = self.node.history.latest()
            return latest is not None and latest[0] >= to_s - 1e-6
        for _ in range(10):
            if wait_until(arrived, 1.0):
                return
            self.joints.publish(joint_state(to_s, yaw_deg))
        assert arrived()

    def last_target_deg(self):
        """Return the position of the latest trajectory (deg)."""
        return math.degrees(self.trajectories[-1].points[0].positions[0])

    def status(self):
        """Return the latest status dict ({} before the first one)."""
        return json.loads(self.statuses[-1].data) if self.statuses else {}


def start(ros, **overrides):
    """Start a HeadControllerNode with parameter overrides; return (node, probe)."""
    params = [Parameter(k, value=v) for k, v in overrides.items()]
    node = ros.add(HeadControllerNode(context=ros.context, parameter_overrides=params))
    return node, Probe(ros, node)


def set_parameters(ros, **values):
    """Set controller parameters through its service; return the results."""
    client = ros.probe.create_client(SetParameters, '/head_controller_node/set_parameters')
    assert client.wait_for_service(timeout_sec=5.0)
    request = SetParameters.Request()
    for name, value in values.items():
        if isinstance(value, str):
            pv = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
        else:
            pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
        request.parameters.append(ParameterMsg(name=name, value=pv))
    future = client.call_async(request)
    assert wait_until(future.done, 5.0)
    return future.result().results


def test_bad_startup_parameters_raise():
    """Out-of-range or inconsistent overrides fail at start-up with a clear message."""
    context = Context()
    rclpy.init(context=context, domain_id=domain_id())
    try:
        with pytest.raises(ParameterError, match='mode must be one of track, listen, hold'):
            HeadControllerNode(context=context,
                               parameter_overrides=[Parameter('mode', value='dance')])
        with pytest.raises(ParameterError, match='yaw_min_deg must be below yaw_max_deg'):
            HeadControllerNode(context=context, parameter_overrides=[
                Parameter('yaw_min_deg', value=10.0), Parameter('yaw_max_deg', value=0.0)])
        with pytest.raises(ParameterException):
            HeadControllerNode(context=context, parameter_overrides=[
                Parameter('listening_offset_deg', value=120.0)])
    finally:
        rclpy.try_shutdown(context=context)


def test_main_exits_non_zero_with_one_line(tmp_path):
    """A bad parameter file gives exit 1 and one clear line, no traceback."""
    params = tmp_path / 'bad.yaml'
    params.write_text('head_controller_node:\n  ros__parameters:\n    preferred_ear: middle\n')
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id()),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    proc = subprocess.run(
        [sys.executable, '-m', 'binaural_ssl.nodes.head_controller_node', '--ros-args',
         '--params-file', str(params)], capture_output=True, text=True, timeout=60, env=env)
    assert proc.returncode == 1
    assert 'preferred_ear must be one of auto, left, right' in proc.stdout + proc.stderr
    assert 'Traceback' not in proc.stdout + proc.stderr


def test_estimate_is_read_with_the_yaw_at_its_window(ros):
    """The head has turned to 30 deg since the window: the talker is at 0 + 20, not 30 + 20."""
    node, probe = start(ros, max_velocity_deg_s=60.0)
    t0 = ros.now_s()
    probe.hold_yaw(0.0, from_s=t0 - 2.0, to_s=t0 - 1.0)
    probe.hold_yaw(30.0, from_s=t0 - 0.98, to_s=t0)
    probe.azimuth.publish(estimate(t0 - 1.2, 20.0))
    assert wait_until(lambda: probe.trajectories)
    trajectory = probe.trajectories[-1]
    assert trajectory.joint_names == ['neck_yaw']
    assert probe.last_target_deg() == pytest.approx(20.0, abs=1e-6)
    duration = trajectory.points[0].time_from_start
    # From the latest yaw (30 deg) to 20 deg at 60 deg/s: 1/6 s.
    assert duration.sec + duration.nanosec * 1e-9 == pytest.approx(10.0 / 60.0, abs=1e-3)
    assert wait_until(lambda: probe.status().get('state') == 'acquiring')


def test_estimate_without_a_known_yaw_is_dropped(ros):
    """An estimate older than the yaw history is dropped and counted, the node keeps going."""
    node, probe = start(ros)
    t0 = ros.now_s()
    probe.hold_yaw(0.0, from_s=t0 - 0.5, to_s=t0)
    probe.azimuth.publish(estimate(t0 - 30.0, 20.0))
    assert wait_until(lambda: node.core.drops['no_yaw_at_window'] == 1)
    assert not probe.trajectories


def test_goal_is_clamped_and_timed(ros):
    """A goal beyond the limit is clamped; time_from_start respects the velocity limit."""
    node, probe = start(ros, mode='hold', max_velocity_deg_s=60.0)
    t0 = ros.now_s()
    probe.hold_yaw(0.0, from_s=t0 - 0.2, to_s=t0)
    probe.goal.publish(goal(yaw_deg=120.0))
    assert wait_until(lambda: probe.trajectories)
    assert probe.last_target_deg() == pytest.approx(90.0)
    duration = probe.trajectories[-1].points[0].time_from_start
    assert duration.sec + duration.nanosec * 1e-9 == pytest.approx(1.5, abs=1e-3)
    probe.goal.publish(goal(xy=(1.0, -1.0)))
    assert wait_until(lambda: len(probe.trajectories) == 2)
    assert probe.last_target_deg() == pytest.approx(-45.0)


def test_rvizs_goal_pose_is_a_head_goal(ros):
    """The 2D Goal Pose tool of RViz publishes /goal_pose: the head turns toward it too."""
    node, probe = start(ros, mode='hold')
    t0 = ros.now_s()
    probe.hold_yaw(0.0, from_s=t0 - 0.2, to_s=t0)
    rviz = ros.publisher(PoseStamped, '/goal_pose')
    assert wait_until(lambda: rviz.get_subscription_count() > 0)
    rviz.publish(goal(xy=(1.0, 1.0)))
    assert wait_until(lambda: probe.trajectories)
    assert probe.last_target_deg() == pytest.approx(45.0)


def _flood(node, probe, goals) -> None:
    """
    Publish ``goals`` 2 ms apart, in bursts no deeper than the goal subscription's queue.

    A reliable keep-last reader overwrites what it has not taken yet: on a busy machine a
    longer burst loses goals before the node reads them. Each burst is waited on until the node
    has counted it (taken or dropped).
    """
    depth = COMMAND_QOS.depth
    for first in range(0, len(goals), depth):
        before = node.counts['goals']
        burst = goals[first:first + depth]
        for message in burst:
            probe.goal.publish(message)
            time.sleep(0.002)
        assert wait_until(lambda: node.counts['goals'] == before + len(burst))


def test_a_goal_flood_is_throttled_and_rate_limited(ros):
    """
    A flood of goals (issue 35): throttled warnings, one trajectory per target, latest wins.

    It gave 612 unthrottled warnings and 1,270 trajectories in 5 s.
    """
    node, probe = start(ros, mode='hold', joint_state_timeout_s=10.0)
    warnings = []
    node.get_logger().warning = lambda text, **kwargs: warnings.append((text, kwargs))
    t0 = ros.now_s()
    probe.hold_yaw(0.0, from_s=t0 - 0.2, to_s=t0)
    bad = goal(yaw_deg=0.0)
    bad.pose.orientation.w = math.nan
    _flood(node, probe, [bad] * 50)
    assert node.counts['dropped_goals'] == 50
    ignored = [kwargs for text, kwargs in warnings if text.startswith('/head/goal ignored')]
    assert ignored and all(kw.get('throttle_duration_sec') for kw in ignored)
    # The same goal again and again: one trajectory.
    _flood(node, probe, [goal(yaw_deg=30.0)] * 100)
    time.sleep(0.3)
    assert len(probe.trajectories) == 1 and probe.last_target_deg() == pytest.approx(30.0)
    # Goals that differ: at most one trajectory per 100 ms, the last goal wins.
    start_s = time.monotonic()
    _flood(node, probe, [goal(yaw_deg=10.0 + (i % 2) * 10.0 + i * 0.1) for i in range(100)])
    elapsed_s = time.monotonic() - start_s
    assert node.counts['goals'] == 250 and node.counts['dropped_goals'] == 50
    assert wait_until(lambda: probe.last_target_deg() == pytest.approx(29.9))
    time.sleep(0.3)
    assert 2 <= len(probe.trajectories) - 1 <= elapsed_s / 0.1 + 2


def test_runtime_parameters_are_validated_by_the_core(ros):
    """Set parameters through the service: good ones apply, bad ones fail with the reason."""
    node, probe = start(ros)
    results = set_parameters(ros, mode='listen', listening_offset_deg=45.0)
    assert all(r.successful for r in results)
    assert node.core.config.mode == 'listen' and node.core.config.listening_offset_deg == 45.0
    results = set_parameters(ros, mode='dance')
    assert not results[0].successful and 'mode must be one of' in results[0].reason
    results = set_parameters(ros, yaw_min_deg=95.0)
    assert not results[0].successful and 'yaw_min_deg must be below' in results[0].reason
    assert node.core.config.mode == 'listen' and node.core.config.yaw_min_deg == -90.0
    assert wait_until(lambda: probe.status().get('mode') == 'listen')


def test_mode_change_while_locked_presents_the_ear(ros):
    """Locked in track, switching to listen turns by the listening offset at once."""
    node, probe = start(ros, explore_step_deg=0.0)   # the talker known to be in front
    t0 = ros.now_s()
    probe.hold_yaw(10.0, from_s=t0 - 1.0, to_s=t0)
    probe.azimuth.publish(estimate(t0 - 0.1, 1.0))
    assert wait_until(lambda: node.core.locked)
    set_parameters(ros, mode='listen', preferred_ear='right', listening_offset_deg=50.0)
    # The service sets one parameter after the other: mode (auto ear) first, then the ear.
    assert wait_until(lambda: probe.trajectories
                      and abs(probe.last_target_deg() - (11.0 + 50.0)) < 1e-6)
    assert wait_until(lambda: probe.status().get('ear') == 'right')


def test_stale_joint_states_hold_still_then_resume(ros):
    """Without fresh /joint_states estimates and goals are refused with a reason."""
    node, probe = start(ros, joint_state_timeout_s=0.2)
    t0 = ros.now_s()
    probe.hold_yaw(0.0, from_s=t0 - 0.5, to_s=t0)
    assert wait_until(lambda: (probe.status().get('reason') or '')
                      .startswith('joint_states_stale'), 5.0)
    probe.azimuth.publish(estimate(t0, 30.0))
    probe.goal.publish(goal(yaw_deg=30.0))
    assert wait_until(lambda: node.core.drops['joint_states_stale'] == 1
                      and node.counts['dropped_goals'] == 1)
    assert not probe.trajectories
    # Resume: fresh joint states, a new estimate turns the head.
    t1 = ros.now_s()
    probe.hold_yaw(0.0, from_s=t1 - 0.1, to_s=t1)
    probe.azimuth.publish(estimate(t1, 30.0))
    assert wait_until(lambda: probe.trajectories)
    assert probe.last_target_deg() == pytest.approx(30.0)


def test_at_rest_no_executor_timer_wakes_the_node(ros):
    """Once its inputs are matched the node has no timer; its watchdog and status still run."""
    node, probe = start(ros, joint_state_timeout_s=0.2, status_rate_hz=10.0)
    t0 = ros.now_s()
    probe.hold_yaw(0.0, from_s=t0 - 0.5, to_s=t0)
    assert wait_until(lambda: not list(node.timers), 5.0)      # the ready-line poll is gone
    assert wait_until(lambda: (probe.status().get('reason') or '')
                      .startswith('joint_states_stale'), 5.0)
    published = len(probe.statuses)
    assert wait_until(lambda: len(probe.statuses) >= published + 3, 5.0)


def test_no_ssl_is_reported(ros):
    """No /ssl/azimuth for ssl_timeout_s puts no_ssl in the status."""
    node, probe = start(ros, ssl_timeout_s=0.3)
    stop = threading.Event()

    def feed():
        while not stop.is_set():
            probe.joints.publish(joint_state(ros.now_s(), 0.0))
            time.sleep(0.02)

    feeder = threading.Thread(target=feed)
    feeder.start()
    try:
        assert wait_until(lambda: (probe.status().get('reason') or '')
                          .startswith('no_ssl: /ssl/azimuth never received'), 5.0)
    finally:
        stop.set()
        feeder.join()


def test_closed_loop_with_the_mock_neck_locks(ros):
    """Controller + mock neck + a fake SSL fed by the true yaw: lock on a talker at 40 deg."""
    neck = ros.add(MockNeckNode(context=ros.context, parameter_overrides=[
        Parameter('max_velocity_deg_s', value=240.0),
        Parameter('max_acceleration_deg_s2', value=2000.0),
        Parameter('initial_yaw_deg', value=-30.0)]))
    node, probe = start(ros, max_velocity_deg_s=240.0, ssl_window_s=0.2, mode='listen')
    stop = threading.Event()

    def fake_ssl():
        # One estimate per 0.1 s of the talker at world 40 deg, from the true yaw then.
        while not stop.is_set():
            t = ros.now_s()
            probe.azimuth.publish(estimate(t, 40.0 - math.degrees(neck.neck.yaw_rad), 1.0))
            time.sleep(0.1)

    feeder = threading.Thread(target=fake_ssl)
    feeder.start()
    try:
        assert wait_until(lambda: node.core.state == 'listening', 15.0)
        assert node.core.iterations_to_lock <= 3
        assert wait_until(lambda: not neck.neck.moving and abs(
            math.degrees(neck.neck.yaw_rad) - math.degrees(node.core.target_rad)) < 0.5, 5.0)
        talker_rel_deg = 40.0 - math.degrees(neck.neck.yaw_rad)
        # Came from the left of the talker (yaw -30 < 40): the left ear, talker at +50 deg.
        assert node.core.ear == 'left' and talker_rel_deg == pytest.approx(50.0, abs=2.0)
    finally:
        stop.set()
        feeder.join()


def test_joint_states_are_read_by_their_own_thread_not_the_executor(ros):
    """A polled subscription gets its messages on a node that no executor spins."""
    from rclpy.node import Node
    node = Node('unspun', context=ros.context)        # deliberately not added to the executor
    got = []
    polled = PolledSubscription(node, JointState, '/joint_states', got.append, 20,
                                period_s=10.0)   # the thread would take them only in 10 s
    try:
        pub = ros.publisher(JointState, '/joint_states', 20)
        assert wait_until(lambda: polled.subscription.get_publisher_count() > 0)
        for k in range(3):
            pub.publish(joint_state(0.1 * k, 0.0))

        def taken():
            with polled.drained():
                return len(got) == 3
        assert wait_until(taken)
        assert [_stamp(m) for m in got] == pytest.approx([0.0, 0.1, 0.2])
    finally:
        polled.close()
        node.destroy_node()


def _stamp(msg):
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def test_the_snr_policy_takes_the_noise_source_it_hears_in_the_pauses(ros):
    """Listening (snr), noise estimates from world +90 deg: the status says measured, +90."""
    node, probe = start(ros, explore_step_deg=0.0, mode='listen', listening_policy='snr')
    noise = ros.publisher(PoseWithCovarianceStamped, '/ssl/noise_azimuth')
    assert wait_until(lambda: node.count_publishers('/ssl/noise_azimuth') > 0)
    t0 = ros.now_s()
    probe.hold_yaw(0.0, from_s=t0 - 1.0, to_s=t0)
    probe.azimuth.publish(estimate(t0 - 0.1, 0.0))
    assert wait_until(lambda: node.core.state == 'listening')
    yaw_deg = math.degrees(node.core.target_rad)
    probe.hold_yaw(yaw_deg, from_s=t0, to_s=t0 + 1.0)
    for k in range(5):                       # the source at world +90 seen from the held yaw
        noise.publish(estimate(t0 + 0.2 + 0.15 * k, 90.0 - yaw_deg))
    assert wait_until(lambda: node.counts['noise_estimates'] == 5)
    assert wait_until(lambda: probe.status().get('noise_source') == 'measured')
    assert probe.status()['noise_azimuth_deg'] == pytest.approx(90.0, abs=0.5)
    assert probe.status()['listening_policy'] == 'snr'
