"""Bags without DDS: record a scene, read it back, metadata v9, info, and bad inputs."""

from dataclasses import dataclass
import json
import math
import os
from pathlib import Path
import shutil
import sys

from binaural_ssl.audio import to_int16
from binaural_ssl.audio_stream import parse_frames_label
from binaural_ssl.bag import bag_info, format_info, read_bag, read_raw
from binaural_ssl.cli import main as cli_main
from binaural_ssl.errors import AudioFormatError, DataFormatError, ParameterError
from binaural_ssl.lab.bag_record import record_scene
import numpy as np
import pytest
from scene_test_utils import RATE_HZ, Segment, T0_NS, TinyScene
import yaml


@pytest.fixture
def scene(rng):
    """Give the tiny scene."""
    return TinyScene(rng)


@pytest.fixture(params=['mcap', 'sqlite3'])
def bag(request, scene, tmp_path):
    """Record the tiny scene in each storage format."""
    return record_scene(scene, tmp_path / f'bag_{request.param}', storage=request.param,
                        start_time_ns=T0_NS)


def _type_hash_installed(msgtype):
    """Return the RIHS01 hash that the installed Jazzy interface package declares."""
    package, _, name = msgtype.split('/')
    path = Path(sys.prefix) / 'share' / package / 'msg' / f'{name}.json'
    return json.loads(path.read_text())['type_hashes'][0]['hash_string']


def test_metadata_is_version_9_with_type_hashes_and_qos(bag, scene):
    """metadata.yaml: version 9, hashes of the real Jazzy interfaces, QoS as v9 strings."""
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9
    assert meta['storage_identifier'] == ('mcap' if bag.name.endswith('mcap') else 'sqlite3')
    frames = scene.audio.shape[0]
    expected_counts = {'/audio/stereo': math.ceil(frames / 1024),
                       '/joint_states': int(2.5 * 50) + 1,
                       '/scene/source_azimuth': 2, '/scene/utterance': 2}
    topics = {t['topic_metadata']['name']: t for t in meta['topics_with_message_count']}
    assert {name: t['message_count'] for name, t in topics.items()} == expected_counts
    assert meta['message_count'] == sum(expected_counts.values())
    for name, topic in topics.items():
        md = topic['topic_metadata']
        assert md['serialization_format'] == 'cdr'
        assert md['type_description_hash'] == _type_hash_installed(md['type'])
        (profile,) = md['offered_qos_profiles']
        assert profile['history'] == 'keep_last'
        # Ground truth latched as the virtual room offers it (TRUTH_QOS), the rest volatile.
        latched = name.startswith('/scene/')
        assert profile['durability'] == ('transient_local' if latched else 'volatile')
        assert not latched or profile['depth'] == 20
        assert profile['reliability'] == ('best_effort' if name == '/audio/stereo'
                                          else 'reliable')
        assert profile['deadline'] == {'sec': 9223372036, 'nsec': 854775807}
    assert meta['starting_time']['nanoseconds_since_epoch'] == T0_NS
    assert meta['duration']['nanoseconds'] == 2_500_000_000
    assert meta['custom_data']['binaural_ssl.sample_rate_hz'] == str(RATE_HZ)


def test_mcap_channels_carry_qos_and_type_hash(scene, tmp_path):
    """The mcap channels hold offered_qos_profiles and topic_type_hash, as Jazzy writes."""
    path = record_scene(scene, tmp_path / 'b', start_time_ns=T0_NS)
    data = (path / 'b.mcap').read_bytes()
    # Each of the 4 channels is written twice: in the data chunk and in the summary section.
    assert data.count(b'topic_type_hash') == 8
    assert data.count(b'offered_qos_profiles') >= 8  # + the embedded metadata copy
    assert _type_hash_installed('std_msgs/msg/Int16MultiArray').encode() in data


def test_audio_round_trip_is_bit_identical(bag, scene):
    """Concatenated /audio/stereo equals the scene's int16 audio; layout as docs/interfaces.md."""
    chunks = []
    for topic, stamp, msg in read_bag(bag, topics=['/audio/stereo']):
        frames, channels = msg.layout.dim
        assert channels.label == 'channels'      # frames carries the frame counter:
        assert parse_frames_label(frames.label) == sum(c.shape[0] for c in chunks)
        assert (channels.size, channels.stride, frames.stride) == (2, 2, 2 * frames.size)
        chunks.append(np.asarray(msg.data, dtype=np.int16).reshape(frames.size, 2))
    assert [c.shape[0] for c in chunks[:-1]] == [1024] * (len(chunks) - 1)
    np.testing.assert_array_equal(np.concatenate(chunks), to_int16(scene.audio))


def test_rclpy_reads_the_recorded_bytes(bag, scene):
    """Check that rclpy's own deserializer and the package's converter accept the recorded CDR."""
    from binaural_ssl.nodes.conversions import msg_to_stereo
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Int16MultiArray
    chunks = [msg_to_stereo(deserialize_message(data, Int16MultiArray))
              for _, _, _, data in read_raw(bag, topics=['/audio/stereo'])]
    np.testing.assert_array_equal(np.concatenate(chunks), to_int16(scene.audio))


def test_timestamps_and_ground_truth(bag, scene):
    """Audio at chunk ends, joint states at 50 Hz with the head yaw, truth at segment starts."""
    messages = list(read_bag(bag))
    stamps = [s for _, s, _ in messages]
    assert stamps == sorted(stamps)
    audio = [s for t, s, _ in messages if t == '/audio/stereo']
    frames = scene.audio.shape[0]
    ends = [min((k + 1) * 1024, frames) for k in range(len(audio))]
    assert audio == [T0_NS + round(e * 1e9 / RATE_HZ) for e in ends]
    joints = [(s, m) for t, s, m in messages if t == '/joint_states']
    for k, (stamp, msg) in enumerate(joints):
        assert stamp == T0_NS + k * 20_000_000
        assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == stamp
        assert list(msg.name) == ['neck_yaw']
        assert msg.position[0] == pytest.approx(math.radians(scene.head_yaw_deg(k / 50)))
        assert msg.velocity[0] == pytest.approx(math.radians(20.0))
    truth = [(t, s, m.data) for t, s, m in messages if t.startswith('/scene/')]
    assert truth == [
        ('/scene/source_azimuth', T0_NS + 250_000_000, pytest.approx(math.radians(30.0))),
        ('/scene/utterance', T0_NS + 250_000_000, 'turn to me'),
        ('/scene/source_azimuth', T0_NS + 1_500_000_000, pytest.approx(math.radians(160.0))),
        ('/scene/utterance', T0_NS + 1_500_000_000, 'look at the door'),
    ]


@dataclass
class MovingSegment(Segment):
    """A segment whose talker moves linearly (as binaural_ssl.lab.sim.scene.Segment)."""

    end_world_azimuth_deg: float = 0.0

    def world_azimuth_at(self, t_s):
        """Return the azimuth (deg) at ``t_s``, linear from start to end."""
        f = min(max((t_s - self.start_s) / (self.end_s - self.start_s), 0.0), 1.0)
        return self.world_azimuth_deg + f * (self.end_world_azimuth_deg - self.world_azimuth_deg)


def test_moving_talker_truth_every_100_ms(scene, tmp_path):
    """A moving talker's azimuth is recorded every 0.1 s while it speaks (into a new folder)."""
    scene.segments = [MovingSegment(0.5, 1.0, 40.0, 'come here', end_world_azimuth_deg=-10.0)]
    path = record_scene(scene, tmp_path / 'out' / 'bags' / 'moving', start_time_ns=T0_NS)
    truth = [(s, m.data) for _, s, m in read_bag(path, topics=['/scene/source_azimuth'])]
    assert [s - T0_NS for s, _ in truth] == [500_000_000 + k * 100_000_000 for k in range(6)]
    assert [v for _, v in truth] == pytest.approx(
        [math.radians(40.0 - 10.0 * k) for k in range(6)])


def test_record_cli_renders_a_scene_yaml(capsys, repo_root, tmp_path):
    """Record the shipped turning-head scene with the real simulator (sqlite3 storage)."""
    pytest.importorskip('binaural_ssl.lab.sim.scene')
    scene_file = repo_root / 'config' / 'scenes' / 'turning_head.yaml'
    scene = yaml.safe_load(scene_file.read_text())
    code, out, err = _cli(capsys, 'bag', 'record', str(scene_file), '-o',
                          str(tmp_path / 'th'), '--storage', 'sqlite3')
    assert code == 0, err
    info = bag_info(tmp_path / 'th')
    counts = {t['name']: t['count'] for t in info['topics']}
    assert info['storage'] == 'sqlite3' and info['version'] == 9
    assert counts['/scene/utterance'] == len(scene['utterances'])
    assert counts['/joint_states'] == int(info['duration_s'] * 50 + 1e-6) + 1
    assert counts['/audio/stereo'] >= info['duration_s'] * RATE_HZ / 1024
    assert 'Storage id:        sqlite3' in out


def test_bag_info_summarises(bag):
    """bag_info gives duration, counts, types, storage; format_info names every topic."""
    info = bag_info(bag)
    assert info['duration_s'] == pytest.approx(2.5)
    assert info['version'] == 9
    assert info['message_count'] == 40 + 126 + 2 + 2  # 40000 frames / 1024 -> 40 chunks
    by_name = {t['name']: t for t in info['topics']}
    assert by_name['/audio/stereo']['type'] == 'std_msgs/msg/Int16MultiArray'
    assert by_name['/audio/stereo']['qos'] == 'best_effort/volatile/keep_last 5'
    assert all(t['known_type'] for t in info['topics'])
    text = format_info(info)
    for name in by_name:
        assert name in text
    assert info['size_bytes'] > scene_bytes(2.5)


def scene_bytes(seconds):
    """Return the bytes of the raw int16 stereo audio of ``seconds``."""
    return int(seconds * RATE_HZ) * 4


def test_record_rejects_bad_input(scene, tmp_path):
    """Existing output, bad storage/chunk, NaN or mono audio, bad segment: clear errors."""
    (tmp_path / 'exists').mkdir()
    with pytest.raises(ParameterError, match='exists already'):
        record_scene(scene, tmp_path / 'exists')
    with pytest.raises(ParameterError, match='storage must be one of'):
        record_scene(scene, tmp_path / 'a', storage='rosbag1')
    with pytest.raises(ParameterError, match='chunk_frames must be .* between 16 and 65536'):
        record_scene(scene, tmp_path / 'b', chunk_frames=8)
    scene.audio[10, 0] = np.nan
    with pytest.raises(AudioFormatError, match='NaN|finite'):
        record_scene(scene, tmp_path / 'c')
    scene.audio = np.zeros((1000, 1), np.float32)
    with pytest.raises(AudioFormatError, match=r'shape \(frames, 2\)'):
        record_scene(scene, tmp_path / 'd')
    scene.audio = np.zeros((1000, 2), np.float32)
    scene.segments = [Segment(0.5, 0.2, 0.0, 'backwards')]
    with pytest.raises(DataFormatError, match='start_s <= end_s'):
        record_scene(scene, tmp_path / 'e')
    assert sorted(p.name for p in tmp_path.iterdir()) == ['exists']  # nothing half-written


@pytest.fixture
def bad_bags(tmp_path, scene):
    """Make a set of broken or foreign bags next to one good mcap bag."""
    good = record_scene(scene, tmp_path / 'good', start_time_ns=T0_NS)
    bags = {'good': good}
    truncated = tmp_path / 'truncated'
    shutil.copytree(good, truncated)
    mcap = truncated / 'good.mcap'
    os.truncate(mcap, mcap.stat().st_size // 2)
    bags['truncated'] = truncated
    no_meta = tmp_path / 'no_meta'
    no_meta.mkdir()
    shutil.copy(good / 'good.mcap', no_meta / 'no_meta.mcap')
    bags['no_meta'] = no_meta
    rnd = tmp_path / 'random.bin'
    rnd.write_bytes(np.random.default_rng(1).bytes(4000))
    bags['random'] = rnd
    garbage = tmp_path / 'garbage'
    garbage.mkdir()
    (garbage / 'garbage.mcap').write_bytes(np.random.default_rng(2).bytes(4000))
    shutil.copy(good / 'metadata.yaml', garbage / 'metadata.yaml')
    bags['garbage'] = garbage
    bags['missing'] = tmp_path / 'does_not_exist'
    bags['foreign'] = _foreign_bag(tmp_path / 'foreign')
    fifo = tmp_path / 'fifo.mcap'
    os.mkfifo(fifo)
    bags['fifo'] = fifo
    fifo_inside = tmp_path / 'fifo_inside'
    fifo_inside.mkdir()
    shutil.copy(good / 'metadata.yaml', fifo_inside / 'metadata.yaml')
    os.mkfifo(fifo_inside / 'good.mcap')
    bags['fifo_inside'] = fifo_inside
    laughs = tmp_path / 'laughs'
    shutil.copytree(good, laughs)
    bomb = 'a0: &a0 [lol, lol, lol, lol, lol, lol, lol, lol, lol]\n' + ''.join(
        f'a{k}: &a{k} [' + ', '.join([f'*a{k - 1}'] * 9) + ']\n' for k in range(1, 10))
    meta = (laughs / 'metadata.yaml').read_text()
    (laughs / 'metadata.yaml').write_text(meta.replace(
        'rosbag2_bagfile_information:', 'rosbag2_bagfile_information:\n  custom_data:\n' +
        ''.join(f'    {line}\n' for line in bomb.splitlines()) + '  _x: 0', 1))
    bags['laughs'] = laughs
    return bags


def _foreign_bag(path):
    """Write an mcap bag whose only topic has a type that no installed package defines."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection('/lidar/blob', 'acme_msgs/msg/Blob', msgdef='int32 x\n',
                                     rihs01='RIHS01_' + '0' * 64)
        writer.write(conn, T0_NS, b'\x00\x01\x00\x00\x07\x00\x00\x00')
    return path


def _cli(capsys, *argv):
    """Run the binaural-ssl CLI in-process; return (exit code, stdout, stderr)."""
    code = cli_main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize('which,message', [
    ('truncated', 'damaged, truncated or not a rosbag2'),
    ('no_meta', 'no metadata.yaml'),
    ('random', 'is not a rosbag2'),
    ('garbage', 'damaged, truncated or not a rosbag2'),
    ('missing', 'no bag at'),
    ('fifo', 'is not a regular file (a FIFO or a device?)'),
    ('fifo_inside', 'is not a regular file (a FIFO or a device?)'),
])
@pytest.mark.parametrize('command', ['info', 'play'])
def test_bad_bags_give_one_line_errors(capsys, bad_bags, which, message, command):
    """Every broken bag: one line on stderr naming the problem, exit 1, for info and play."""
    code, out, err = _cli(capsys, 'bag', command, str(bad_bags[which]))
    assert code == 1
    assert err.count('\n') == 1 and message in err, err
    assert 'Traceback' not in err


@pytest.mark.timeout(60)
def test_a_billion_laughs_in_the_metadata_is_one_line(capsys, bad_bags):
    """YAML aliases in metadata.yaml (rosbag2 writes none) are refused, not expanded."""
    for argv in (['bag', 'info', str(bad_bags['laughs'])],
                 ['bag', 'info', '--json', str(bad_bags['laughs'])]):
        code, out, err = _cli(capsys, *argv)
        assert code == 1 and err.count('\n') == 1, err
        assert 'YAML aliases (*name) are not allowed' in err


def _with_custom_data(good, path, value):
    """Copy a bag with ``value`` (YAML text) as its metadata's custom_data."""
    shutil.copytree(good, path)
    meta = (path / 'metadata.yaml').read_text()
    meta = '\n'.join(line for line in meta.splitlines() if 'custom_data' not in line)
    (path / 'metadata.yaml').write_text(meta.replace(
        'rosbag2_bagfile_information:', f'rosbag2_bagfile_information:\n  custom_data: {value}',
        1))
    return path


@pytest.mark.timeout(60)
@pytest.mark.parametrize('command', ['info', 'play'])
def test_too_deep_or_too_large_metadata_is_one_line(capsys, bad_bags, tmp_path, command):
    """
    Metadata nested 50,000 deep or larger than 1 MiB (issue 35): one line, in bounded time.

    ``bag info`` printed a 2,999-line RecursionError on the first and took 26 s on 16 MB.
    """
    deep = _with_custom_data(bad_bags['good'], tmp_path / 'deep',
                             '{k: ' + '[' * 50000 + ']' * 50000 + '}')
    code, out, err = _cli(capsys, 'bag', command, str(deep))
    assert code == 1 and err.count('\n') == 1, err[-500:]
    assert 'nested deeper than 32 levels' in err
    huge = _with_custom_data(bad_bags['good'], tmp_path / 'huge', '{k: ' + 'x' * (2 << 20) + '}')
    code, out, err = _cli(capsys, 'bag', command, str(huge))
    assert code == 1 and err.count('\n') == 1, err[-500:]
    assert 'more than the 1048576 a rosbag2 writes' in err


def test_foreign_types_info_works_play_refuses(capsys, bad_bags):
    """A bag with nothing but an unknown type: info summarises it, play has nothing to play."""
    code, out, err = _cli(capsys, 'bag', 'info', str(bad_bags['foreign']))
    assert code == 0, err
    assert 'acme_msgs/msg/Blob' in out and 'not in ROS 2 Jazzy' in out
    code, out, err = _cli(capsys, 'bag', 'play', str(bad_bags['foreign']))
    assert code == 1 and err.count('\n') == 1
    assert 'acme_msgs/msg/Blob' in err and 'not installed' in err
    with pytest.raises(DataFormatError, match='not in ROS 2 Jazzy'):
        list(read_bag(bad_bags['foreign']))


@pytest.mark.parametrize('argv,message', [
    (['--rate', '0'], '--rate must be between 0.01 and 100'),
    (['--rate', '1000'], '--rate must be between 0.01 and 100'),
    (['--topics', '/not/there'], '/not/there not in bag'),
    (['--wait-for-subscribers', '-1'], '--wait-for-subscribers must be between 0 and 100'),
    (['--wait-timeout-s', '-2'], '--wait-timeout-s must be between 0 and 3600 s, got -2'),
    (['--clock-rate-hz', '5000'], '--clock-rate-hz must be between 0 and 1000'),
])
def test_bad_play_options_give_one_line_errors(capsys, bad_bags, argv, message):
    """Out-of-range options to play: one line, exit 1, before rclpy starts."""
    code, out, err = _cli(capsys, 'bag', 'play', str(bad_bags['good']), *argv)
    assert code == 1 and err.count('\n') == 1 and message in err, err


def test_record_cli_bad_inputs(capsys, tmp_path, bad_bags):
    """record: a missing scene file, a bad chunk size, an existing output: one line, exit 1."""
    code, _, err = _cli(capsys, 'bag', 'record', str(tmp_path / 'nope.yaml'), '-o',
                        str(tmp_path / 'out'))
    assert code == 1 and err.count('\n') == 1 and 'nope.yaml' in err
    scene_file = tmp_path / 'scene.yaml'
    scene_file.write_text('segments: []\n')
    code, _, err = _cli(capsys, 'bag', 'record', str(scene_file), '-o',
                        str(bad_bags['good']))
    assert code == 1 and err.count('\n') == 1 and 'exists already' in err
    code, _, err = _cli(capsys, 'bag', 'record', str(scene_file), '-o',
                        str(tmp_path / 'x'), '--chunk-frames', '3')
    assert code == 1 and err.count('\n') == 1 and 'chunk_frames' in err


def test_info_cli_prints_summary_and_json(capsys, bad_bags):
    """Print the table with info, or JSON with --json."""
    code, out, err = _cli(capsys, 'bag', 'info', str(bad_bags['good']))
    assert code == 0 and '/audio/stereo' in out and 'metadata version 9' in out
    code, out, err = _cli(capsys, 'bag', 'info', '--json', str(bad_bags['good']))
    assert code == 0
    assert json.loads(out)['topics'][0]['name'] == '/audio/stereo'
