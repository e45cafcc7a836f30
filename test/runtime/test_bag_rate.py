"""
The audio rate of a bag: from its metadata, given, or measured; a disagreement is one error.

Issue 36: a 48 kHz bag without the rate parameter gave 24 scattered azimuths and a sentence
accepted from garbage, as ``replay.py`` took the rate only from the package's own metadata.
The bags are written here with rosbags: ``/audio/stereo`` in 64 ms chunks, stamped at the
arrival of each chunk's last frame, plus ``/tf`` (tf2_msgs, not installed for rclpy).
"""

from pathlib import Path
import subprocess
import sys

import audio_common_test_utils as audio_common
from binaural_ssl.bag.rate import bag_audio_rate_hz
from binaural_ssl.bag.topics import jazzy_typestore
from binaural_ssl.errors import DataFormatError
import numpy as np
import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]
T0_NS = 1_000_000_000_000


def audio_bag(path: Path, *, rate_hz: int, seconds: float = 3.0, metadata_hz=None) -> Path:
    """Write a bag of ``seconds`` of silence at ``rate_hz`` (and /tf); return its path."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    store = jazzy_typestore()
    types = store.types
    chunk = int(0.064 * rate_hz)
    layout = types['std_msgs/msg/MultiArrayLayout'](dim=[
        types['std_msgs/msg/MultiArrayDimension'](label='frames', size=chunk, stride=2 * chunk),
        types['std_msgs/msg/MultiArrayDimension'](label='channels', size=2, stride=2)],
        data_offset=0)
    audio = types['std_msgs/msg/Int16MultiArray'](layout=layout,
                                                  data=np.zeros(2 * chunk, np.int16))
    tf = types['tf2_msgs/msg/TFMessage'](transforms=[])
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection('/audio/stereo', 'std_msgs/msg/Int16MultiArray',
                                     typestore=store)
        tf_conn = writer.add_connection('/tf', 'tf2_msgs/msg/TFMessage', typestore=store)
        for k in range(int(seconds / 0.064)):
            t_ns = T0_NS + (k + 1) * chunk * 1_000_000_000 // rate_hz
            writer.write(conn, t_ns, store.serialize_cdr(audio, audio.__msgtype__))
            writer.write(tf_conn, t_ns, store.serialize_cdr(tf, tf.__msgtype__))
    if metadata_hz is not None:       # as `binaural-ssl bag record` writes it
        meta_path = path / 'metadata.yaml'
        meta = yaml.safe_load(meta_path.read_text())
        meta['rosbag2_bagfile_information']['custom_data'] = {
            'binaural_ssl.sample_rate_hz': str(metadata_hz)}
        meta_path.write_text(yaml.safe_dump(meta))
    return path


@pytest.mark.parametrize('rate_hz', [16000, 44100, 48000])
def test_the_rate_is_measured_when_the_bag_does_not_say_it(tmp_path, rate_hz):
    assert bag_audio_rate_hz(audio_bag(tmp_path / 'b', rate_hz=rate_hz)) == rate_hz


def test_a_given_rate_that_the_frames_contradict_is_one_error(tmp_path):
    bag = audio_bag(tmp_path / 'b', rate_hz=48000)
    assert bag_audio_rate_hz(bag, given_hz=48000) == 48000
    with pytest.raises(DataFormatError, match=r'carries 48000 frames per second of bag time '
                                              r'\(measured over 2\.9 s\), but its rate is 16000 '
                                              r'Hz by given'):
        bag_audio_rate_hz(bag, given_hz=16000)
    lying = audio_bag(tmp_path / 'c', rate_hz=48000, metadata_hz=16000)
    with pytest.raises(DataFormatError, match=r'16000 Hz by its metadata'):
        bag_audio_rate_hz(lying)


def test_a_bag_too_short_to_measure_needs_a_given_rate(tmp_path):
    bag = audio_bag(tmp_path / 'b', rate_hz=16000, seconds=0.5)
    assert bag_audio_rate_hz(bag, given_hz=16000) == 16000
    with pytest.raises(DataFormatError, match='too short to measure its rate, and no rate is '
                                              'given'):
        bag_audio_rate_hz(bag)


def _replay(*argv):
    proc = subprocess.run([sys.executable, str(REPO / 'launch_scripts' / 'replay.py'),
                           '--dry-run', *argv], capture_output=True, text=True, timeout=120)
    return proc.returncode, proc.stdout, proc.stderr


def test_replay_passes_the_measured_rate_and_plays_the_topics_asked(tmp_path):
    """replay.py: the 48 kHz rate reaches both audio nodes; --topics reaches the player."""
    bag = audio_bag(tmp_path / 'b', rate_hz=48000)
    code, out, err = _replay('--bag', str(bag), '--topics', '/audio/stereo')
    assert code == 0, err
    lines = dict(line.split(': ', 1) for line in out.splitlines())
    for node in ('ssl_node', 'asr_bridge_node'):
        assert '-p sample_rate_hz:=48000' in lines[node]
    assert 'topics:=[/audio/stereo]' in lines['bag_player']
    code, out, err = _replay('--bag', str(bag), '--sample-rate-hz', '16000')
    assert code == 1 and err.count('\n') == 1 and 'measured over' in err, err
    code, out, err = _replay('--bag', str(bag), '--topics', '/nope')
    assert code == 1 and err.count('\n') == 1 and '/nope not in bag' in err, err


@pytest.mark.parametrize('flavor', sorted(audio_common.FLAVORS))
def test_an_audio_common_bag_gives_its_rate_by_its_messages_or_is_measured(tmp_path, flavor):
    """
    ros-drivers' AudioInfo, mgonzs13's AudioStamped info: read from the bag's own definitions.

    Issue 36: ``replay.py --audio-common`` without ``--sample-rate-hz`` fell back to 16 kHz
    on a 48 kHz bag, and the relay refused every chunk.
    """
    chunk_topic, *info_topic = audio_common.TOPICS[flavor]
    topics = {'topic': chunk_topic, 'info_topic': next(iter(info_topic), None)}
    pcm = np.zeros((3 * 48000, 2), np.int16)
    bag = audio_common.write_bag(flavor, tmp_path / 'b', pcm, rate_hz=48000, t0_ns=T0_NS,
                                 chunk_frames=3000)
    assert bag_audio_rate_hz(bag, **topics) == 48000
    short = audio_common.write_bag(flavor, tmp_path / 's', pcm[:24000], rate_hz=48000,
                                   t0_ns=T0_NS, chunk_frames=3000)
    assert bag_audio_rate_hz(short, **topics) == 48000       # declared, too short to measure
    lying = audio_common.write_bag(flavor, tmp_path / 'l', pcm, rate_hz=48000, t0_ns=T0_NS,
                                   chunk_frames=3000, declared_hz=16000)
    with pytest.raises(DataFormatError, match=rf'carries 48000 frames per second of bag time '
                                              rf'\(measured over 2\.9 s\), but its rate is 16000 '
                                              rf'Hz by its messages \({info_topic or chunk_topic}'
                                              rf'.*the relay would refuse every chunk'):
        bag_audio_rate_hz(lying, **topics)
    with pytest.raises(DataFormatError, match='16000 Hz by its messages'):
        bag_audio_rate_hz(lying, given_hz=48000, **topics)
    if flavor == 'ros_drivers':        # no AudioInfo recorded: measured
        silent = audio_common.write_bag(flavor, tmp_path / 'n', pcm, rate_hz=44100,
                                        t0_ns=T0_NS, chunk_frames=3000, info=False)
        assert bag_audio_rate_hz(silent, **topics) == 44100


def test_replay_of_audio_common_passes_the_bag_s_rate_to_every_audio_node(tmp_path):
    """replay.py --audio-common, no --sample-rate-hz: the 48 kHz of the bag reaches all three."""
    pcm = np.zeros((3 * 48000, 2), np.int16)
    bag = audio_common.write_bag('ros_drivers', tmp_path / 'b', pcm, rate_hz=48000,
                                 t0_ns=T0_NS, chunk_frames=3000)
    code, out, err = _replay('--bag', str(bag), '--audio-common', 'AudioDataStamped')
    assert code == 0, err
    lines = dict(line.split(': ', 1) for line in out.splitlines())
    for node in ('ssl_node', 'asr_bridge_node', 'audio_common_relay'):
        assert '-p sample_rate_hz:=48000' in lines[node], lines[node]
    code, out, err = _replay('--bag', str(bag), '--audio-common', 'AudioDataStamped',
                             '--topics', '/audio_stamped')       # no AudioInfo: measured
    assert code == 0, err
    lines = dict(line.split(': ', 1) for line in out.splitlines())
    assert '-p sample_rate_hz:=48000' in lines['audio_common_relay']
    assert 'wait_topics:=[/audio_stamped]' in lines['bag_player']
    code, out, err = _replay('--bag', str(bag), '--audio-common', 'AudioDataStamped',
                             '--sample-rate-hz', '16000')
    assert code == 1 and err.count('\n') == 1 and 'measured over' in err, err
