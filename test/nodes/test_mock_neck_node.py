"""mock_neck_node in-process: joint states at the rate, limits, malformed commands, pause."""

import math
import os
import subprocess
import sys

from binaural_ssl.nodes.mock_neck_node import MockNeckNode
from builtin_interfaces.msg import Duration, Time
import pytest
from rclpy.parameter import Parameter
from ros_test_utils import domain_id, wait_until
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

pytestmark = pytest.mark.ros


def trajectory(target_deg, duration_s, joint='neck_yaw'):
    """Build a one-point trajectory."""
    msg = JointTrajectory()
    msg.joint_names = [joint]
    seconds = int(duration_s)
    msg.points = [JointTrajectoryPoint(
        positions=[math.radians(target_deg)],
        time_from_start=Duration(sec=seconds, nanosec=int((duration_s - seconds) * 1e9)))]
    return msg


def start(ros, **overrides):
    """Start a MockNeckNode; return (node, command publisher, received joint states)."""
    params = [Parameter(k, value=v) for k, v in overrides.items()]
    node = ros.add(MockNeckNode(context=ros.context, parameter_overrides=params))
    states = ros.collect(JointState, '/joint_states')
    pub = ros.publisher(JointTrajectory, '/head_controller/joint_trajectory', 5)
    return node, pub, states


def yaw_deg(states):
    """Return the yaw of the newest joint state (deg)."""
    return math.degrees(states[-1].position[0])


def test_publishes_initial_yaw_with_noise_at_the_rate(ros):
    """Joint states carry the joint name, the initial yaw (+ noise) and come at ~rate_hz."""
    node, _, states = start(ros, initial_yaw_deg=-60.0, encoder_noise_deg=0.5, rate_hz=50.0)
    assert wait_until(lambda: len(states) >= 20)
    assert states[-1].name == ['neck_yaw']
    yaws = [math.degrees(s.position[0]) for s in states]
    assert all(abs(y + 60.0) < 3.0 for y in yaws) and len(set(yaws)) > 1
    stamps = [s.header.stamp.sec + s.header.stamp.nanosec * 1e-9 for s in states]
    rate_hz = (len(stamps) - 1) / (stamps[-1] - stamps[0])
    assert 25.0 < rate_hz < 75.0  # timers on a loaded machine are not exact


def test_follows_trajectories_within_limits(ros):
    """A trajectory beyond the limit ends at the limit; the joint reports its motion."""
    node, pub, states = start(ros, max_velocity_deg_s=360.0, max_acceleration_deg_s2=3600.0,
                              yaw_max_deg=45.0)
    pub.publish(trajectory(80.0, 0.1))
    assert wait_until(lambda: states and abs(yaw_deg(states) - 45.0) < 1e-6, 5.0)
    assert node.counts['trajectories'] == 1
    assert max(abs(s.velocity[0]) for s in states) <= math.radians(360.0) + 1e-9


def test_malformed_trajectories_are_dropped(ros):
    """Wrong joint, no points or NaN: counted and dropped, the node keeps running."""
    node, pub, states = start(ros)
    pub.publish(trajectory(10.0, 1.0, joint='elbow'))
    pub.publish(JointTrajectory(joint_names=['neck_yaw']))
    pub.publish(trajectory(float('nan'), 1.0))
    assert wait_until(lambda: node.counts['dropped_trajectories'] == 3)
    pub.publish(trajectory(5.0, 0.1))
    assert wait_until(lambda: node.counts['trajectories'] == 1)


def test_publishing_can_be_paused_at_run_time(ros):
    """publish_joint_states false silences /joint_states, true resumes them."""
    node, _, states = start(ros)
    assert wait_until(lambda: len(states) > 5)
    node.set_parameters([Parameter('publish_joint_states', value=False)])
    count = node.counts['joint_states']
    before = node.neck.time_s
    assert wait_until(lambda: node.neck.time_s > before + 0.2)
    assert node.counts['joint_states'] == count
    node.set_parameters([Parameter('publish_joint_states', value=True)])
    assert wait_until(lambda: node.counts['joint_states'] > count)


def test_sim_time_ticks_follow_the_clock(ros):
    """Under use_sim_time a ROS timer ticks on /clock (no tick thread): stamps are sim time."""
    node, _, states = start(ros, use_sim_time=True)
    assert node._ticker is None
    clock = ros.publisher(Clock, '/clock', 10)
    t_ns = 100 * 10 ** 9

    def ticking():
        nonlocal t_ns
        t_ns += 10 ** 7
        clock.publish(Clock(clock=Time(sec=t_ns // 10 ** 9, nanosec=t_ns % 10 ** 9)))
        return len(states) >= 3
    assert wait_until(ticking)
    assert all(100.0 <= s.header.stamp.sec < 200 for s in states[-3:])


def test_bad_initial_yaw_exits_with_one_line():
    """An initial yaw outside the limits is a clear start-up error."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id()),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    proc = subprocess.run(
        [sys.executable, '-m', 'binaural_ssl.nodes.mock_neck_node', '--ros-args', '-p',
         'initial_yaw_deg:=120.0'], capture_output=True, text=True, timeout=60, env=env)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 1
    assert 'initial_yaw_deg must be between -90 and 90 deg, got 120' in out
    assert 'Traceback' not in out
