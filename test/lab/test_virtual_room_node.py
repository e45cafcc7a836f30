"""virtual_room_node in-process: playlist, chunks, ground truth, head yaw (fake renderer)."""

import math

from binaural_ssl.errors import ParameterError
from binaural_ssl.lab.virtual_room_node import build_playlist, Source, VirtualRoomNode
from binaural_ssl.nodes.conversions import msg_to_stereo
import numpy as np
import pytest
from rclpy.parameter import Parameter
from ros_test_utils import wait_until
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Int16MultiArray, String

pytestmark = pytest.mark.ros

SOURCES = [Source(f'sentence {i}', 'kal', np.full(1600, 0.1, np.float32), 16000)
           for i in range(5)]


class FakeRenderer:
    """Play one source at a time; the left channel encodes (world azimuth - yaw) / 360."""

    def __init__(self, **kwargs):
        self.kwargs = kwargs
        self.remaining = 0
        self.azimuth_deg = None
        self.played = []
        self.yaws = []

    @property
    def busy(self):
        """Return True while a source is playing."""
        return self.remaining > 0

    def play(self, mono, *, source_rate_hz, world_azimuth_deg, speech_db_spl):
        """Start a source."""
        self.remaining = mono.size
        self.azimuth_deg = world_azimuth_deg
        self.played.append(world_azimuth_deg)

    def render(self, n_frames, *, head_yaw_deg):
        """Return (n_frames, 2): left = relative azimuth / 360 while playing, else 0."""
        self.yaws.append(head_yaw_deg)
        out = np.zeros((n_frames, 2), np.float32)
        if self.remaining > 0:
            out[:, 0] = (self.azimuth_deg - head_yaw_deg) / 360.0
            self.remaining -= n_frames
        return out


def test_playlist_follows_the_speaker_sequence_and_is_seeded():
    """Two sentences per loudspeaker in sequence, sentences cycle, same seed same order."""
    speakers = [-90.0, 0.0, 90.0]
    a = build_playlist(SOURCES, loudspeakers_deg=speakers, speaker_sequence=[1, 2, 0],
                       utterances_per_speaker=2, rng=np.random.default_rng(3))
    b = build_playlist(SOURCES, loudspeakers_deg=speakers, speaker_sequence=[1, 2, 0],
                       utterances_per_speaker=2, rng=np.random.default_rng(3))
    assert [i.world_azimuth_deg for i in a] == [0.0, 0.0, 90.0, 90.0, -90.0, -90.0]
    assert [i.source.text for i in a] == [i.source.text for i in b]
    assert len({i.source.text for i in a[:5]}) == 5          # no repeat before all are used
    with pytest.raises(ParameterError, match='between 0 and 2'):
        build_playlist(SOURCES, loudspeakers_deg=speakers, speaker_sequence=[3],
                       utterances_per_speaker=1, rng=np.random.default_rng(0))
    with pytest.raises(ParameterError, match='at least one utterance'):
        build_playlist([], loudspeakers_deg=speakers, speaker_sequence=[0],
                       utterances_per_speaker=1, rng=np.random.default_rng(0))


def test_node_publishes_chunks_truth_and_follows_the_head_yaw(ros):
    """Chunks of chunk_frames; utterances in order with their azimuth; yaw from joints."""
    renderers = []

    def factory(**kwargs):
        renderers.append(FakeRenderer(**kwargs))
        return renderers[-1]

    overrides = [('speaker_sequence', [4, 8]), ('utterances_per_speaker', 1),
                 ('speed', 5.0), ('start_delay_s', 0.1), ('gap_s', 0.1), ('chunk_frames', 512),
                 ('min_subscribers', 1)]   # starts when the probe listens (after the yaw)
    node = ros.add(VirtualRoomNode(
        renderer_factory=factory, source_loader=lambda sentences, voices: SOURCES,
        context=ros.context, parameter_overrides=[Parameter(n, value=v) for n, v in overrides]))
    joint_pub = ros.publisher(JointState, '/joint_states')
    joint_pub.publish(JointState(name=['neck_yaw'], position=[math.radians(-30.0)]))
    assert wait_until(lambda: node.joint_states == 1)
    audio = ros.collect(Int16MultiArray, '/audio/stereo')
    truth = ros.collect(Float64, '/scene/source_azimuth')
    utterances = ros.collect(String, '/scene/utterance')
    assert wait_until(lambda: node.finished and len(utterances) == 2, timeout_s=20.0)
    assert renderers[0].played == [-30.0, 30.0]               # PAPER_AZIMUTHS_DEG[4], [8]
    assert [u.data for u in utterances] == [i.source.text for i in node.playlist]
    assert wait_until(lambda: len(truth) >= 2)
    assert {round(math.degrees(t.data)) for t in truth} == {-30, 30}
    frames = [msg_to_stereo(m) for m in audio]
    assert all(f.shape == (512, 2) for f in frames)
    left = np.concatenate([f[:, 0] for f in frames]).astype(np.float64) / 32768.0
    # Rendered relative to the head at -30 deg: the speakers at -30 and +30 give 0 and 60 deg.
    assert np.any(np.isclose(left, 60.0 / 360.0, atol=1e-3))
    assert renderers[0].yaws and all(y == pytest.approx(-30.0) for y in renderers[0].yaws)


def test_a_looped_playlist_counts_every_utterance_started(ros):
    """
    With ``loop`` the closing summary counts what was started over all loops (issue 35).

    It said "3/10 utterances started" after 203.
    """
    renderers = []

    def factory(**kwargs):
        renderers.append(FakeRenderer(**kwargs))
        return renderers[-1]

    overrides = [('speaker_sequence', [4, 8]), ('utterances_per_speaker', 1), ('loop', True),
                 ('speed', 10.0), ('start_delay_s', 0.0), ('gap_s', 0.05),
                 ('chunk_frames', 512), ('min_subscribers', 1)]
    node = ros.add(VirtualRoomNode(
        renderer_factory=factory, source_loader=lambda sentences, voices: SOURCES,
        context=ros.context, parameter_overrides=[Parameter(n, value=v) for n, v in overrides]))
    ros.collect(Int16MultiArray, '/audio/stereo')     # min_subscribers: the room starts
    assert wait_until(lambda: len(renderers[0].played) >= 5, timeout_s=30.0)
    logged = []
    node.get_logger().info = lambda text, **kwargs: logged.append(text)
    ros.executor.remove_node(node)
    ros.nodes.remove(node)
    node.destroy_node()
    started = len(renderers[0].played)
    assert not node.finished
    assert logged[-1].endswith(f'{started} utterances started (2 in the playlist, looped '
                               f'{(started - 1) // 2} times)'), logged[-1]


def test_bad_loudspeaker_index_fails_at_start_up(ros):
    """An index beyond the loudspeakers is a one-line ParameterError."""
    with pytest.raises(ParameterError, match='speaker_sequence index'):
        VirtualRoomNode(renderer_factory=FakeRenderer,
                        source_loader=lambda sentences, voices: SOURCES, context=ros.context,
                        parameter_overrides=[Parameter('speaker_sequence', value=[13])])


def _left_over_right_db(audio):
    power = np.mean(np.asarray(audio, np.float64) ** 2, axis=0)
    return 10 * np.log10(power[0] / power[1])


def test_noise_source_is_heard_from_its_side_and_nan_changes_nothing(ros):
    """The real renderer: a source on the left is louder at the left ear; NaN = no source."""
    from binaural_ssl.lab.virtual_room_node import default_renderer_factory

    common = [('rt60_s', 0.0), ('ego_noise_db_spl', 0.0), ('start_delay_s', 5.0),
              ('chunk_frames', 1024)]

    voiced = [Source(f'noise {i}', 'kal', np.random.default_rng(i).normal(
        0.0, 0.1, 16000).astype(np.float32), 16000) for i in range(3)]

    def node(extra):
        return VirtualRoomNode(source_loader=lambda sentences, voices: voiced,
                               context=ros.context, parameter_overrides=[
                                   Parameter(n, value=v) for n, v in common + extra])

    silent = node([])
    reference = default_renderer_factory(sample_rate_hz=16000, rt60_s=0.0,
                                         ego_noise_db_spl=None, head='kemar',
                                         rng=np.random.default_rng(1))
    try:
        for _ in range(3):                       # the start delay: the room's own output only
            expected = reference.render(1024, head_yaw_deg=0.0)
            np.testing.assert_array_equal(silent.step(), expected)
        assert not np.any(expected)
    finally:
        silent.destroy_node()
    left = node([('noise_source_azimuth_deg', 90.0), ('noise_source_db_spl', 60.0)])
    try:
        audio = np.concatenate([left.step() for _ in range(12)])[4096:]
        assert _left_over_right_db(audio) > 6.0
        left.head_yaw_rad = math.radians(90.0)     # the head turns to face it
        audio = np.concatenate([left.step() for _ in range(12)])[4096:]
        assert abs(_left_over_right_db(audio)) < 3.0
    finally:
        left.destroy_node()
    with pytest.raises(ParameterError, match='noise_source_azimuth_deg'):
        node([('noise_source_azimuth_deg', 200.0)])
