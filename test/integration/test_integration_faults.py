"""
Teleop, mode changes and faults, every node its own process on a private domain.

- teleop: ``teleop --goal-deg 30`` turns the head to 30 deg; a goal of 150 deg is clamped at
  the 90 deg limit; ``teleop --mode track`` makes a held head follow SSL estimates.
- faults: in the virtual room (talker alternating between +30 and -30 deg), malformed audio
  messages, a stopped SSL node and stale joint states kill no node; while SSL or the joint
  states are missing the head holds still although the talker moves; when they come back the
  loop resumes and re-acquires the talker.
"""

import math
import signal
import time

from binaural_ssl.lab.demo.run import recognizer_children
from binaural_ssl.nodes.conversions import stereo_to_msg
from geometry_msgs.msg import PoseWithCovarianceStamped
import numpy as np
import pytest
import ros_test_utils
from ros_test_utils import wait_for
from std_msgs.msg import Int16MultiArray
from test_integration_helpers import (explained, LoopProbe, RELIABLE, ssl_params,
                                      start_loop)

pytestmark = [pytest.mark.ros, pytest.mark.integration]


def teleop(node_processes, *args):
    """Run the one-shot teleop with ``args``; assert it succeeds."""
    proc = node_processes(cmd=[*ros_test_utils.node_command('teleop'), *args,
                               '--timeout-s', '20'])
    assert proc.wait(60.0) == 0, proc.output()


def yaw_settles_at(probe, target_deg, timeout_s=15.0, tolerance_deg=2.0):
    """Wait until the neck yaw is within ``tolerance_deg`` of ``target_deg``."""
    wait_for(lambda: probe.latest('yaw') is not None
             and abs(probe.latest('yaw') - target_deg) <= tolerance_deg, timeout_s,
             what=f'yaw {target_deg} deg (now {probe.latest("yaw")})')


def test_teleop_goals_are_clamped_and_mode_changes_take_effect(ros_harness, node_processes):
    """Goal 30 deg reached; 150 deg clamped to 90; hold ignores SSL until mode track."""
    probe = LoopProbe(ros_harness)
    node_processes('mock_neck_node')
    node_processes('head_controller_node', params={'mode': 'hold'})
    wait_for(lambda: probe.latest('status') is not None and probe.latest('yaw') is not None,
             30.0, what='controller status and joint states')
    teleop(node_processes, '--goal-deg', '30')
    yaw_settles_at(probe, 30.0)
    teleop(node_processes, '--goal-deg', '150')
    yaw_settles_at(probe, 90.0)
    time.sleep(0.2)
    assert max(v for _, v in probe.yaw) <= 90.5          # never beyond the joint limit

    # hold: an SSL estimate 20 deg to the right does not move the head.
    publisher = probe.node.create_publisher(PoseWithCovarianceStamped, '/ssl/azimuth',
                                            RELIABLE)
    wait_for(lambda: publisher.get_subscription_count() > 0, 10.0, what='controller')

    def estimate(azimuth_deg):
        pose = PoseWithCovarianceStamped()
        pose.header.stamp = probe.node.get_clock().now().to_msg()
        pose.header.frame_id = 'head_link'
        pose.pose.pose.orientation.z = math.sin(math.radians(azimuth_deg) / 2)
        pose.pose.pose.orientation.w = math.cos(math.radians(azimuth_deg) / 2)
        pose.pose.covariance[35] = math.radians(2.0) ** 2
        publisher.publish(pose)

    time.sleep(0.6)      # the next window starts after the last command (not superseded)
    before = len(probe.trajectories)
    for _ in range(3):
        estimate(-20.0)
        time.sleep(0.3)
    wait_for(lambda: probe.latest('status')['drops'].get('hold', 0) >= 3, 10.0,
             what='estimates dropped in hold')
    assert len(probe.trajectories) == before
    assert abs(probe.latest('yaw') - 90.0) < 1.0

    teleop(node_processes, '--mode', 'track')
    wait_for(lambda: probe.latest('status')['mode'] == 'track', 10.0, what='mode track')
    sent = len(probe.trajectories)

    def acted_on():
        """Publish the estimate again until the controller moves on one (load may drop one)."""
        if len(probe.trajectories) > sent:
            return True
        estimate(-20.0)       # head-relative at its stamp: each one still aims at 70 deg
        time.sleep(0.3)
        return False

    wait_for(acted_on, 15.0, what='a trajectory toward the estimate in track mode')
    yaw_settles_at(probe, 70.0)


def test_faults_hold_the_head_and_the_loop_resumes(ros_harness, node_processes):
    """Malformed audio, a stopped SSL node, stale joint states: hold still, then resume."""
    probe = LoopProbe(ros_harness)
    procs = start_loop(node_processes, mode='track', room={
        'speaker_sequence': [8, 4], 'utterances_per_speaker': 3, 'gap_s': 0.3, 'loop': True,
        'seed': 9}, controller={'ssl_timeout_s': 1.5})
    with explained(probe, procs):
        wait_for(lambda: (probe.latest('status') or {}).get('locked'), 60.0, what='a first lock')

        # 1. Malformed audio among the good chunks: dropped, counted, nothing dies.
        audio_pub = probe.node.create_publisher(Int16MultiArray, '/audio/stereo', RELIABLE)
        wait_for(lambda: audio_pub.get_subscription_count() > 0, 10.0, what='ssl_node')
        bad = stereo_to_msg(np.zeros((256, 2), np.int16))
        bad.layout.dim[1].size = 3

        def malformed_audio_dropped():
            # The audio subscription is best effort with a bounded queue: on a loaded machine a
            # burst can be overwritten by the room's audio before the node reads it, so repeat.
            for _ in range(20):
                audio_pub.publish(bad)
                audio_pub.publish(Int16MultiArray())
            return 'dropped /audio/stereo message' in procs['ssl'].output()

        wait_for(malformed_audio_dropped, 30.0, poll_s=0.2, what='malformed audio dropped')
        assert procs['ssl'].running()
        n = len(probe.ssl)
        wait_for(lambda: len(probe.ssl) >= n + 4, 20.0, what='estimates after malformed audio')

        # 2. SSL node stopped: the controller reports it and holds still as the talker moves.
        procs['ssl'].stop()
        wait_for(lambda: str((probe.latest('status') or {}).get('reason')).startswith('no_ssl'),
                 10.0, what='no_ssl reported')
        t0 = time.monotonic()
        wait_for(lambda: talker_moved_since(probe, t0, 1.0), 30.0, what='the talker moving')
        assert probe.since('trajectories', t0) == []
        low, high = probe.yaw_range(t0, time.monotonic())
        assert high - low < 1.0
        assert all(p.running() for name, p in procs.items() if name != 'ssl')

        # ... and resumes when it is back: estimates again, the talker re-acquired.
        # The talker may be back where the head is locked by then: the head moves at the next
        # change of loudspeaker (each holds the talker for about 8 s), hence the 60 s waits.
        restarted = procs['ssl (restarted)'] = node_processes('ssl_node', params=ssl_params())
        restarted.wait_for_output('listening on /audio/stereo', 60.0)
        # A stalled node (SIGSTOP: a loaded machine) meets the audio queued meanwhile in one
        # burst; its windows must still be stamped no later than they arrived, else the
        # controller finds no neck yaw at their stamps and drops them all (no_yaw_at_window).
        restarted.proc.signal(signal.SIGSTOP)
        time.sleep(1.5)
        restarted.proc.signal(signal.SIGCONT)
        t1 = time.monotonic()
        wait_for(lambda: len(probe.since('ssl', t1)) >= 3, 60.0, what='estimates again')
        wait_for(lambda: probe.since('trajectories', t1), 60.0, what='the head moving again')
        assert 'no_yaw_at_window' not in probe.latest('status')['drops']

        # 3. Stale joint states: the controller says so and sends nothing while SSL goes on.
        set_parameter(probe.node, '/mock_neck_node', 'publish_joint_states', False)
        wait_for(lambda: 'joint' in str((probe.latest('status') or {}).get('reason')), 10.0,
                 what='stale joint states reported')
        t2, estimates = time.monotonic(), len(probe.ssl)
        wait_for(lambda: len(probe.ssl) >= estimates + 6, 20.0, what='estimates while stale')
        assert probe.since('trajectories', t2) == []
        set_parameter(probe.node, '/mock_neck_node', 'publish_joint_states', True)
        t3 = time.monotonic()
        wait_for(lambda: (probe.latest('status') or {}).get('reason') is None
                 or 'joint' not in str(probe.latest('status').get('reason')), 10.0,
                 what='joint states fresh again')
        wait_for(lambda: probe.since('trajectories', t3), 60.0, what='the head moving again')
        assert restarted.running()
        assert all(p.running() for name, p in procs.items() if name != 'ssl')


def talker_moved_since(probe, t0, after_s):
    """Return True once the talker changed loudspeaker after ``t0`` and ``after_s`` passed."""
    changes = probe.talker_changes(t0)[1:]
    return bool(changes) and time.monotonic() - changes[0][0] >= after_s


def set_parameter(node, target, name, value):
    """Set one parameter of node ``target`` through its parameter service."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    client = node.create_client(SetParameters, f'{target}/set_parameters')
    assert client.wait_for_service(timeout_sec=20.0), f'{target} parameter service missing'
    future = client.call_async(SetParameters.Request(
        parameters=[Parameter(name, value=value).to_parameter_msg()]))
    wait_for(future.done, 10.0, what='set_parameters reply')
    assert future.result().results[0].successful, future.result()


def test_asr_bridge_survives_its_recognizer_and_stops_on_sigint(ros_harness, node_processes):
    """
    The real recognizer killed: restarted, said on /asr/status; SIGINT ends the node.

    SIGINT itself must end it (exit 0), before ``stop()`` escalates to SIGTERM after
    ``sigint_timeout_s``; how fast is the fault table's figure (``benchmark faults``), not a
    test's: on a loaded machine it took 2.55 s once.
    """
    import json
    import os

    from std_msgs.msg import String

    statuses = ros_harness.collect(String, '/asr/status')
    bridge = node_processes('asr_bridge_node', sigint_timeout_s=10.0)
    bridge.wait_for_output('recognizing', timeout_s=90.0)    # it subscribes last, right after
    ros_harness.publisher(Int16MultiArray, '/audio/stereo', 10)    # its ready line needs one
    bridge.wait_for_output('ready in', timeout_s=90.0)
    (child,) = recognizer_children(bridge.proc.popen.pid)
    os.kill(child, signal.SIGKILL)
    bridge.wait_for_output('recognizer down: it died (exit code -9)', timeout_s=10.0)
    wait_for(lambda: statuses and json.loads(statuses[-1].data)['recognizer'] == 'running'
             and json.loads(statuses[-1].data)['restarts'] == 1, 90.0,
             what='/asr/status running after one restart')
    (child,) = recognizer_children(bridge.proc.popen.pid)
    os.kill(child, signal.SIGKILL)            # dead again, and stopped while it is down
    bridge.wait_for_output('restart 2', timeout_s=10.0)
    code = bridge.stop()
    assert code == 0 and not bridge.proc.needed_term, bridge.output()
    assert 'Traceback' not in bridge.output()


def test_idle_nodes_stop_on_sigint(node_processes):
    """
    No timer polls for Ctrl-C: the signal itself wakes the executor, which ends the node.

    SIGINT ends it (exit 0), before ``stop()`` escalates to SIGTERM (``sigint_timeout_s``).
    """
    nodes = {name: node_processes(name) for name in ('mock_neck_node', 'head_controller_node')}
    nodes['mock_neck_node'].wait_for_output('neck_yaw at', timeout_s=60.0)
    nodes['head_controller_node'].wait_for_output('mode track', timeout_s=60.0)
    for name, proc in nodes.items():
        code = proc.stop()
        assert code == 0 and not proc.proc.needed_term, (name, proc.output())
        assert 'Traceback' not in proc.output()
