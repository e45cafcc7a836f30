"""
A bag replayed across processes arrives complete, in order, bit-identical, with its timing.

Timeline of the tiny bag (scene_test_utils.TinyScene, 2.5 s): /joint_states every 20 ms from
t = 0, /audio/stereo at the end of each 1024-frame chunk (64 ms, ..., 2.5 s; 40 chunks),
ground truth at 0.25 s and 1.5 s. The player runs as its own process
(``binaural-ssl bag play``) on a private ROS domain; it waits for our subscriptions, starts
paused, and the test un-pauses it through its parameter service once our side has matched
too, so no message can be sent before both ends are connected (no sleeps).
"""

import time

from binaural_ssl.bag import read_raw
from binaural_ssl.lab.bag_record import record_scene
import numpy as np
import pytest
from ros_test_utils import cli_command, wait_for
from scene_test_utils import T0_NS, TinyScene


pytestmark = [pytest.mark.ros, pytest.mark.integration]

TOPICS = {
    '/audio/stereo': 'std_msgs.msg:Int16MultiArray',
    '/joint_states': 'sensor_msgs.msg:JointState',
    '/scene/source_azimuth': 'std_msgs.msg:Float64',
    '/scene/utterance': 'std_msgs.msg:String',
}


@pytest.fixture(scope='module')
def tiny_bag(tmp_path_factory):
    """Record the 2.5 s test scene once for this module."""
    path = tmp_path_factory.mktemp('replay') / 'tiny'
    return record_scene(TinyScene(np.random.default_rng(7)), path, start_time_ns=T0_NS)


def _import(spec):
    """Import ``'module:Class'``."""
    import importlib
    module, name = spec.split(':')
    return getattr(importlib.import_module(module), name)


class Probe:
    """Subscribes raw to every bag topic and /clock, recording arrival times."""

    def __init__(self, harness):
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        self.node = harness.create_node('replay_probe')
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.received = {topic: [] for topic in TOPICS}
        self.arrival_s = {topic: [] for topic in TOPICS}
        self.clock_ns = []
        self.subs = []
        for topic, spec in TOPICS.items():
            self.subs.append(self.node.create_subscription(
                _import(spec), topic, self._callback(topic), qos, raw=True))
        self.subs.append(self.node.create_subscription(
            Clock, '/clock', lambda m: self.clock_ns.append(
                m.clock.sec * 1_000_000_000 + m.clock.nanosec), qos))

    def _callback(self, topic):
        def callback(data):
            self.arrival_s[topic].append(time.monotonic())
            self.received[topic].append(data)
        return callback


def unpause(node, player='/bag_player'):
    """Set the player's ``paused`` parameter to false through its parameter service."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    client = node.create_client(SetParameters, f'{player}/set_parameters')
    assert client.wait_for_service(timeout_sec=20.0), 'player parameter service missing'
    request = SetParameters.Request(
        parameters=[Parameter('paused', value=False).to_parameter_msg()])
    future = client.call_async(request)
    wait_for(future.done, 10.0, what='set_parameters reply')
    assert future.result().results[0].successful


@pytest.mark.parametrize('rate', [1.0, 4.0])
def test_replay_complete_bit_identical_and_timed(tiny_bag, ros_harness, node_processes, rate):
    """Every message arrives once, in order, byte for byte; pace and /clock follow the bag."""
    expected = {topic: [] for topic in TOPICS}
    stamps = {topic: [] for topic in TOPICS}
    for topic, _, stamp, data in read_raw(tiny_bag):
        expected[topic].append(data)
        stamps[topic].append(stamp)
    probe = Probe(ros_harness)
    player = node_processes(cmd=cli_command('bag', 'play', str(tiny_bag), '--rate', str(rate),
                                            '--start-paused', '--wait-for-subscribers', '1'))
    wait_for(lambda: all(s.get_publisher_count() >= 1 for s in probe.subs), 30.0,
             what='our subscriptions to match the player')
    unpause(probe.node)
    total = sum(len(v) for v in expected.values())
    try:
        wait_for(lambda: sum(len(v) for v in probe.received.values()) >= total,
                 30.0 + 3.0 / rate, what=f'{total} messages')
    except AssertionError:
        counts = {t: (len(probe.received[t]), len(expected[t])) for t in TOPICS}
        raise AssertionError(f'received/expected {counts}; player:\n{player.output()}')
    assert player.wait(20.0) == 0, player.output()
    assert f'played {total} messages' in player.output()
    for topic in TOPICS:
        assert len(probe.received[topic]) == len(expected[topic]), topic
        assert probe.received[topic] == expected[topic], f'{topic} differs from the bag'
    # Pace: the player never runs ahead of the bag (a slow machine can only make it later).
    audio_stamps = np.array(stamps['/audio/stereo'], dtype=np.int64)
    arrivals = np.array(probe.arrival_s['/audio/stereo'])
    bag_span_s = (audio_stamps[-1] - audio_stamps[0]) / 1e9
    assert arrivals[-1] - arrivals[0] >= 0.95 * bag_span_s / rate
    lateness_ms = ((arrivals - arrivals[0]) - (audio_stamps - audio_stamps[0]) / 1e9 / rate) * 1e3
    print(f'rate {rate:g}: audio arrival minus schedule (ms): median '
          f'{np.median(lateness_ms):.2f}, p99 {np.percentile(lateness_ms, 99):.2f}, '
          f'min {lateness_ms.min():.2f}, max {lateness_ms.max():.2f}')
    # /clock: bag time, never backwards, ends at the last message's stamp. While the player
    # waits for its nodes it repeats the bag's start (a node that comes up late gets it);
    # once it plays, time only moves on.
    clock = np.array(probe.clock_ns, dtype=np.int64)
    playing = clock[clock > clock[0]]
    assert len(playing) > total / 2
    assert np.all(clock[:clock.size - playing.size] == clock[0])
    assert np.all(np.diff(playing) > 0)
    last_stamp = max(s[-1] for s in stamps.values())
    assert clock[0] >= T0_NS and clock[-1] == last_stamp


def test_topic_selection_and_recorded_qos(tiny_bag, ros_harness, node_processes):
    """--topics plays only those; --qos recorded offers best effort audio as recorded."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Int16MultiArray, String
    node = ros_harness.create_node('select_probe')
    got = {'audio': [], 'utterance': []}
    best_effort = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
    subs = [
        node.create_subscription(Int16MultiArray, '/audio/stereo',
                                 lambda m: got['audio'].append(m), best_effort, raw=True),
        node.create_subscription(String, '/scene/utterance',
                                 lambda m: got['utterance'].append(m.data), 10),
    ]
    player = node_processes(cmd=cli_command(
        'bag', 'play', str(tiny_bag), '--rate', '4', '--topics', '/audio/stereo', '--qos',
        'recorded', '--start-paused', '--wait-for-subscribers', '1', '--no-clock'))
    wait_for(lambda: subs[0].get_publisher_count() >= 1, 30.0, what='audio publisher')
    infos = node.get_publishers_info_by_topic('/audio/stereo')
    assert [i.qos_profile.reliability for i in infos] == [ReliabilityPolicy.BEST_EFFORT]
    assert node.get_publishers_info_by_topic('/scene/utterance') == []
    assert node.get_publishers_info_by_topic('/clock') == []
    unpause(node)
    assert player.wait(30.0) == 0, player.output()
    assert got['utterance'] == []
    # Best effort over loopback normally loses nothing, but the contract only promises
    # that what arrives is the bag's data, in order.
    expected = [d for _, _, _, d in read_raw(tiny_bag, topics=['/audio/stereo'])]
    assert got['audio'] and all(d in expected for d in got['audio'])
    positions = [expected.index(d) for d in got['audio']]
    assert positions == sorted(positions)
