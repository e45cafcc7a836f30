"""
The microphones: a stereo sound card (or a file in real time) -> ``/audio/stereo``.

Publishes ``std_msgs/Int16MultiArray`` in the layout of docs/interfaces.md (two dims,
``frames`` then ``channels``, interleaved, channel 0 = left ear) with sensor-data QoS, one
message per ``chunk_s`` of audio. ``source: device`` records from the PortAudio device named
by ``device`` (an index, its name, or part of its name; '' = the default input); ``source:
file`` plays ``file`` at its real pace, resampled to ``sample_rate_hz`` (tests, demos without
a card: everything after the read is the same code path); a card that cannot record at
``sample_rate_hz`` records at its default rate, resampled. Input overruns of the card (xruns)
are counted and logged; a device that does not exist or cannot record two channels at either
rate ends the node in one line, and so does a stream that ends by itself (the card unplugged,
its sound server gone: exit code 1, not a node that publishes nothing). The file source
refuses a file shorter than one chunk, waits up to ``wait_subscriber_s`` for a subscriber to
be matched before it plays (so nothing of the file is lost at the start; past the bound it
plays anyway and says so), and an error while it plays (a NaN sample, the file gone while
looping) ends the node with one line and exit code 1.
"""

from binaural_ssl.audio import SAMPLE_RATE
from binaural_ssl.audio_capture import DeviceSource, FileSource
from binaural_ssl.errors import AudioFormatError, ParameterError
from binaural_ssl.nodes.conversions import stereo_to_msg
from binaural_ssl.nodes.node_main import log_at_exit, spin_node
from binaural_ssl.nodes.parameters import descriptor
from binaural_ssl.nodes.startup import log_when_matched, StartupTimer
from binaural_ssl.nodes.topics import AUDIO, AUDIO_QOS
from binaural_ssl.ranges import Range
from rclpy.node import Node
from std_msgs.msg import Int16MultiArray

NODE_NAME = 'audio_capture_node'
SOURCES = ('device', 'file')
CHUNK = Range(0.01, 0.5, 's', 'audio per /audio/stereo message')
WAIT_SUBSCRIBER = Range(0.0, 600.0, 's', 'source file: longest wait for a subscriber before '
                        'playing (0 = play at once)')


class AudioCaptureNode(Node):
    """Publish the two ear microphones on ``/audio/stereo``."""

    def __init__(self, **kwargs):
        self._startup = StartupTimer()
        super().__init__(NODE_NAME, **kwargs)
        self.declare_parameters('', [
            ('source', 'device', descriptor(description='device (a sound card) | file',
                                            read_only=True, choices=SOURCES)),
            ('device', '', descriptor(description='PortAudio input: an index or part of its '
                                                  "name; '' = the default", read_only=True)),
            ('file', '', descriptor(description='stereo file played in real time '
                                                '(source: file)', read_only=True)),
            ('loop', False, descriptor(description='source file: start again at its end',
                                       read_only=True)),
            ('sample_rate_hz', 16000, descriptor(SAMPLE_RATE, read_only=True)),
            ('chunk_s', 0.064, descriptor(CHUNK, read_only=True)),
            ('wait_subscriber_s', 10.0, descriptor(WAIT_SUBSCRIBER, read_only=True)),
        ])
        value = self.get_parameter
        source = value('source').value
        if source not in SOURCES:
            raise ParameterError(f'source must be one of {", ".join(SOURCES)}, got {source!r}')
        rate = SAMPLE_RATE.check('sample_rate_hz', value('sample_rate_hz').value)
        chunk_frames = max(1, round(CHUNK.check('chunk_s', value('chunk_s').value) * rate))
        self.chunks = 0
        self._next_frame = 0      # the frame counter in each message's label (conversions.py)
        self._reported_overflows = 0
        self._pub = self.create_publisher(Int16MultiArray, AUDIO, AUDIO_QOS)
        self._failure: str | None = None
        self._failed = self.create_guard_condition(self._raise_failure)
        if source == 'file':
            if not value('file').value:
                raise ParameterError('source file needs the parameter file')
            wait_s = WAIT_SUBSCRIBER.check('wait_subscriber_s', value('wait_subscriber_s').value)
            self._source = FileSource(value('file').value, sample_rate_hz=rate,
                                      chunk_frames=chunk_frames, on_chunk=self._publish,
                                      loop=value('loop').value,
                                      on_end=lambda: self.get_logger().info('file played'),
                                      on_error=self._fail,
                                      start_when=lambda: self._pub.get_subscription_count() > 0,
                                      start_timeout_s=wait_s,
                                      on_start=lambda held: self._log_start(held, wait_s))
            what = f'file {value("file").value}'
        else:
            self._source = DeviceSource(value('device').value, sample_rate_hz=rate,
                                        chunk_frames=chunk_frames, on_chunk=self._publish,
                                        on_error=self._fail)
            what = f'device {value("device").value or "(default)"}'
            if self._source.device_rate_hz != rate:
                what += f' (it records at {self._source.device_rate_hz} Hz: resampled)'
        self._timer = self.create_timer(5.0, self._report_overflows)
        self.get_logger().info(f'publishing /audio/stereo from {what}: {rate} Hz, '
                               f'{chunk_frames} frames per message')
        self._startup.mark('setup')
        log_when_matched(self, self._startup, lambda: self._pub.get_subscription_count() > 0)

    def _publish(self, chunk) -> None:
        """In the source's thread: send one ``(frames, 2)`` int16 chunk."""
        try:
            self._pub.publish(stereo_to_msg(chunk, first_frame=self._next_frame))
            self._next_frame += chunk.shape[0]
            self.chunks += 1
        except Exception:   # noqa: B902 - the context may be shutting down
            pass

    def _log_start(self, matched: bool, wait_s: float) -> None:
        """In the source's thread: say whether the file starts with a subscriber."""
        if matched:
            self.get_logger().info('a subscriber is matched: playing the file')
        elif wait_s > 0.0:
            self.get_logger().warning(f'no subscriber matched in {wait_s:g} s: playing the file '
                                      'anyway (what is published before one matches is lost)')

    def _fail(self, line: str) -> None:
        """In the source's thread: hand its error to the executor, which ends the node."""
        self._failure = line
        self._failed.trigger()

    def _raise_failure(self) -> None:
        """In the executor: raise the source's error (``spin_node`` prints it and exits 1)."""
        if self._failure is not None:
            raise AudioFormatError(self._failure)

    def _report_overflows(self) -> None:
        overflows = self._source.overflows
        if overflows > self._reported_overflows:
            self.get_logger().warning(f'{overflows - self._reported_overflows} input '
                                      f'overruns (xruns) in 5 s, {overflows} in all: audio '
                                      'was lost; a larger chunk_s or a lighter machine helps')
            self._reported_overflows = overflows

    def destroy_node(self) -> None:
        """Stop the source, log the counters, destroy the node."""
        self._source.close()
        log_at_exit(self, lambda: f'{self.chunks} chunks published, '
                                  f'{self._source.overflows} input overruns')
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Run the capture node (``audio_capture_node --ros-args -p source:=file -p file:=x.wav``)."""
    return spin_node(AudioCaptureNode, name=NODE_NAME, args=args)


if __name__ == '__main__':
    raise SystemExit(main())
