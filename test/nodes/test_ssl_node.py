"""ssl_node in-process: messages, stamps, resampling, drops, parameters (fake localizer)."""

from dataclasses import dataclass
import math

from binaural_ssl.errors import ParameterError
from binaural_ssl.nodes.conversions import azimuth_of_pose, stereo_to_msg
from binaural_ssl.nodes.ssl_node import parse_posterior_label, posterior_label, SslNode
from geometry_msgs.msg import PoseWithCovarianceStamped
import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from ros_test_utils import wait_until
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float32MultiArray, Int16MultiArray
from visualization_msgs.msg import Marker

pytestmark = pytest.mark.ros
BINS_DEG = np.arange(-90.0, 91.0, 15.0)


@dataclass
class FakeEstimate:
    """The fields of the core's Estimate the node reads."""

    t_end_s: float
    azimuth_deg: float
    confidence: float
    variance_deg2: float
    posterior: np.ndarray
    active: bool
    front_back_ambiguous: bool = False
    noise: bool = False


class FakeLocalizer:
    """Emit one estimate per hop at a fixed azimuth; active when the window's RMS > 0.01."""

    def __init__(self, *, window_s, hop_s, azimuth_deg=30.0, sample_rate_hz=16000,
                 noise_every=0):
        if window_s > 1.0:
            raise ParameterError(f'window_s must be between 0.05 and 1.0 s, got {window_s}')
        self.sample_rate_hz = sample_rate_hz
        self.bin_centres_deg = BINS_DEG
        self.window = int(window_s * sample_rate_hz)
        self.hop = int(hop_s * sample_rate_hz)
        self.azimuth_deg = azimuth_deg
        self.noise_every = noise_every
        self.resets = 0
        self.frames_seen = 0
        self.reset()

    def reset(self):
        """Forget the stream."""
        self.buffer = np.zeros((0, 2), np.float32)
        self.consumed = 0
        self.resets += 1

    def process(self, chunk):
        """Return the estimates of the windows completed by ``chunk``."""
        assert chunk.dtype == np.float32 and chunk.shape[1] == 2
        self.frames_seen += chunk.shape[0]
        self.buffer = np.concatenate([self.buffer, chunk])
        out = []
        while self.buffer.shape[0] >= self.window:
            rms = float(np.sqrt(np.mean(self.buffer[:self.window] ** 2)))
            posterior = np.exp(-0.5 * ((BINS_DEG - self.azimuth_deg) / 10.0) ** 2)
            out.append(FakeEstimate(
                t_end_s=(self.consumed + self.window) / self.sample_rate_hz,
                azimuth_deg=self.azimuth_deg, confidence=0.8, variance_deg2=25.0,
                posterior=posterior * 3.0, active=rms > 0.01,
                noise=bool(self.noise_every) and 0.0 < rms <= 0.01))
            self.buffer = self.buffer[self.hop:]
            self.consumed += self.hop
        return out


def make_node(ros, *, overrides=(), azimuth_deg=30.0, model_rate_hz=16000):
    """Start an SslNode with a FakeLocalizer; return (node, list of fakes built)."""
    built = []

    def factory(*, model_path, window_s, hop_s, activity_db, tracking, noise_every,
                channel_snr_db):
        fake = FakeLocalizer(window_s=window_s, hop_s=hop_s, azimuth_deg=azimuth_deg,
                             sample_rate_hz=model_rate_hz, noise_every=noise_every)
        built.append(fake)
        return fake

    params = [Parameter(name, value=value) for name, value in overrides]
    node = ros.add(SslNode(localizer_factory=factory, context=ros.context,
                           parameter_overrides=params))
    return node, built


def audio_publisher(ros):
    """Return a publisher of /audio/stereo on the probe, once the node has subscribed."""
    return ros.publisher(Int16MultiArray, '/audio/stereo', 50)


def tone(frames, *, rate=16000, amplitude=0.3):
    """Return a (frames, 2) 500 Hz stereo tone."""
    t = np.arange(frames) / rate
    mono = amplitude * np.sin(2 * np.pi * 500.0 * t)
    return np.stack([mono, 0.8 * mono], axis=1).astype(np.float32)


def test_posterior_label_round_trip():
    """Bin centres survive the label encoding."""
    np.testing.assert_allclose(parse_posterior_label(posterior_label(BINS_DEG)), BINS_DEG)


def test_publishes_pose_posterior_and_stamp_from_the_audio_clock(ros):
    """Sim time from 100 s: windows are stamped anchor + t_end, orientation = yaw about z."""
    node, built = make_node(ros, overrides=[('use_sim_time', True)], azimuth_deg=30.0)
    clock_pub = ros.publisher(Clock, '/clock')
    poses = ros.collect(PoseWithCovarianceStamped, '/ssl/azimuth')
    posteriors = ros.collect(Float32MultiArray, '/ssl/posterior')
    pub = audio_publisher(ros)
    audio = tone(16000)                          # 1 s: windows end at 0.5, 0.75, 1.0 s
    for k, start in enumerate(range(0, 16000, 1000)):
        # Each 62.5 ms chunk arrives as it ends: the sim clock at 100 s + its end.
        now_ns = 100 * 10 ** 9 + (k + 1) * 62_500_000
        clock_pub.publish(Clock(clock=rclpy.time.Time(nanoseconds=now_ns).to_msg()))
        assert wait_until(lambda: node.get_clock().now().nanoseconds == now_ns)
        pub.publish(stereo_to_msg(audio[start:start + 1000]))
        assert wait_until(lambda: node.chunks == k + 1)
    assert wait_until(lambda: len(poses) == 3 and len(posteriors) == 3)
    stamps = [p.header.stamp.sec + p.header.stamp.nanosec * 1e-9 for p in poses]
    anchor = 100.0                               # the first chunk's start
    np.testing.assert_allclose(stamps, [anchor + 0.5, anchor + 0.75, anchor + 1.0], atol=1e-6)
    assert node._input.clock.pulled_back_s == 0.0
    pose = poses[0]
    assert pose.header.frame_id == 'head_link'
    q = pose.pose.pose.orientation
    assert math.degrees(2 * math.atan2(q.z, q.w)) == pytest.approx(30.0)
    assert pose.pose.covariance[35] == pytest.approx(25.0 * (math.pi / 180) ** 2)
    posterior = np.asarray(posteriors[0].data)
    assert posterior.sum() == pytest.approx(1.0, abs=1e-5)
    np.testing.assert_allclose(parse_posterior_label(posteriors[0].layout.dim[0].label),
                               BINS_DEG)
    assert BINS_DEG[int(np.argmax(posterior))] == 30.0

    # A jump of the clock (a gap in the audio) re-anchors and resets the localizer; the
    # second second of audio then arrives at once, at 200 s: it began at 199 s, and its
    # windows are stamped so (once the burst is over), none after it arrived.
    resets = built[-1].resets
    clock_pub.publish(Clock(clock=rclpy.time.Time(seconds=200).to_msg()))
    assert wait_until(lambda: node.get_clock().now().nanoseconds == 200 * 10 ** 9)
    for start in range(0, 16000, 1000):
        pub.publish(stereo_to_msg(audio[start:start + 1000]))
    assert wait_until(lambda: len(poses) == 6)
    assert node.gaps == 1 and built[-1].resets == resets + 1
    second = [p.header.stamp.sec + p.header.stamp.nanosec * 1e-9 for p in poses[3:]]
    np.testing.assert_allclose(second, [199.5, 199.75, 200.0], atol=1e-6)
    assert node._input.clock.pulled_back_s == pytest.approx(1.0 - 1000 / 16000, abs=1e-6)


def test_silence_is_not_published(ros):
    """Windows without sound give no /ssl/azimuth message."""
    node, _ = make_node(ros)
    poses = ros.collect(PoseWithCovarianceStamped, '/ssl/azimuth')
    pub = audio_publisher(ros)
    for _ in range(16):
        pub.publish(stereo_to_msg(np.zeros((1024, 2), np.int16)))
    assert wait_until(lambda: node.windows >= 3)
    assert node.published == 0 and poses == []


def test_malformed_messages_are_counted_and_dropped(ros):
    """Wrong layout, wrong length, mono and empty messages are dropped; audio still works."""
    node, _ = make_node(ros)
    poses = ros.collect(PoseWithCovarianceStamped, '/ssl/azimuth')
    pub = audio_publisher(ros)
    bad = []
    msg = stereo_to_msg(np.zeros((100, 2), np.int16))
    msg.data = msg.data[:-1]
    bad.append(msg)
    msg = stereo_to_msg(np.zeros((100, 2), np.int16))
    msg.layout.dim[1].size = 1
    bad.append(msg)
    msg = stereo_to_msg(np.zeros((100, 2), np.int16))
    msg.layout.dim = msg.layout.dim[:1]
    bad.append(msg)
    bad.append(Int16MultiArray())
    bad.append(stereo_to_msg(np.zeros((0, 2), np.int16)))
    for msg in bad:
        pub.publish(msg)
    assert wait_until(lambda: node.dropped_malformed == len(bad))
    audio = tone(16000)
    for start in range(0, 16000, 1024):
        pub.publish(stereo_to_msg(audio[start:start + 1024]))
    assert wait_until(lambda: len(poses) == 3)
    assert node.dropped_malformed == len(bad)


def test_other_topic_rate_is_resampled_to_the_model_rate(ros):
    """A 48 kHz topic reaches a 16 kHz model as 16 kHz frames, with the same windows."""
    node, built = make_node(ros, overrides=[('sample_rate_hz', 48000)])
    poses = ros.collect(PoseWithCovarianceStamped, '/ssl/azimuth')
    pub = audio_publisher(ros)
    audio = tone(52800, rate=48000)             # 1.1 s: windows end at 0.5, 0.75, 1.0 s
    for start in range(0, 52800, 3000):
        pub.publish(stereo_to_msg(audio[start:start + 3000]))
    assert wait_until(lambda: len(poses) == 3)
    assert wait_until(lambda: 17600 - 20 < built[-1].frames_seen <= 17600)


def test_parameters_are_validated_by_the_core(ros):
    """A value the core rejects is refused with its message; read-only rate stays."""
    node, built = make_node(ros)
    result = node.set_parameters([Parameter('window_s', value=1.5)])[0]
    assert not result.successful and 'window_s must be between' in result.reason
    assert node.get_parameter('window_s').value == 0.5
    pub = audio_publisher(ros)
    pub.publish(stereo_to_msg(np.zeros((1024, 2), np.int16)))
    assert wait_until(lambda: node.chunks == 1 and built[-1].frames_seen == 1024)
    result = node.set_parameters([Parameter('hop_s', value=0.1)])[0]
    assert result.successful and built[-1].hop == 1600
    pub.publish(stereo_to_msg(np.zeros((1024, 2), np.int16)))    # the rebuilt localizer's
    assert wait_until(lambda: node.chunks == 2 and built[-1].frames_seen == 1024)   # stream
    assert node.gaps == 0 and '0 gaps' in node.summary()          # is not a gap
    result = node.set_parameters([Parameter('sample_rate_hz', value=8000)])[0]
    assert not result.successful


def test_a_refused_atomic_request_changes_nothing(ros):
    """max_gap_s with an invalid window in one request: refused whole, the clock unchanged."""
    node, built = make_node(ros)
    gap_s = node._input.clock.max_gap_s
    result = node.set_parameters_atomically([Parameter('max_gap_s', value=gap_s + 1.0),
                                             Parameter('window_s', value=1.5)])
    assert not result.successful and 'window_s must be between' in result.reason
    assert node._input.clock.max_gap_s == gap_s
    assert node.get_parameter('max_gap_s').value == gap_s
    result = node.set_parameters_atomically([Parameter('max_gap_s', value=gap_s + 1.0),
                                             Parameter('hop_s', value=0.1)])
    assert result.successful and built[-1].hop == 1600
    assert node._input.clock.max_gap_s == gap_s + 1.0


def test_out_of_range_override_fails_at_start_up(ros):
    """A window beyond the descriptor's range stops the node at construction."""
    with pytest.raises(rclpy.exceptions.InvalidParameterValueException):
        make_node(ros, overrides=[('window_s', 5.0)])


def test_localizer_parameters_are_the_core_defaults_and_bounds(ros):
    """window_s, hop_s, activity_db: LocalizerConfig's defaults, RANGES' intervals."""
    from binaural_ssl.localization.localizer import LocalizerConfig, RANGES

    node, _ = make_node(ros)
    core = LocalizerConfig()
    for name in ('window_s', 'hop_s', 'activity_db', 'sample_rate_hz'):
        assert node.get_parameter(name).value == getattr(core, name), name
        described = node.describe_parameter(name)
        (interval,) = described.integer_range or described.floating_point_range
        assert (interval.from_value, interval.to_value) == (RANGES[name].low,
                                                            RANGES[name].high), name


def test_chunks_outside_the_documented_size_are_counted_and_warned(ros):
    """A 1.5 s message is localized but counted (and named in the summary)."""
    node, built = make_node(ros)
    pub = audio_publisher(ros)
    pub.publish(stereo_to_msg(np.zeros((24000, 2), np.int16)))
    pub.publish(stereo_to_msg(np.zeros((1024, 2), np.int16)))
    assert wait_until(lambda: node.chunks == 2)
    assert node.odd_chunks == 1 and '1 chunks outside 10-1000 ms' in node.summary()


def test_chunks_lost_by_the_frame_counter_are_counted_and_warned(ros):
    """A publisher's counter that skips two chunks: counted, warned, in the summary."""
    node, built = make_node(ros)
    pub = audio_publisher(ros)
    warnings = []
    node.get_logger().warning = lambda text, **kwargs: warnings.append(text)
    for index in (0, 1, 4, 5):                           # chunks 2 and 3 never sent
        pub.publish(stereo_to_msg(np.zeros((1024, 2), np.int16), first_frame=1024 * index))
    pub.publish(stereo_to_msg(np.zeros((1024, 2), np.int16)))   # no counter: not a loss
    # The localizer reads a chunk after the node counts it: wait for what is asserted last.
    assert wait_until(lambda: node.chunks == 5 and built[-1].frames_seen == 5 * 1024)
    assert (node.loss.lost_chunks, node.loss.lost_frames) == (2, 2048)
    assert any('2048 frames (128 ms) lost' in text for text in warnings)
    assert '2 chunks (2048 frames) lost in transit' in node.summary()
    assert built[-1].frames_seen == 5 * 1024


def test_noise_estimates_go_to_their_own_topic_only_when_asked(ros):
    """noise_every > 0: the localizer's noise estimates on /ssl/noise_azimuth, not /ssl/azimuth."""
    node, built = make_node(ros, overrides=[('noise_every', 2)], azimuth_deg=-70.0)
    noise = ros.collect(PoseWithCovarianceStamped, '/ssl/noise_azimuth')
    poses = ros.collect(PoseWithCovarianceStamped, '/ssl/azimuth')
    pub = audio_publisher(ros)
    quiet = (np.full((16000, 2), 0.005) * 32767).astype(np.int16)      # a steady floor
    pub.publish(stereo_to_msg(quiet))
    assert wait_until(lambda: node.noise_published >= 3 and len(noise) == node.noise_published)
    assert built[-1].noise_every == 2 and poses == []
    assert math.degrees(azimuth_of_pose(noise[0])) == pytest.approx(-70.0)
    assert f'{node.noise_published} noise estimates' in node.summary()


def test_estimates_read_in_a_burst_keep_the_time_of_their_audio(ros):
    """
    Windows read in a burst (a queue read at once) are stamped as their audio lies, a hop apart.

    Issue 36: stamped from an anchor the burst was still moving back, they all came out at the
    burst's arrival (late, on top of each other). Now they wait for the burst's end and are
    stamped from the anchor it settled on; windows read in real time after it go out at once.
    """
    node, _ = make_node(ros, overrides=[('use_sim_time', True)])
    clock_pub = ros.publisher(Clock, '/clock')
    poses = ros.collect(PoseWithCovarianceStamped, '/ssl/azimuth')
    markers = ros.collect(Marker, '/ssl/marker')
    pub = audio_publisher(ros)
    clock_pub.publish(Clock(clock=rclpy.time.Time(seconds=100).to_msg()))
    assert wait_until(lambda: node.get_clock().now().nanoseconds == 100 * 10 ** 9)
    audio = tone(32000)
    for start in range(0, 24000, 1000):          # 1.5 s read at once at 100 s: it began at 98.5
        pub.publish(stereo_to_msg(audio[start:start + 1000]))
    assert wait_until(lambda: len(poses) == 5)
    stamps = [p.header.stamp.sec + p.header.stamp.nanosec * 1e-9 for p in poses]
    np.testing.assert_allclose(stamps, 98.5 + np.arange(0.5, 1.6, 0.25), atol=1e-6)

    for k in range(8):                           # then 0.5 s in real time, each chunk as it ends
        now_ns = 100 * 10 ** 9 + (k + 1) * 62_500_000
        clock_pub.publish(Clock(clock=rclpy.time.Time(nanoseconds=now_ns).to_msg()))
        assert wait_until(lambda: node.get_clock().now().nanoseconds == now_ns)
        pub.publish(stereo_to_msg(audio[24000 + 1000 * k:25000 + 1000 * k]))
        assert wait_until(lambda: node.chunks == 25 + k)
    assert wait_until(lambda: len(poses) == 7 and len(markers) == 7)
    stamps = [p.header.stamp.sec + p.header.stamp.nanosec * 1e-9 for p in poses[5:]]
    np.testing.assert_allclose(stamps, [100.25, 100.5], atol=1e-6)
    assert [m.header.stamp for m in markers] == [p.header.stamp for p in poses]
    assert node.held == 5 and '5 estimates held until their burst was over' in node.summary()


def test_under_sim_time_the_node_is_ready_once_its_clock_runs(ros):
    """
    Matched but no /clock yet: not ready, as its audio would be dropped.

    The clock at the ready moment then bounds what a bag played faster than real time lost
    before the first read.
    """
    from binaural_ssl.nodes.topics import STATUS_QOS
    from std_msgs.msg import Bool
    node, _ = make_node(ros, overrides=[('use_sim_time', True)])
    ready = ros.collect(Bool, '/ssl_node/ready', STATUS_QOS)
    audio_publisher(ros)
    assert wait_until(lambda: ready and not ready[-1].data)
    assert not wait_until(lambda: ready[-1].data, timeout_s=0.5)
    clock_pub = ros.publisher(Clock, '/clock')
    clock_pub.publish(Clock(clock=rclpy.time.Time(nanoseconds=100 * 10**9).to_msg()))
    assert wait_until(lambda: ready[-1].data)
    assert node._input.listening_node_s == 100.0
