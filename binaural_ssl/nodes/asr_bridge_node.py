"""
The ASR bridge: ``/audio/stereo`` -> utterance detector -> recognizer worker -> ``/asr/*``.

The DDS callback only reads the message (``nodes.audio_input``: validated, losses counted,
on the audio clock, resampled to 16 kHz) and pushes it into the streaming
``binaural_ssl.speech.UtteranceDetector`` (cheap), so audio is never dropped while a sentence is
being decoded. Each detected utterance goes to the recognizer worker
(``binaural_ssl.speech.worker``: by default a supervised child process running
``SpeechPipeline.recognize``). Every detected utterance yields exactly one ``/asr/result``
(std_msgs/String, a JSON object): accepted, confirm (a likely sentence in ``candidate``, too
uncertain to act on: ``sentence`` null), rejected (``sentence`` null, ``reason`` says why) or
dropped (``reason`` starts with ``dropped``: queue full, recognizer restarted, shutting down).
Accepted sentences also go out on ``/asr/sentence``. An utterance is also recognized after a
short pause (``early_end_pause_s``, 0.15 s) and may end there (``binaural_ssl.speech.endpoint``);
a recognition that does not end it goes out on ``/asr/partial`` (not final).

With ``channel: ssl`` the bridge also listens to ``/ssl/azimuth`` and passes the head-relative
azimuth of the talker during the utterance (``speech.azimuths``) so the pipeline can pick the
ear facing the talker; with no estimate at all the louder ear is used (``azimuth_deg`` null).

Times in ``/asr/result`` (``start_s``, ``end_s``) are on the node clock (sim time under bag
replay), from the same audio clock as the SSL node. Chunks that never arrived (the
publisher's frame counter skips) are counted (``lost_chunks``, ``lost_frames`` in
``/asr/status`` and the summary), warned about, and move the clock on, so later utterances
keep the time of their audio; an utterance heard across a loss is recognized from what arrived.
A loss longer than ``max_gap_s`` (1 s; a link down) ends the stream: one ``dropped`` result
covers the lost span and the utterance it cut off (not recognized: half a sentence is not one).
"""

import json
import math
import threading
import time
from typing import Callable

from binaural_ssl.audio import SAMPLE_RATE, validate_sample_rate
from binaural_ssl.domain import load_domain
from binaural_ssl.errors import AuditionError, ParameterError
from binaural_ssl.nodes.asr_services import AsrServices
from binaural_ssl.nodes.audio_input import AudioInput
from binaural_ssl.nodes.conversions import azimuth_of_pose
from binaural_ssl.nodes.node_main import log_at_exit, spin_node
from binaural_ssl.nodes.parameters import descriptor
from binaural_ssl.nodes.startup import log_when_matched, StartupTimer
from binaural_ssl.nodes.topics import (ASR_PARTIAL, ASR_RESULT, ASR_SENTENCE, ASR_STATUS, AUDIO,
                                       AUDIO_QOS, ESTIMATE_QOS, RESULT_QOS, SSL_AZIMUTH,
                                       STATUS_QOS)
from binaural_ssl.ranges import Range
from binaural_ssl.speech import POLICIES
from binaural_ssl.speech.azimuths import AzimuthHistory
from binaural_ssl.speech.docks import RANGES as DOCKS_RANGES
from binaural_ssl.speech.endpoint import (EARLY, EARLY_MIN_MARGIN, EARLY_PAUSE_S,
                                          EarlyCommitRule,
                                          Endpointer, HELD, PARTIAL, RANGES as ENDPOINT_RANGES,
                                          SNAPSHOTS)
from binaural_ssl.speech.engines import check_whisper_model, DEFAULT_ENGINE, ENGINES
from binaural_ssl.speech.worker import (default_detector_factory, default_pipeline_factory,
                                        dropped_result, prestart_recognizer, ProcessRecognizer,
                                        QueuedUtterance, result_status, SHUTDOWN_TIMEOUT_S,
                                        take_prestarted, ThreadRecognizer)
from geometry_msgs.msg import PoseWithCovarianceStamped
import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import Int16MultiArray, String

ASR_RATE_HZ = 16000
# The node's own parameters (``binaural_ssl.ranges``); the recognizer's come from the core.
NODE_RANGES = {
    'queue_size': Range(1, 100, '', 'utterances waiting for recognition before new ones are '
                        'dropped'),
    'azimuth_max_age_s': Range(0.0, 60.0, 's', 'ssl channel: ignore /ssl/azimuth older than '
                               'this before the utterance end'),
    'shutdown_timeout_s': Range(0.0, 300.0, 's', 'on SIGINT, wait this long for the results '
                                'still pending (then they are dropped)'),
}


class AsrBridgeNode(Node):
    """Detect utterances in ``/audio/stereo``; recognize them off the callback thread."""

    def __init__(self, *, detector_factory: Callable | None = None,
                 pipeline_factory: Callable | None = None, **kwargs):
        self._startup = StartupTimer()
        super().__init__('asr_bridge_node', **kwargs)
        self._declare_parameters()
        value = self.get_parameter
        self.sample_rate_hz = validate_sample_rate(value('sample_rate_hz').value)
        self.channel = value('channel').value
        if self.channel not in POLICIES:
            raise AuditionError(
                f'channel must be one of {", ".join(POLICIES)}, got {self.channel!r}')
        engine = value('engine').value
        if engine not in ENGINES:
            raise AuditionError(f'engine must be one of {", ".join(sorted(ENGINES))}, got '
                                f'{engine!r}')
        whisper_model_path = value('whisper_model_path').value
        check_whisper_model(engine, whisper_model_path)     # a bad folder: one line, at once
        domain = load_domain(value('domain_path').value or None)
        # The domain swap and muting (services, domain_path at run time; in /asr/status).
        self._controls = AsrServices(
            self, sentences=domain, path=value('domain_path').value,
            on_change=lambda: self._publish_status(self._recognizer.status))
        # Publishers first, so that discovery runs while the detector and the recognizer load;
        # the subscriptions last: no callback runs before the constructor returns, and audio
        # sent meanwhile would wait in a history of 50 chunks (~3 s).
        self._sentence_pub = self.create_publisher(String, ASR_SENTENCE, RESULT_QOS)
        self._result_pub = self.create_publisher(String, ASR_RESULT, RESULT_QOS)
        self._partial_pub = self.create_publisher(String, ASR_PARTIAL, RESULT_QOS)
        self._status_pub = self.create_publisher(String, ASR_STATUS, STATUS_QOS)
        self._input = AudioInput(self.get_logger(), sample_rate_hz=self.sample_rate_hz,
                                 to_rate_hz=ASR_RATE_HZ, max_gap_s=1.0)
        self._outcomes = {'utterances': 0, 'accepted': 0, 'confirm': 0, 'rejected': 0,
                          'dropped': 0, 'snapshots': 0, 'early': 0}
        detector_factory = detector_factory or default_detector_factory
        pipeline_factory = pipeline_factory or default_pipeline_factory
        pipeline_kwargs = {'domain': domain, 'sample_rate_hz': ASR_RATE_HZ,
                           'channel': self.channel, 'nbest': value('nbest').value,
                           'reject_threshold': value('reject_threshold').value,
                           'min_gap': value('min_gap').value,
                           'min_margin': value('min_margin').value, 'engine': engine,
                           'whisper_model_path': whisper_model_path}
        worker = value('worker').value
        self._lock = threading.Lock()
        prestarted = take_prestarted()
        if worker == 'process':
            self._recognizer = ProcessRecognizer(
                pipeline_factory, pipeline_kwargs, maxsize=value('queue_size').value,
                channel=self.channel, on_result=self._publish_safely,
                on_error=lambda text: self.get_logger().error(text), worker=prestarted,
                on_ready=lambda: self._startup.mark('model'), on_status=self._publish_status,
                on_domain=self._controls.on_domain)
        elif worker == 'thread':
            if prestarted is not None:
                prestarted.discard()
            self._recognizer = ThreadRecognizer(
                pipeline_factory(**pipeline_kwargs), maxsize=value('queue_size').value,
                channel=self.channel, on_result=self._publish_safely,
                on_domain=self._controls.on_domain)
        else:
            raise AuditionError(f'worker must be process or thread, got {worker!r}')
        # The detector is built, and /audio/stereo heard, while the recognizer process still
        # builds the pipeline: utterances wait in its queue, so the talker need not wait.
        pause_s, every_s = value('early_end_pause_s').value, value('partial_every_s').value
        self._endpoint = Endpointer(
            detector_factory, sample_rate_hz=ASR_RATE_HZ,
            rule=EarlyCommitRule.for_domain(domain,
                                            min_margin=value('early_end_min_margin').value),
            **({'early_pause_s': pause_s} if pause_s > 0 else {}),
            **({'partial_every_s': every_s} if every_s > 0 else {}))
        if worker == 'thread':
            self._startup.mark('model')
        self._queue_size = value('queue_size').value
        self._azimuths = AzimuthHistory()
        self._controls.start(self._recognizer)
        # The subscriptions last: no callback runs before the constructor returns, and audio
        # sent earlier would wait in a history of 50 chunks (~3 s), which a busy machine
        # outlasts (9 s seen at load 20: two sentences never heard, uncounted). A source that
        # waits for its subscribers (the virtual room) now waits for the bridge to listen.
        self._audio_sub = self.create_subscription(
            Int16MultiArray, AUDIO, self._on_audio, AUDIO_QOS)
        if self.channel == 'ssl':
            self._azimuth_sub = self.create_subscription(
                PoseWithCovarianceStamped, SSL_AZIMUTH, self._on_azimuth, ESTIMATE_QOS)

        self.get_logger().info(
            f'recognizing {len(domain)} domain sentences from /audio/stereo at '
            f'{self.sample_rate_hz} Hz, channel {self.channel}, in a {worker}'
            + (f', Whisper model {whisper_model_path}' if whisper_model_path else ''))
        log_when_matched(self, self._startup, lambda: self._recognizer.ready
                         and self._audio_sub.get_publisher_count() > 0,
                         on_ready=lambda: self._input.listening(
                             self.get_clock().now().nanoseconds * 1e-9))
        # Ends the node (one line, exit 1) if the pipeline cannot be built; on the steady clock,
        # as sim time may stand still. It also wakes the executor, as Python raises
        # KeyboardInterrupt only between waits.
        self._watch = self.create_timer(0.2, self._check_recognizer,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _declare_parameters(self) -> None:
        self.declare_parameters('', [
            ('sample_rate_hz', ASR_RATE_HZ, descriptor(
                SAMPLE_RATE, 'rate of /audio/stereo (Hz); resampled to 16 kHz for the ASR',
                read_only=True)),
            ('domain_path', '', descriptor(
                description='domain sentences file; empty = config/domain_sentences.txt; set '
                            'at run time: checked, then swapped in between two utterances')),
            ('channel', 'louder', descriptor(
                description='ear selection: ' + ' | '.join(POLICIES), read_only=True,
                choices=POLICIES)),
            ('engine', DEFAULT_ENGINE, descriptor(
                description='domain-independent recognizer: whisper (Whisper tiny.en, pure '
                            'DOCKS) | pocketsphinx (general en-US LM + grammar hypothesis); '
                            'NaN thresholds take its calibrated defaults', read_only=True,
                choices=tuple(sorted(ENGINES)))),
            ('whisper_model_path', '', descriptor(
                description='engine whisper: a CTranslate2 Whisper model folder (model.bin, '
                            'config.json, tokenizer.json); empty = the shipped tiny.en. NaN '
                            "thresholds are tiny.en's", read_only=True)),
            ('nbest', 10, descriptor(DOCKS_RANGES['nbest'], read_only=True)),
            ('queue_size', 4, descriptor(NODE_RANGES['queue_size'], read_only=True)),
            ('worker', 'process', descriptor(
                description='where recognition runs: process (default: never starves the '
                            'audio callback) | thread', read_only=True,
                choices=('process', 'thread'))),
            ('reject_threshold', math.nan, descriptor(
                description=f'{DOCKS_RANGES["reject_threshold"].meaning}, 0..1; NaN = the '
                            'calibrated default', read_only=True)),
            ('min_gap', math.nan, descriptor(
                description='smallest accepted verification score of the worst word against '
                            'the phone loop (default mode: its gap minus the median of the '
                            "utterance's other words, x sqrt(frames); pure DOCKS: nat per "
                            'frame); NaN = the calibrated default', read_only=True)),
            ('min_margin', math.nan, descriptor(
                description="smallest accepted N-best margin: the chosen sentence's fit "
                            'to the audio minus that of the best reading outside the domain '
                            "(pocketsphinx: the grammar path's acoustic score per sqrt(frame); "
                            'whisper: its log probability per token); NaN = the calibrated '
                            'default', read_only=True)),
            ('azimuth_max_age_s', 3.0, descriptor(NODE_RANGES['azimuth_max_age_s'])),
            ('early_end_pause_s', EARLY_PAUSE_S, descriptor(
                ENDPOINT_RANGES['early_end_pause_s'], read_only=True)),
            ('early_end_min_margin', EARLY_MIN_MARGIN, descriptor(
                ENDPOINT_RANGES['early_end_min_margin'], read_only=True)),
            ('partial_every_s', 0.0, descriptor(ENDPOINT_RANGES['partial_every_s'],
                                                read_only=True)),
            ('shutdown_timeout_s', SHUTDOWN_TIMEOUT_S, descriptor(
                NODE_RANGES['shutdown_timeout_s'], read_only=True)),
        ])

    def _check_recognizer(self) -> None:
        if self._recognizer.startup_error is not None:
            raise AuditionError(self._recognizer.startup_error)
        if self._input.settled():
            self._release()                # the burst is over

    def _release(self) -> None:
        """Submit the utterances held (``AudioInput.hold``), each dated from its anchor now."""
        for utterance, anchor_s in self._input.release():
            self._submit_all([utterance], anchor_s=anchor_s)

    @property
    def counts(self) -> dict:
        """Return the node's counters: chunks read and lost, utterances and their outcomes."""
        with self._lock:
            outcomes = dict(self._outcomes)
        return {'chunks': self._input.chunks, 'dropped_malformed': self._input.dropped_malformed,
                'dropped_no_clock': self._input.dropped_no_clock,
                'dropped_rate_mismatch': self._input.dropped_rate_mismatch,
                'lost_chunks': self._input.loss.lost_chunks,
                'lost_frames': self._input.loss.lost_frames,
                'estimated_lost_frames': self._input.shortfall.estimated_lost_frames, **outcomes}

    # -- callbacks (DDS thread: cheap only) -------------------------------------------------
    def _on_azimuth(self, msg: PoseWithCovarianceStamped) -> None:
        try:
            azimuth_deg = math.degrees(azimuth_of_pose(msg))
        except ParameterError as exc:
            self.get_logger().warning(f'ignored /ssl/azimuth: {exc}', throttle_duration_sec=2.0)
            return
        self._azimuths.add(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9, azimuth_deg)

    def _on_audio(self, msg: Int16MultiArray) -> None:
        chunk = self._input.read(msg, self.get_clock().now().nanoseconds * 1e-9)
        if chunk is None:
            return
        if chunk.new_stream:
            # A new stream (start, gap, clock jump): finish what was heard of the old one and
            # restart the detector so its times count from the new anchor.
            heard = self._endpoint.restart()
            self._release()                                   # what a burst held, first
            if chunk.gap and chunk.lost_frames and chunk.lost_from_s is not None:
                self._drop_lost_span(chunk, heard)
            else:
                self._submit_all(heard, anchor_s=chunk.previous_anchor_s)
            self._controls.mute.new_stream()
        self._controls.mute.heard(chunk.audio.shape[0] / ASR_RATE_HZ)   # the detector's time
        if chunk.audio.shape[0]:
            # A snapshot is recognized only by an idle recognizer: it never waits in line, and
            # goes at once (its recognition is matched to its utterance by the anchor it was
            # taken at). Whole utterances heard in a burst wait for its end: timed from the
            # anchor it is still moving, they would be stamped late, overlapping those after.
            utterances, ready = self._endpoint.push(
                chunk.audio, anchor_s=chunk.anchor_s,
                idle=not self._recognizer.status['pending'])
            snapshots = [u for u in utterances if getattr(u, 'kind', 'final') in SNAPSHOTS]
            self._submit_all(snapshots, anchor_s=chunk.anchor_s)
            for utterance in utterances:
                if getattr(utterance, 'kind', 'final') not in SNAPSHOTS:
                    self._input.hold(utterance)
            for where, result in ready:
                self._publish(where, result)
        if not chunk.burst:
            self._release()

    def _drop_lost_span(self, chunk, cut_off) -> None:
        """Give a long loss, and the utterance it cut off (if any), one ``dropped`` result."""
        lost_s = chunk.lost_frames / self.sample_rate_hz
        starts = [chunk.previous_anchor_s + float(u.start_s) for u in cut_off]
        with self._lock:
            self._outcomes['utterances'] += len(cut_off)
        what = 'the utterance it cut off is not recognized' if cut_off else \
            'nothing said then was heard'
        start_s = min(starts, default=chunk.lost_from_s)
        # Up to where the audio resumed: the new stream's anchor.
        self._publish_result(dropped_result(
            start_s, max(start_s, chunk.anchor_s),
            f'dropped: {lost_s:.1f} s of audio lost in transit ({what})'))

    def _submit_all(self, utterances, *, anchor_s: float | None) -> None:
        for utterance in utterances:
            kind = getattr(utterance, 'kind', 'final')
            if not self._controls.mute.admits(utterance.start_s, utterance.end_s,
                                              count=kind not in SNAPSHOTS):
                self._publish_status(self._recognizer.status)   # heard while muted: counted
                continue
            with self._lock:
                self._outcomes['snapshots' if kind in SNAPSHOTS else 'utterances'] += 1
            if kind == HELD:
                continue    # its snapshot's recognition answers it
            start_s = anchor_s + float(utterance.start_s)
            end_s = anchor_s + float(utterance.end_s)
            azimuth_deg = None
            if self.channel == 'ssl':
                azimuth_deg = self._azimuths.during(
                    start_s, end_s, max_age_s=self.get_parameter('azimuth_max_age_s').value)
            item = QueuedUtterance(utterance.audio, start_s, end_s, azimuth_deg,
                                   getattr(utterance, 'noise_floor', None), time.time(), kind)
            refused = self._recognizer.submit(item)
            if refused is not None:
                self._publish_result(dropped_result(
                    start_s, end_s, f'dropped: {refused.format(queue_size=self._queue_size)}',
                    kind=kind))

    def _publish_safely(self, result: dict) -> None:
        try:
            self._publish_result(result)
            self._publish_status(self._recognizer.status)
        except Exception as exc:   # noqa: B902 - the context may be shutting down
            self.get_logger().warning(f'could not publish a result: {exc}')

    def _publish_status(self, status: dict) -> None:
        """Publish ``/asr/status``: the recognizer's state, restarts and the node's counts."""
        try:
            self._status_pub.publish(String(data=json.dumps(
                {**status, **self.counts, **self._controls.status})))
        except Exception:   # noqa: B902 - the context may be shutting down
            pass

    def _publish_result(self, result: dict) -> None:
        """Publish a recognition (or a drop) where ``Endpointer.settle`` says it goes."""
        for where, settled in self._endpoint.settle(result):
            self._publish(where, settled)

    def _publish(self, where: str, result: dict) -> None:
        if where == PARTIAL:
            self._partial_pub.publish(String(data=json.dumps(result, default=_json_default)))
            return
        status = result_status(result)
        with self._lock:
            self._outcomes[status] += 1
            if where == EARLY:
                self._outcomes['utterances'] += 1
                self._outcomes['early'] += 1
        result = dict(result, status=status)
        self._result_pub.publish(String(data=json.dumps(result, default=_json_default)))
        if status == 'accepted':
            self._sentence_pub.publish(String(data=result['sentence']))
            self.get_logger().info(f'heard: "{result["sentence"]}"')
        else:
            reason = str(result.get('reason'))
            # A drop's reason already starts with 'dropped:'.
            self.get_logger().info(reason if reason.startswith(status) else f'{status}: {reason}')

    def destroy_node(self) -> None:
        """Stop the worker (after the queued utterances), log the counters, destroy the node."""
        if self._input.clock.anchor_s is not None and not self._input.rate_check.mismatch:
            for utterance in self._endpoint.restart():   # one cut short is still heard
                self._input.hold(utterance)
            self._release()
        self._recognizer.close(self.get_parameter('shutdown_timeout_s').value)
        log_at_exit(self, lambda: ', '.join(f'{v} {k}' for k, v in self.counts.items()))
        super().destroy_node()


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f'not JSON serializable: {type(value).__name__}')


def main(args: list[str] | None = None) -> int:
    """Run the ASR bridge (``asr_bridge_node --ros-args --params-file ...``)."""
    # Ctrl-C arrives as KeyboardInterrupt (spin_node), so the utterances still being
    # recognized are published before the context goes away.
    prestart_recognizer()
    return spin_node(AsrBridgeNode, name='asr_bridge_node', args=args)


if __name__ == '__main__':
    raise SystemExit(main())
