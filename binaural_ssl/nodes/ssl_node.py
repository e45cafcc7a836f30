"""
The SSL node: ``/audio/stereo`` -> streaming localizer -> ``/ssl/azimuth``.

Subscribes to the interleaved stereo audio of docs/interfaces.md, feeds it to the streaming
``binaural_ssl.localization.Localizer`` (resampled first when the topic's rate differs from the
model's) and, for every analysis window that holds sound, publishes

- ``/ssl/azimuth`` (PoseWithCovarianceStamped): orientation = rotation about z by the
  head-relative azimuth, covariance[35] = its variance in rad^2, frame ``head_frame``;
- ``/ssl/posterior`` (Float32MultiArray): probability per azimuth bin, summing to 1, with the
  bin centres in ``layout.dim[0].label`` as ``'azimuth_deg:-90,-75,...,90'``;
- ``/ssl/marker`` (visualization_msgs/Marker): an arrow for RViz, longer when more confident.

With ``noise_every`` N > 0 it also classifies every Nth window of the noise floor (a speech
pause that is not silent) and publishes it on ``/ssl/noise_azimuth`` (as ``/ssl/azimuth``):
where a steady noise source stands, for the head controller's ``snr`` listening policy.

Time stamps. ``Int16MultiArray`` has no header, so the node keeps an *audio clock*: at the first
chunk it anchors ``t0 = now - chunk_duration`` (now = the node clock, i.e. sim time under bag
replay with ``use_sim_time``), then counts samples; a window ending ``t_end_s`` seconds into the
stream is stamped ``t0 + t_end_s``. Audio cannot end after it arrived: when chunks queued
while the node was busy (a node started on a running stream, or a bag player's start, reads up
to the queue's depth at once) would end after ``now``, ``t0`` moves back so that they do not,
and stamps never run ahead of the clock (the controller could not read the neck yaw at such a
stamp). While such a burst is read ``t0`` is still moving, so the windows read in it are held
(``AudioInput.hold``) until it is over (no chunk read in one for ``BURST_END_S``, 0.25 s of the
steady clock) and then published, stamped from the ``t0`` it settled on: a hop apart, as their
audio lies, not late and on top of each other. Windows read in real time go out at once. When the
audio falls behind the clock by more than ``max_gap_s`` (the stream stopped) or the clock jumps
backwards (a bag restarted), the clock is re-anchored and the localizer reset, so no window
spans a gap.

Malformed messages (wrong layout, wrong channel count, empty) are logged (throttled), counted in
``dropped_malformed`` and dropped; the node keeps running.

Lost chunks. A publisher that marks its frame counter in the frames label (this package's:
``conversions.first_frame_of``) lets the node count the chunks that never arrived (best-effort
delivery, or a queue overwritten while the node was busy): each loss is logged (throttled) with
the running count, summed in the summary, and moves the audio clock's anchor on by the frames
lost, so later windows keep the time of their audio. Without a counter nothing is counted.
"""

from collections import deque
import math
import time
from typing import Callable

from binaural_ssl.audio import is_clipped, validate_sample_rate
from binaural_ssl.errors import AudioFormatError, AuditionError
from binaural_ssl.nodes.audio_input import AudioInput
from binaural_ssl.nodes.conversions import azimuth_to_pose, vector_to_msg
from binaural_ssl.nodes.node_main import log_at_exit, spin_node
from binaural_ssl.nodes.parameters import descriptor
from binaural_ssl.nodes.startup import log_when_matched, StartupTimer
from binaural_ssl.nodes.topics import (AUDIO, AUDIO_QOS, ESTIMATE_QOS, SSL_AZIMUTH, SSL_MARKER,
                                       SSL_NOISE_AZIMUTH, SSL_POSTERIOR)
from binaural_ssl.ranges import Range
from geometry_msgs.msg import PoseWithCovarianceStamped
import numpy as np
import numpy.typing as npt
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.time import Time
from std_msgs.msg import Float32MultiArray, Int16MultiArray
from visualization_msgs.msg import Marker


# The node's own parameters; the localizer's come from LocalizerConfig and its RANGES.
NODE_RANGES = {
    'min_confidence': Range(0.0, 1.0, '', 'windows whose confidence is below this are not '
                            'published (0 = all windows that hold sound)'),
    'max_gap_s': Range(0.1, 60.0, 's', 'audio this far behind the clock counts as a gap: '
                       're-anchor and reset'),
}
CHUNK = Range(0.01, 1.0, 's', 'duration of one /audio/stereo message')
"""Chunks outside this are localized but warned about and counted: thousands of tiny messages
a second overload DDS (messages are lost), one of over ~500 KiB (about 8 s of 16 kHz stereo)
exceeds what best-effort delivery carries reliably."""
NODE_DEFAULTS = {'model_path': '', 'head_frame': 'head_link', 'max_gap_s': 1.0,
                 'min_confidence': 0.0}
LOCALIZER_PARAMETERS = ('window_s', 'hop_s', 'activity_db', 'tracking', 'noise_every',
                        'channel_snr_db')
"""The parameters that rebuild the localizer when they change."""
LocalizerFactory = Callable[..., object]


def default_localizer_factory(*, model_path: str, window_s: float, hop_s: float,
                              activity_db: float, tracking: bool, noise_every: int = 0,
                              channel_snr_db: float = 0.0):
    """
    Build the real streaming ``Localizer`` (imported here so tests can run without it).

    ``model_path`` '' selects the shipped default model. Raises ``ParameterError`` for values
    the core rejects and ``ModelError`` for a missing or corrupt model file.
    """
    from binaural_ssl.localization.localizer import Localizer, LocalizerConfig
    from binaural_ssl.localization.model import load_model

    key = model_path or ''
    if key not in _MODELS:
        _MODELS[key] = load_model(model_path or None)
    model = _MODELS[key]
    config = LocalizerConfig(sample_rate_hz=model.sample_rate_hz, window_s=window_s,
                             hop_s=hop_s, activity_db=activity_db, tracking=tracking,
                             noise_every=noise_every, channel_snr_db=channel_snr_db)
    return Localizer(model, config=config)


_MODELS: dict = {}   # model_path -> loaded model, so a parameter change does not reload it


def _model_summary(model) -> str:
    """Return ' (<head>, <bins> bins over <span>)' of a loaded model, '' for a stand-in."""
    angles = getattr(model, 'angles_deg', None)
    if angles is None:
        return ''
    meta = getattr(model, 'metadata', None)
    head = meta.get('head', 'head unknown') if isinstance(meta, dict) else 'head unknown'
    span = 'the full circle' if getattr(model, 'full_circle', False) else 'the front'
    return f' ({head}, {len(angles)} bins over {span})'


def posterior_label(bin_centres_deg: npt.ArrayLike) -> str:
    """Return the ``layout.dim[0].label`` of ``/ssl/posterior``: ``'azimuth_deg:c0,c1,...'``."""
    return 'azimuth_deg:' + ','.join(f'{c:g}' for c in np.asarray(bin_centres_deg, float))


def parse_posterior_label(label: str) -> npt.NDArray[np.float64]:
    """Return the bin centres (deg) encoded by :func:`posterior_label`."""
    prefix = 'azimuth_deg:'
    if not label.startswith(prefix):
        raise AudioFormatError(f'posterior label must start with {prefix!r}, got {label!r}')
    return np.array([float(v) for v in label[len(prefix):].split(',')])


class SslNode(Node):
    """Stream ``/audio/stereo`` through the localizer; publish azimuth, posterior, marker."""

    def __init__(self, *, localizer_factory: LocalizerFactory | None = None, **kwargs):
        self._startup = StartupTimer()
        super().__init__('ssl_node', **kwargs)
        self._factory = localizer_factory or default_localizer_factory
        self._declare_parameters()
        self.sample_rate_hz = validate_sample_rate(
            self.get_parameter('sample_rate_hz').value)
        self.head_frame = self.get_parameter('head_frame').value
        self._localizer = self._build_localizer({})
        self._startup.mark('model')
        self._input = AudioInput(self.get_logger(), sample_rate_hz=self.sample_rate_hz,
                                 to_rate_hz=int(self._localizer.sample_rate_hz),
                                 max_gap_s=float(self.get_parameter('max_gap_s').value))
        self._label = posterior_label(self._localizer.bin_centres_deg)
        self.odd_chunks = 0
        self.clipped_chunks = 0
        self.published = 0
        self.windows = 0
        self.unconfident = 0
        self.held = 0
        self.latencies_s: deque[float] = deque(maxlen=10000)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self._azimuth_pub = self.create_publisher(
            PoseWithCovarianceStamped, SSL_AZIMUTH, ESTIMATE_QOS)
        self._posterior_pub = self.create_publisher(
            Float32MultiArray, SSL_POSTERIOR, ESTIMATE_QOS)
        self._marker_pub = self.create_publisher(Marker, SSL_MARKER, ESTIMATE_QOS)
        self._noise_pub = self.create_publisher(
            PoseWithCovarianceStamped, SSL_NOISE_AZIMUTH, ESTIMATE_QOS)
        self.noise_published = 0
        self._audio_sub = self.create_subscription(
            Int16MultiArray, AUDIO, self._on_audio, AUDIO_QOS)
        # Publishes what a burst held once it is over; on the steady clock, as sim time may
        # stand still.
        self._settle_timer = self.create_timer(0.1, self._on_settle_timer,
                                               clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f'listening on /audio/stereo at {self.sample_rate_hz} Hz'
            + (f' (resampled to {self._localizer.sample_rate_hz} Hz)'
               if self._input.resampler is not None else '')
            + f'; window {self.get_parameter("window_s").value} s, '
            f'hop {self.get_parameter("hop_s").value} s; model '
            f'{self.get_parameter("model_path").value or "the shipped default"}'
            + _model_summary(getattr(self._localizer, 'model', None)))
        log_when_matched(self, self._startup, lambda: self._audio_sub.get_publisher_count() > 0,
                         on_ready=lambda: self._input.listening(
                             self.get_clock().now().nanoseconds * 1e-9))

    # -- parameters ------------------------------------------------------------------------
    def _declare_parameters(self) -> None:
        # The core's defaults and bounds (imported here: it loads torch, after the
        # dependency check of spin_node).
        from binaural_ssl.localization.localizer import LocalizerConfig, RANGES

        core = LocalizerConfig()
        self.declare_parameters('', [
            ('sample_rate_hz', core.sample_rate_hz, descriptor(
                RANGES['sample_rate_hz'], 'rate of /audio/stereo (Hz); resampled to the '
                'model rate if different', read_only=True)),
            ('model_path', NODE_DEFAULTS['model_path'], descriptor(
                description='SSL model file (.npz + .json); empty = the shipped default model',
                read_only=True)),
            ('window_s', core.window_s, descriptor(RANGES['window_s'])),
            ('hop_s', core.hop_s, descriptor(RANGES['hop_s'])),
            ('activity_db', core.activity_db, descriptor(RANGES['activity_db'])),
            ('tracking', core.tracking, descriptor(
                description='smooth estimates over time in the localizer')),
            ('noise_every', core.noise_every, descriptor(RANGES['noise_every'])),
            ('channel_snr_db', core.channel_snr_db, descriptor(RANGES['channel_snr_db'])),
            ('head_frame', NODE_DEFAULTS['head_frame'], descriptor(
                description='frame_id of /ssl/azimuth and the marker', read_only=True)),
            ('min_confidence', NODE_DEFAULTS['min_confidence'],
             descriptor(NODE_RANGES['min_confidence'])),
            ('max_gap_s', NODE_DEFAULTS['max_gap_s'], descriptor(NODE_RANGES['max_gap_s'])),
        ])

    def _localizer_kwargs(self, changes: dict) -> dict:
        names = ('model_path', *LOCALIZER_PARAMETERS)
        return {name: changes.get(name, self.get_parameter(name).value) for name in names}

    def _build_localizer(self, changes: dict):
        return self._factory(**self._localizer_kwargs(changes))

    @property
    def chunks(self) -> int:
        """Return the ``/audio/stereo`` messages read."""
        return self._input.chunks

    @property
    def dropped_malformed(self) -> int:
        """Return the malformed messages dropped."""
        return self._input.dropped_malformed

    @property
    def gaps(self) -> int:
        """Return the gaps and clock jumps that re-anchored the stream."""
        return self._input.gaps

    @property
    def loss(self):
        """Return the ``FrameLoss`` of the stream (frames lost by the frame counter)."""
        return self._input.loss

    def _on_set_parameters(self, params) -> SetParametersResult:
        # All or nothing: everything is validated (the localizer built) before anything is
        # applied, so a refused request leaves the node as it was.
        changes = {p.name: p.value for p in params}
        localizer = None
        if set(changes) & set(LOCALIZER_PARAMETERS):
            try:
                localizer = self._build_localizer(changes)
            except AuditionError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            self._localizer = localizer
            self._input.retarget(int(localizer.sample_rate_hz))  # its windows count from 0
            self._label = posterior_label(localizer.bin_centres_deg)
            self.get_logger().info(f'localizer rebuilt with {changes}')
        if 'max_gap_s' in changes:
            self._input.clock.max_gap_s = float(changes['max_gap_s'])
        return SetParametersResult(successful=True)

    # -- audio -----------------------------------------------------------------------------
    def _on_audio(self, msg: Int16MultiArray) -> None:
        arrival = time.perf_counter()
        chunk = self._input.read(msg, self.get_clock().now().nanoseconds * 1e-9)
        if chunk is None:
            return
        chunk_s = chunk.raw.shape[0] / self.sample_rate_hz
        if not CHUNK.low <= chunk_s <= CHUNK.high:
            self.odd_chunks += 1
            self.get_logger().warning(
                f'/audio/stereo chunk of {chunk.raw.shape[0]} frames ({1e3 * chunk_s:.1f} ms) '
                f'is outside {1e3 * CHUNK.low:.0f}-{1e3 * CHUNK.high:.0f} ms ({self.odd_chunks} '
                'so far): messages this size get lost in DDS; publish 20-100 ms chunks',
                throttle_duration_sec=5.0)
        if is_clipped(chunk.raw):
            self.clipped_chunks += 1
            self.get_logger().warning(
                f'/audio/stereo is clipping ({self.clipped_chunks} chunks so far): '
                'estimates may be wrong; lower the input gain', throttle_duration_sec=5.0)
        if chunk.new_stream:
            self._publish_held()       # the old stream's, dated from its anchor
            if chunk.gap:
                self.get_logger().info(
                    'audio gap or clock jump: audio clock re-anchored, localizer reset',
                    throttle_duration_sec=2.0)
            self._localizer.reset()
        if chunk.audio.shape[0]:
            self._localize(chunk.audio, arrival, burst=chunk.burst)
        if not chunk.burst:
            self._publish_held()

    def _localize(self, audio: npt.NDArray[np.float32], arrival: float, *, burst: bool) -> None:
        """Localize a chunk; hold the estimates to publish until their anchor is final."""
        try:
            estimates = self._localizer.process(audio)
        except AudioFormatError as exc:
            self._input.drop(str(exc))
            return
        min_confidence = self.get_parameter('min_confidence').value
        for estimate in estimates:
            self.windows += 1
            if estimate.active and estimate.confidence < min_confidence:
                self.unconfident += 1
            elif estimate.active or getattr(estimate, 'noise', False):
                self._input.hold((estimate, arrival))
                self.held += burst

    def _on_settle_timer(self) -> None:
        if self._input.settled():
            self._publish_held()          # the burst is over

    def _publish_held(self) -> None:
        """Publish the estimates held, stamped from the anchor that dates each now."""
        for (estimate, arrival), anchor_s in self._input.release():
            if estimate.active:
                self._publish(estimate, anchor_s)
                self.latencies_s.append(time.perf_counter() - arrival)
            else:
                self._noise_pub.publish(self._pose(estimate, anchor_s))
                self.noise_published += 1

    def _pose(self, estimate, anchor_s: float) -> PoseWithCovarianceStamped:
        """Return an estimate as a pose stamped with its window's end on the audio clock."""
        stamp_s = anchor_s + float(estimate.t_end_s)
        stamp = Time(nanoseconds=int(round(stamp_s * 1e9)),
                     clock_type=self.get_clock().clock_type).to_msg()
        return azimuth_to_pose(math.radians(float(estimate.azimuth_deg)),
                               variance_rad2=float(estimate.variance_deg2) * (math.pi / 180) ** 2,
                               stamp=stamp, frame_id=self.head_frame)

    def _publish(self, estimate, anchor_s: float) -> None:
        pose = self._pose(estimate, anchor_s)
        self._azimuth_pub.publish(pose)

        posterior = np.asarray(estimate.posterior, dtype=np.float64)
        total = posterior.sum()
        if total > 0 and np.all(np.isfinite(posterior)):
            self._posterior_pub.publish(vector_to_msg(posterior / total, label=self._label))

        marker = Marker()
        marker.header = pose.header
        marker.ns = 'ssl'
        marker.id = 0
        marker.type = Marker.ARROW
        marker.action = Marker.ADD
        marker.pose.orientation = pose.pose.pose.orientation
        confidence = float(np.clip(estimate.confidence, 0.0, 1.0))
        marker.scale.x = 0.3 + 0.7 * confidence
        marker.scale.y = marker.scale.z = 0.04
        marker.color.r = 1.0 - confidence
        marker.color.g = confidence
        marker.color.a = 1.0
        marker.lifetime.sec = 1
        self._marker_pub.publish(marker)
        self.published += 1

    def summary(self) -> str:
        """Return a one-line account: chunks, windows, estimates, drops, latency."""
        text = (f'{self.chunks} chunks, {self.windows} windows, {self.published} estimates '
                f'published, {self.unconfident} below min_confidence, '
                f'{self.dropped_malformed} malformed messages dropped, '
                f'{self._input.dropped_no_clock} chunks dropped before /clock, '
                f'{self._input.dropped_rate_mismatch} at another rate, '
                f'{self.odd_chunks} chunks outside {1e3 * CHUNK.low:.0f}-'
                f'{1e3 * CHUNK.high:.0f} ms, '
                f'{self._input.shortfall.estimated_lost_frames} frames estimated lost by the '
                'arrival rate (no frame counter), '
                f'{self.loss.lost_chunks} chunks ({self.loss.lost_frames} frames) lost in '
                f"transit by the publisher's frame counter, "
                f'{self.clipped_chunks} clipped chunks, {self.noise_published} noise estimates, '
                f'{self.gaps} gaps, audio clock moved '
                f'back {self._input.clock.pulled_back_s:.2f} s for chunks read in a burst, '
                f'{self.held} estimates held until their burst was over')
        if self.latencies_s:
            p50, p99 = np.percentile(np.asarray(self.latencies_s) * 1e3, [50, 99])
            text += (f'; latency from the last sample of a window to /ssl/azimuth: '
                     f'p50 {p50:.1f} ms, p99 {p99:.1f} ms (n={len(self.latencies_s)})')
        return text

    def destroy_node(self) -> None:
        """Publish what a burst still holds, log the summary and destroy the node."""
        try:
            self._publish_held()
        except Exception:   # noqa: B902 - the context may be shutting down
            pass
        log_at_exit(self, self.summary)
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Run the SSL node (``ssl_node --ros-args --params-file config/ssl_node.yaml``)."""
    return spin_node(SslNode, name='ssl_node', args=args)


if __name__ == '__main__':
    raise SystemExit(main())
