"""audio_capture_node's file source over DDS into ssl_node, each its own process."""

import math

from binaural_ssl.audio import write_wav
from geometry_msgs.msg import PoseWithCovarianceStamped
import numpy as np
import pytest
from ros_test_utils import wait_for

pytestmark = [pytest.mark.ros, pytest.mark.integration]


def test_a_captured_talker_is_localized_by_the_ssl_node(tmp_path, ros_harness, node_processes):
    """A talker at +40 deg in a 44.1 kHz file: captured at 16 kHz, localized near +40 deg."""
    from binaural_ssl.lab.sim.render import render_source
    from binaural_ssl.lab.sim.tts import load_utterance, shipped_utterances

    mono, rate = load_utterance(shipped_utterances()[0])
    rng = np.random.default_rng(3)
    pause = np.zeros(rate, np.float32)
    ears = render_source(np.concatenate([pause, mono, pause, mono, pause]),
                         source_rate_hz=rate, azimuth_deg=40.0, sample_rate_hz=44100,
                         ego_noise_db_spl=40.0, rng=rng)
    path = tmp_path / 'talker.wav'
    write_wav(path, ears / max(1.0, float(np.max(np.abs(ears)))), 44100)
    azimuths = []
    ros_harness.probe.create_subscription(
        PoseWithCovarianceStamped, '/ssl/azimuth',
        lambda m: azimuths.append(math.degrees(2.0 * math.atan2(m.pose.pose.orientation.z,
                                                                m.pose.pose.orientation.w))),
        10)
    ssl = node_processes('ssl_node')
    ssl.wait_for_output('listening on', timeout_s=60.0)
    capture = node_processes('audio_capture_node',
                             params={'source': 'file', 'file': str(path), 'loop': True})
    capture.wait_for_output('publishing /audio/stereo', timeout_s=60.0)
    wait_for(lambda: len(azimuths) >= 6, 60.0, what='six /ssl/azimuth estimates')
    assert abs(float(np.median(azimuths)) - 40.0) < 10.0, azimuths


def test_a_missing_device_is_one_line(node_processes):
    """No such sound card: the node ends with one line naming the devices there are."""
    capture = node_processes('audio_capture_node', params={'device': 'no-such-card'})
    assert capture.wait(60.0) == 1
    lines = [line for line in capture.output().splitlines() if 'error' in line]
    assert len(lines) == 1 and 'audio_capture_node: error:' in lines[0], capture.output()


def test_a_two_second_file_arrives_whole(tmp_path, ros_harness, node_processes):
    """The file source waits for its subscriber: all 32 chunks of a 2 s file arrive, in order."""
    from binaural_ssl.audio_stream import parse_frames_label
    from binaural_ssl.nodes.topics import AUDIO, AUDIO_QOS
    from std_msgs.msg import Int16MultiArray

    path = tmp_path / 'two_s.wav'
    write_wav(path, np.full((32000, 2), 0.1), 16000)
    received = ros_harness.collect(Int16MultiArray, AUDIO, AUDIO_QOS)
    capture = node_processes('audio_capture_node',
                             params={'source': 'file', 'file': str(path)})
    capture.wait_for_output('file played', timeout_s=60.0)
    wait_for(lambda: len(received) >= 32, 5.0, what='32 chunks')
    assert 'a subscriber is matched: playing the file' in capture.output()
    firsts = [parse_frames_label(m.layout.dim[0].label) for m in received]
    assert firsts == [1024 * i for i in range(32)], firsts


def test_a_file_gone_while_looping_ends_the_node_in_one_line(tmp_path, node_processes):
    """The looped file removed: one error line naming it, exit code 1 (not a silent thread)."""
    path = tmp_path / 'gone.wav'
    write_wav(path, np.full((1600, 2), 0.1), 16000)
    capture = node_processes('audio_capture_node', params={
        'source': 'file', 'file': str(path), 'loop': True, 'wait_subscriber_s': 0.0})
    capture.wait_for_output('publishing /audio/stereo', timeout_s=60.0)
    path.unlink()
    assert capture.wait(30.0) == 1, capture.output()
    lines = [line for line in capture.output().splitlines() if 'error' in line.lower()]
    assert len(lines) == 1, capture.output()
    assert lines[0].startswith('audio_capture_node: error: the file source stopped playing: ')
    assert 'no such file' in lines[0] and 'Traceback' not in capture.output()
