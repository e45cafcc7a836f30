"""
The bag player in-process: foreign topics skipped, latched QoS as recorded, ready before play.

The bags are written here with rosbags (as another robot's recorder would), tiny and in
``tmp_path``; the player runs in the private context of the ``ros`` fixture.
"""

import threading

from binaural_ssl.bag.topics import jazzy_typestore, qos, SCENE_TOPICS
from binaural_ssl.nodes.bag_player import _qos_from_recorded, BagPlayer, check_playable
from binaural_ssl.nodes.topics import STATUS_QOS, TRUTH_QOS
import numpy as np
import pytest
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy
from ros_test_utils import wait_until
from std_msgs.msg import Bool, Int16MultiArray

pytestmark = pytest.mark.ros
T0_NS = 1_000_000_000_000


def robot_bag(path, *, foreign: bool = True):
    """
    Write /audio/stereo (2 chunks) and, if ``foreign``, /tf and /acme/blob.

    tf2_msgs is not installed for rclpy here; no package defines acme_msgs.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer
    store = jazzy_typestore()
    types = store.types
    layout = types['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0)
    audio = types['std_msgs/msg/Int16MultiArray'](layout=layout, data=np.zeros(64, np.int16))
    tf = types['tf2_msgs/msg/TFMessage'](transforms=[])
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        audio_conn = writer.add_connection(
            '/audio/stereo', 'std_msgs/msg/Int16MultiArray', typestore=store,
            offered_qos_profiles=[qos(reliable=False, depth=5)])
        messages = [(audio_conn, store.serialize_cdr(audio, audio.__msgtype__))]
        if foreign:
            messages += [
                (writer.add_connection('/tf', 'tf2_msgs/msg/TFMessage', typestore=store),
                 store.serialize_cdr(tf, tf.__msgtype__)),
                (writer.add_connection('/acme/blob', 'acme_msgs/msg/Blob', msgdef='int32 x\n',
                                       rihs01='RIHS01_' + '0' * 64),
                 b'\x00\x01\x00\x00\x07\x00\x00\x00')]
        for k in range(2):
            for conn, data in messages:
                writer.write(conn, T0_NS + k * 10_000_000, data)
    return path


def test_topics_of_types_not_installed_are_skipped_not_a_refusal(tmp_path):
    """Every robot bag has /tf (issue 36: one foreign type refused the whole bag)."""
    assert check_playable(robot_bag(tmp_path / 'bag')) == ['/audio/stereo']


def test_the_recorded_ground_truth_is_latched_as_the_room_offers_it():
    """
    /scene/* is recorded transient local, depth 20, and the player offers it so.

    Issue 36: recorded reliable/volatile/10, the package's own latched truth subscribers got
    0 of 3 messages on replay (a volatile publisher does not match a transient-local reader).
    """
    truth = {spec.name: spec.offered_qos for spec in SCENE_TOPICS
             if spec.name.startswith('/scene/')}
    assert set(truth) == {'/scene/source_azimuth', '/scene/utterance'}
    for profile in truth.values():
        assert (profile.durability.name, profile.depth) == ('TRANSIENT_LOCAL', TRUTH_QOS.depth)
        offered = _qos_from_recorded([profile], reliable=True)
        assert offered.durability == DurabilityPolicy.TRANSIENT_LOCAL


def test_the_player_waits_until_each_node_it_feeds_says_it_is_ready(ros, tmp_path):
    """
    A matched subscription is not enough (issue 36: the bridge read audio 4.4-6 s later).

    A stand-in node subscribes to the audio and latches ~/ready false: the player keeps
    waiting (past the grace it gives nodes without a ready state) until it says true.
    """
    player = ros.add(BagPlayer(context=ros.context, parameter_overrides=[
        Parameter('bag', value=str(robot_bag(tmp_path / 'bag', foreign=False))),
        Parameter('wait_for_subscribers', value=1), Parameter('wait_timeout_s', value=60.0)]))
    listener = ros.create_node('listener')
    listener.create_subscription(Int16MultiArray, '/audio/stereo', lambda m: None, 10)
    ready = listener.create_publisher(Bool, '~/ready', STATUS_QOS)
    ready.publish(Bool(data=False))
    done = []
    waiter = threading.Thread(target=lambda: done.append(player.wait_for_subscriptions()))
    waiter.start()
    try:
        assert wait_until(lambda: player._pubs['/audio/stereo'].get_subscription_count() == 1,
                          timeout_s=10.0)
        assert not wait_until(lambda: done, timeout_s=3.0)     # 2 s grace, then some
        ready.publish(Bool(data=True))
        assert wait_until(lambda: done, timeout_s=10.0) and done == [True]
    finally:
        ready.publish(Bool(data=True))
        waiter.join(timeout=20.0)


def test_a_node_that_comes_up_while_the_player_waits_gets_the_bag_time(ros, tmp_path):
    """/clock keeps no history: the bag's start goes out all the while the player waits."""
    from rosgraph_msgs.msg import Clock
    player = ros.add(BagPlayer(context=ros.context, parameter_overrides=[
        Parameter('bag', value=str(robot_bag(tmp_path / 'bag', foreign=False))),
        Parameter('wait_for_subscribers', value=1), Parameter('wait_timeout_s', value=60.0)]))
    done = []
    waiter = threading.Thread(target=lambda: done.append(player.wait_for_subscriptions()))
    waiter.start()
    try:
        assert wait_until(lambda: player._last_clock_ns == T0_NS, timeout_s=10.0)
        late = ros.create_node('late')
        clock = []
        late.create_subscription(Clock, '/clock', clock.append, 10)
        assert wait_until(lambda: clock, timeout_s=10.0) and not done
        assert clock[0].clock.sec * 10**9 + clock[0].clock.nanosec == T0_NS
    finally:
        late_audio = ros.create_node('audio_listener')
        late_audio.create_subscription(Int16MultiArray, '/audio/stereo', lambda m: None, 10)
        waiter.join(timeout=20.0)


CHUNK = 1024


def audio_bag(path, chunks: int):
    """Write ``chunks`` 64 ms chunks of /audio/stereo as another robot's recorder: no counter."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    store = jazzy_typestore()
    types = store.types
    dim = types['std_msgs/msg/MultiArrayDimension']
    layout = types['std_msgs/msg/MultiArrayLayout'](
        dim=[dim(label='frames', size=CHUNK, stride=2 * CHUNK),
             dim(label='channels', size=2, stride=2)], data_offset=0)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection('/audio/stereo', 'std_msgs/msg/Int16MultiArray',
                                     typestore=store,
                                     offered_qos_profiles=[qos(reliable=False, depth=5)])
        for k in range(chunks):
            audio = types['std_msgs/msg/Int16MultiArray'](
                layout=layout, data=np.full(2 * CHUNK, k, np.int16))
            writer.write(conn, T0_NS + (k + 1) * CHUNK * 10**9 // 16000,
                         store.serialize_cdr(audio, audio.__msgtype__))
    return path


class StalledReader:
    """A node of this package's kind (``AudioInput``, its queue, ``~/ready``), stalled once."""

    def __init__(self, ros, *, stall_s: float):
        from binaural_ssl.nodes.audio_input import AudioInput
        from binaural_ssl.nodes.startup import log_when_matched, StartupTimer
        from binaural_ssl.nodes.topics import AUDIO_QOS
        self.node = ros.create_node('reader', parameter_overrides=[
            Parameter('use_sim_time', value=True)])
        self.input = AudioInput(self.node.get_logger(), sample_rate_hz=16000,
                                to_rate_hz=16000, max_gap_s=1.0)
        self.stall_s = stall_s
        sub = self.node.create_subscription(Int16MultiArray, '/audio/stereo', self._on_audio,
                                            AUDIO_QOS)
        log_when_matched(self.node, StartupTimer(), lambda: sub.get_publisher_count() > 0,
                         on_ready=lambda: self.input.listening(self.now_s()))

    def now_s(self) -> float:
        """Return the node clock (the bag's: use_sim_time)."""
        return self.node.get_clock().now().nanoseconds * 1e-9

    def _on_audio(self, msg) -> None:
        import time
        time.sleep(self.stall_s)              # a busy machine: the first read is late
        self.stall_s = 0.0
        self.input.read(msg, self.now_s())

    @property
    def accounted(self) -> int:
        """Return the chunks read, dropped (counted) or counted lost."""
        return self.input.chunks + self.input.dropped_no_clock + self.input.loss.lost_chunks


def test_a_bag_without_a_counter_played_fast_loses_nothing_uncounted(ros, tmp_path):
    """
    At 8x into a reader stalled 2 s (its queue of 50 chunks overflows): all read or counted.

    The bag has no frame counter; the player numbers its chunks, so the reader counts what
    its queue lost (before: 150 played, about 60 read, 0 counted lost).
    """
    reader = StalledReader(ros, stall_s=2.0)
    player = ros.add(BagPlayer(context=ros.context, parameter_overrides=[
        Parameter('bag', value=str(audio_bag(tmp_path / 'bag', 150))),
        Parameter('rate', value=8.0), Parameter('wait_for_subscribers', value=1),
        Parameter('wait_timeout_s', value=60.0)]))
    assert player.wait_for_subscriptions()
    assert player.play().messages == 150
    assert wait_until(lambda: reader.accounted == 150, timeout_s=20.0), (
        reader.input.chunks, reader.input.dropped_no_clock, reader.input.loss.lost_chunks)
    assert reader.input.loss.lost_chunks > 0            # the queue did overflow
