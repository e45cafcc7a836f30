"""
Relay audio_common's audio messages to ``/audio/stereo``, for robots that publish them.

``input`` names the message, and so the package, the robot's audio driver publishes:

- ``AudioDataStamped`` (ros-drivers/audio_common, branch ros2): chunks on ``audio_stamped``,
  their format on ``audio_info`` (``AudioInfo``, which its capture node sends every 5 s).
  Chunks are taken as 2 channels of S16LE at ``sample_rate_hz`` from the first one; an
  ``AudioInfo`` that says otherwise is an ERROR line, and the chunks are dropped (counted)
  until an ``AudioInfo`` agrees again. Another rate: the line names the ``sample_rate_hz`` to
  restart the relay and its readers with (theirs is read-only, so the relay cannot pass it on;
  ``launch_scripts/replay.py`` takes a bag's from the bag).
- ``AudioStamped`` (mgonzs13/audio_common): chunks on ``audio``, each with its own ``info``,
  checked on every message (int16, 2 channels, ``sample_rate_hz``).

Both packages are called ``audio_common_msgs`` (so a workspace holds one of them) and neither
is on the package index: the relay ends with one line when the one it needs is not installed.
Out: ``/audio/stereo`` (docs/interfaces.md) with the frame counter of ``nodes/conversions.py``:
the frames relayed plus those the header stamps say never arrived (``StampedFrameCounter``),
so the SSL node and the ASR bridge count every chunk lost on either side of the relay.
Set the same ``sample_rate_hz`` on them (the launch scripts' ``--audio-common`` does).
Its latched ``~/ready`` says true once ``/audio/stereo`` has ``min_subscribers`` and each of
their nodes says it is ready (``nodes.startup.SubscribersReady``): a bag player waiting for the
relay then plays only when the ASR bridge has its recognizer.
"""

import importlib

from binaural_ssl.audio import SAMPLE_RATE
from binaural_ssl.audio_stream import StampedFrameCounter
from binaural_ssl.errors import AudioFormatError, AuditionError, ParameterError
from binaural_ssl.nodes.conversions import (audio_data_to_stereo, audio_stamped_to_stereo,
                                            check_audio_info, stamp_ns, stereo_to_msg)
from binaural_ssl.nodes.node_main import log_at_exit, spin_node
from binaural_ssl.nodes.parameters import descriptor
from binaural_ssl.nodes.startup import log_when_matched, StartupTimer, SubscribersReady
from binaural_ssl.nodes.topics import (AUDIO, AUDIO_COMMON_AUDIO, AUDIO_COMMON_INFO,
                                       AUDIO_COMMON_STAMPED, AUDIO_INFO_QOS, AUDIO_OUT_QOS,
                                       AUDIO_QOS)
from binaural_ssl.ranges import Range
from rclpy.node import Node
from std_msgs.msg import Int16MultiArray

NODE_NAME = 'audio_common_relay'
THROTTLE_S = 5.0
POLL_S = 0.05
MIN_SUBSCRIBERS = Range(0, 100, '', 'subscribers of /audio/stereo to wait for')
# input -> (the package that defines it, the message types the relay reads)
INPUTS = {
    'AudioDataStamped': ('ros-drivers/audio_common (branch ros2)',
                         ('AudioDataStamped', 'AudioInfo')),
    'AudioStamped': ('mgonzs13/audio_common', ('AudioStamped',)),
}


def message_types(input_type: str) -> list:
    """Return the rclpy classes of ``input_type``'s messages, or raise one ``AuditionError``."""
    source, names = INPUTS[input_type]
    hint = (f'input {input_type} needs the ROS package audio_common_msgs of {source}: build '
            f'it in your workspace (colcon build) and source install/setup.bash')
    try:
        module = importlib.import_module('audio_common_msgs.msg')
    except ImportError:
        raise AuditionError(f'audio_common_msgs is not installed for rclpy; {hint}') from None
    missing = [name for name in names if not hasattr(module, name)]
    if missing:
        raise AuditionError(f'the installed audio_common_msgs has no {missing[0]} (it is the '
                            f'other audio_common, whose package has the same name); {hint}')
    classes = [getattr(module, name) for name in names]
    from rclpy.type_support import check_for_type_support
    from rosidl_generator_py.import_type_support_impl import UnsupportedTypeSupport
    try:
        for cls in classes:
            check_for_type_support(cls)
    except UnsupportedTypeSupport as exc:
        raise AuditionError(f'audio_common_msgs imports but its type support does not load '
                            f'({exc}): source the setup of the workspace that built it') from None
    return classes


class AudioCommonRelay(Node):
    """Republish audio_common chunks as ``/audio/stereo`` with a frame counter."""

    def __init__(self, **kwargs):
        self._startup = StartupTimer()
        super().__init__(NODE_NAME, **kwargs)
        self.declare_parameters('', [
            ('input', 'AudioDataStamped', descriptor(
                description='the message the driver publishes: AudioDataStamped (ros-drivers, '
                            'with AudioInfo) or AudioStamped (mgonzs13)', read_only=True,
                choices=tuple(INPUTS))),
            ('sample_rate_hz', 16000, descriptor(
                SAMPLE_RATE, 'rate of the audio (Hz): the messages must say it; give the same '
                'to ssl_node and asr_bridge_node', read_only=True)),
            ('min_subscribers', 0, descriptor(
                MIN_SUBSCRIBERS, 'subscribe to the driver only once /audio/stereo has this '
                'many subscribers (a bag player waiting for the relay then waits for them)',
                read_only=True)),
        ])
        self.input = self.get_parameter('input').value
        if self.input not in INPUTS:
            raise ParameterError(f'input must be one of {", ".join(INPUTS)}, got {self.input!r}')
        self.sample_rate_hz = SAMPLE_RATE.check('sample_rate_hz',
                                                self.get_parameter('sample_rate_hz').value)
        self.min_subscribers = MIN_SUBSCRIBERS.check(
            'min_subscribers', self.get_parameter('min_subscribers').value)
        self._types = message_types(self.input)
        self.relayed = 0
        self.dropped = 0
        self._info_error: str | None = None
        self._counter = StampedFrameCounter(sample_rate_hz=self.sample_rate_hz)
        self._pub = self.create_publisher(Int16MultiArray, AUDIO, AUDIO_OUT_QOS)
        self._subs = []
        self._waiting = self.create_timer(POLL_S, self._subscribe_when_heard)
        self._startup.mark('setup')
        # Ready (its latched ~/ready, which a bag player waits for) once the nodes it feeds
        # are: a player would otherwise play into an ASR bridge still loading its recognizer.
        log_when_matched(self, self._startup,
                         SubscribersReady(self, [self._pub], self.min_subscribers).check)
        self.get_logger().info(
            f'relaying {self.input} to {self._pub.topic_name} at {self.sample_rate_hz} Hz'
            + (f' once it has {self.min_subscribers} subscriber(s)' if self.min_subscribers
               else ''))

    def _subscribe_when_heard(self) -> None:
        """Subscribe to the driver's topics once ``/audio/stereo`` has its subscribers."""
        if self._pub.get_subscription_count() < self.min_subscribers:
            return
        self.destroy_timer(self._waiting)
        if self.input == 'AudioDataStamped':
            stamped, info = self._types
            self._subs = [
                self.create_subscription(stamped, AUDIO_COMMON_STAMPED, self._on_data_stamped,
                                         AUDIO_QOS),
                self.create_subscription(info, AUDIO_COMMON_INFO, self._on_info,
                                         AUDIO_INFO_QOS)]
        else:
            self._subs = [self.create_subscription(self._types[0], AUDIO_COMMON_AUDIO,
                                                   self._on_audio_stamped, AUDIO_QOS)]
        self.get_logger().info(f'listening on {", ".join(s.topic_name for s in self._subs)}')

    def _on_info(self, msg) -> None:
        """Check a ros-drivers ``AudioInfo``; while it disagrees, chunks are dropped."""
        try:
            check_audio_info(msg, sample_rate_hz=self.sample_rate_hz)
        except AudioFormatError as exc:
            error = f'{exc}{self._rate_hint(msg.sample_rate)}'
            if error != self._info_error:
                self.get_logger().error(f'{error}; dropping the audio until an AudioInfo agrees')
            self._info_error = error
            return
        if self._info_error is not None:
            self.get_logger().info('AudioInfo agrees again: relaying')
        self._info_error = None

    def _on_data_stamped(self, msg) -> None:
        if self._info_error is not None:
            self._drop(self._info_error)
            return
        self._relay(msg.header, lambda: audio_data_to_stereo(msg.audio))

    def _on_audio_stamped(self, msg) -> None:
        self._relay(msg.header, lambda: audio_stamped_to_stereo(
            msg.audio, sample_rate_hz=self.sample_rate_hz), self._rate_hint(msg.audio.info.rate))

    def _rate_hint(self, declared_hz: int) -> str:
        """
        Return what to restart with when the driver declares another rate ('' if it does not).

        The relay cannot pass a rate on: its readers' ``sample_rate_hz`` is read-only.
        """
        if declared_hz == self.sample_rate_hz:
            return ''
        return (f'; to read it, restart the relay, ssl_node and asr_bridge_node with '
                f'sample_rate_hz:={declared_hz} (robot.py: --sample-rate-hz {declared_hz})')

    def _relay(self, header, read, hint: str = '') -> None:
        """Read a chunk (``read()``), number it and publish it; a bad one is dropped."""
        try:
            frames = read()
        except AudioFormatError as exc:
            self._drop(f'{exc}{hint}')
            return
        if frames.shape[0] == 0:
            self._drop('the message holds 0 frames')
            return
        lost = self._counter.lost_frames
        first_frame = self._counter.push(stamp_ns(header), frames.shape[0])
        if self._counter.lost_frames > lost:
            self.get_logger().warning(
                f'the header stamps say {self._counter.lost_frames - lost} frames never arrived '
                f'before this chunk ({self._counter.lost_frames} so far); the frame counter '
                'skips them', throttle_duration_sec=THROTTLE_S)
        self._pub.publish(stereo_to_msg(frames, first_frame=first_frame))
        self.relayed += 1

    def _drop(self, reason: str) -> None:
        self.dropped += 1
        self.get_logger().error(f'dropped {self.input} message ({self.dropped} so far): {reason}',
                                throttle_duration_sec=THROTTLE_S)

    def summary(self) -> str:
        """Return a one-line account of the chunks relayed, dropped and lost."""
        return (f'{self.relayed} chunks relayed, {self.dropped} dropped, '
                f'{self._counter.lost_frames} frames lost before the relay by the header stamps')

    def destroy_node(self) -> None:
        """Log the summary and destroy the node."""
        log_at_exit(self, self.summary)
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Run the relay (``binaural_ssl_audio_common_relay --ros-args -p input:=AudioStamped``)."""
    return spin_node(AudioCommonRelay, name=NODE_NAME, args=args)


if __name__ == '__main__':
    raise SystemExit(main())
