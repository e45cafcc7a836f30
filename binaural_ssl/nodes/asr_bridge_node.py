"""
The ASR bridge: ``/audio/stereo`` -> utterance detector -> speech pipeline -> ``/asr/*``.

The DDS callback only converts the message and pushes it into the streaming
``binaural_ssl.speech.UtteranceDetector`` (cheap), so audio is never dropped while a sentence is
being decoded. Each detected utterance goes into a bounded queue served by a recognizer
*process* running ``binaural_ssl.speech.SpeechPipeline.recognize`` (a thread would not do: the
decoder holds the GIL for seconds and audio chunks would be lost meanwhile). Every detected
utterance yields exactly one ``/asr/result`` (std_msgs/String, a JSON object): accepted,
rejected (``sentence`` null, ``reason`` says why) or dropped because the queue was full
(``reason`` starts with ``dropped``). Accepted sentences also go out on ``/asr/sentence``.

With ``channel: ssl`` the bridge also listens to ``/ssl/azimuth`` and passes the head-relative
azimuth of the talker during the utterance (the circular mean of the estimates stamped inside
it, else the latest one at most ``azimuth_max_age_s`` old) so the pipeline can pick the ear
facing the talker; with no estimate at all the louder ear is used (``azimuth_deg`` null).

Times in ``/asr/result`` (``start_s``, ``end_s``) are on the node clock (sim time under bag
replay), from the same audio clock as the SSL node: arrival of the first chunk minus its
duration, plus samples counted, moved back where chunks arrive in a burst so that no time lies
after its arrival. Chunks that never arrived (the publisher's frame counter skips, as the SSL
node reads it) are counted (``lost_chunks``, ``lost_frames`` in ``/asr/status`` and the
summary), warned about, and move the clock on, so later utterances keep the time of their
audio; an utterance heard across a loss is recognized from what arrived.
"""

from collections import deque
import json
import math
import multiprocessing
import os
import queue
import signal
import threading
import time
from typing import Callable

from binaural_ssl.audio import SAMPLE_RATE, to_float32, validate_sample_rate
from binaural_ssl.audio_stream import AudioClock, FrameLoss, StreamingResampler
from binaural_ssl.domain import load_domain
from binaural_ssl.errors import AudioFormatError, AuditionError
from binaural_ssl.nodes.conversions import first_frame_of, msg_to_stereo
from binaural_ssl.nodes.node_main import spin_node
from binaural_ssl.nodes.parameters import descriptor
from binaural_ssl.nodes.startup import log_when_matched, StartupTimer
from binaural_ssl.nodes.topics import (ASR_RESULT, ASR_SENTENCE, ASR_STATUS, AUDIO, AUDIO_QOS,
                                       ESTIMATE_QOS, RESULT_QOS, SSL_AZIMUTH, STATUS_QOS)
from binaural_ssl.ranges import Range
from binaural_ssl.speech import POLICIES
from binaural_ssl.speech.docks import RANGES as DOCKS_RANGES
from binaural_ssl.speech.engines import DEFAULT_ENGINE, ENGINES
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
}
# Why an utterance was not queued for recognition (the reason of its 'dropped' result).
QUEUE_FULL = 'recognition queue full ({queue_size} utterances waiting)'
NOT_RUNNING = 'the recognizer process is not running'
RESTARTED = 'dropped: recognizer restarted (it died while decoding this utterance)'
SHUTTING_DOWN = 'dropped: the node is shutting down'
RESTART_BACKOFF_S = (0.5, 1.0, 2.0, 4.0, 8.0, 15.0, 30.0)
"""Wait before restarting a dead recognizer, by consecutive failures."""
SHUTDOWN_TIMEOUT_S = 1.0
"""How long a stopping node waits for results still being decoded (SIGINT ends it within 2 s)."""
# Utterances in flight to the recognizer process at most (queue_size's upper bound, plus the one
# being decoded); the node's own queue_size is enforced by counting.
MAX_IN_FLIGHT = 101


def default_detector_factory(*, sample_rate_hz: int):
    """Build the real ``UtteranceDetector`` (imported here so tests can run without it)."""
    from binaural_ssl.speech import UtteranceDetector

    return UtteranceDetector(sample_rate_hz=sample_rate_hz)


def default_pipeline_factory(*, domain: list[str], sample_rate_hz: int, channel: str,
                             nbest: int, reject_threshold: float = math.nan,
                             min_gap: float = math.nan, min_margin: float = math.nan,
                             engine: str = DEFAULT_ENGINE):
    """
    Build the real ``SpeechPipeline`` (recognizer ``engine`` + DOCKS matching).

    A NaN ``reject_threshold``, ``min_gap`` or ``min_margin`` (a ROS parameter has no other
    way to say it) means the engine's calibrated default (``CALIBRATED``).
    """
    from binaural_ssl.speech import SpeechConfig, SpeechPipeline
    from binaural_ssl.speech.calibration import CALIBRATED

    def setting(value: float):
        return CALIBRATED if math.isnan(value) else value

    config = SpeechConfig(channel=channel, nbest=nbest,
                          reject_threshold=setting(reject_threshold),
                          min_gap=setting(min_gap), min_margin=setting(min_margin))
    return SpeechPipeline(domain, config, engine=engine, sample_rate_hz=sample_rate_hz)


def result_status(result: dict) -> str:
    """Return 'accepted', 'rejected' or 'dropped' for an ``/asr/result`` dict."""
    if result.get('sentence') is not None:
        return 'accepted'
    return 'dropped' if str(result.get('reason') or '').startswith('dropped') else 'rejected'


def circular_mean_deg(azimuths_deg) -> float:
    """Return the circular mean of angles in degrees."""
    radians = np.radians(np.asarray(azimuths_deg, dtype=np.float64))
    return float(np.degrees(math.atan2(np.sin(radians).mean(), np.cos(radians).mean())))


def dropped_result(start_s: float, end_s: float, reason: str) -> dict:
    """Return the ``/asr/result`` of an utterance that was not recognized (dropped, error)."""
    return {'start_s': start_s, 'end_s': end_s, 'sentence': None, 'channel': None,
            'hypotheses': [], 'distance': None, 'confidence': 0.0, 'reason': reason}


def recognize_item(pipeline, item: tuple, *, channel: str) -> dict:
    """
    Recognize one queued utterance; return its ``/asr/result`` dict.

    ``item`` is ``(audio, start_s, end_s, azimuth_deg, noise_floor[, detected_at])``. The
    result carries wall-clock stamps (UNIX s) for latency: ``detected_at`` (when the
    detector closed the utterance, if the item holds it), ``recognition_started_at`` and
    ``recognition_finished_at``.
    """
    from binaural_ssl.speech.pipeline import channel_azimuth

    audio, start_s, end_s, azimuth_deg, noise_floor, *detected = item
    kwargs = {} if noise_floor is None else {'noise_floor': noise_floor}
    kwargs['azimuth_deg'] = channel_azimuth(channel, azimuth_deg)  # none: the louder ear
    started = time.time()
    try:
        result = pipeline.recognize(audio, start_s=start_s, end_s=end_s, **kwargs).to_dict()
    except AuditionError as exc:
        result = dropped_result(start_s, end_s, f'dropped: recognition failed: {exc}')
    if channel == 'ssl':
        result.setdefault('azimuth_deg', azimuth_deg)
    result.update(detected_at=detected[0] if detected else None,
                  recognition_started_at=started, recognition_finished_at=time.time())
    return result


class ThreadRecognizer:
    """Recognize queued utterances on a thread of this process (fakes in tests, light work)."""

    def __init__(self, pipeline, *, maxsize: int, channel: str, on_result: Callable):
        self._pipeline = pipeline
        self._channel = channel
        self._on_result = on_result
        self._queue: queue.Queue = queue.Queue(maxsize=maxsize)
        self._thread = threading.Thread(target=self._work, name='asr_worker', daemon=True)
        self._thread.start()

    ready = True            # the pipeline was built in the caller's thread
    startup_error = None

    @property
    def status(self) -> dict:
        """Return the state, restarts (a thread never restarts) and utterances waiting."""
        return {'recognizer': 'running', 'restarts': 0, 'pending': self._queue.qsize()}

    def submit(self, item: tuple) -> str | None:
        """Queue an utterance; return None, or why it was not queued."""
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            return QUEUE_FULL
        return None

    def _work(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            self._on_result(recognize_item(self._pipeline, item, channel=self._channel))

    def close(self, timeout_s: float = SHUTDOWN_TIMEOUT_S) -> None:
        """Finish the queued utterances (for at most ``timeout_s``) and stop."""
        try:
            self._queue.put(None, timeout=timeout_s)
        except queue.Full:
            return
        self._thread.join(timeout=timeout_s)


def _next_request(requests, parent: int):
    """Return the next request; None when told to stop or when the parent is gone."""
    while True:
        try:
            return requests.get(timeout=1.0)
        except queue.Empty:
            if os.getppid() != parent:   # the node died without telling us
                return None


def _recognizer_main(requests, results) -> None:
    """
    Body of the recognizer process: import, receive the pipeline's recipe, build it, serve.

    The process starts before the node knows its parameters (``prestart_recognizer``), so the
    speech modules are imported while the node starts; the first request is
    ``(factory, factory_kwargs, channel)``, then utterances follow, ``None`` ends.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # the parent shuts us down in order
    parent = os.getppid()
    try:
        import binaural_ssl.speech.pipeline  # noqa: F401 - the slow imports, ahead of the recipe
    except Exception as exc:   # noqa: B902 - reported to the parent as one line
        results.put(('error', f'{type(exc).__name__}: {exc}'))
        return
    recipe = _next_request(requests, parent)
    if recipe is None:
        return
    factory, factory_kwargs, channel = recipe
    try:
        pipeline = factory(**factory_kwargs)
    except Exception as exc:   # noqa: B902 - reported to the parent as one line
        results.put(('error', f'{type(exc).__name__}: {exc}'))
        return
    results.put(('ready', None))
    while True:
        item = _next_request(requests, parent)
        if item is None:
            results.put(('done', None))
            return
        results.put(('result', recognize_item(pipeline, item, channel=channel)))


class RecognizerProcess:
    """A started recognizer process and its two queues, not yet told what to build."""

    def __init__(self) -> None:
        context = multiprocessing.get_context('spawn')
        self.requests = context.Queue(maxsize=MAX_IN_FLIGHT)
        self.results = context.Queue()
        self.process = context.Process(target=_recognizer_main, name='asr_recognizer',
                                       daemon=True, args=(self.requests, self.results))
        self.process.start()

    def discard(self) -> None:
        """Stop the process unused."""
        try:
            self.requests.put(None, timeout=1.0)
        except (queue.Full, ValueError, OSError):
            pass
        self.process.join(timeout=5.0)
        if self.process.is_alive():
            self.process.terminate()


_PRESTARTED: list[RecognizerProcess] = []


def prestart_recognizer() -> None:
    """
    Start the recognizer process now, for the next node with ``worker: process`` to adopt.

    Its imports (and later the model) then load while this process initializes rclpy, builds
    the node and finds its peers, instead of after them.
    """
    if not _PRESTARTED:
        _PRESTARTED.append(RecognizerProcess())


def _take_prestarted() -> RecognizerProcess | None:
    return _PRESTARTED.pop() if _PRESTARTED else None


class ProcessRecognizer:
    """
    Recognize queued utterances in a supervised child process (the default).

    The decoder holds Python's GIL for seconds per utterance; in a thread it would starve the
    DDS callback and audio chunks would be lost. In its own process it cannot.

    Supervision: a child that dies is replaced, after a back-off (``RESTART_BACKOFF_S``, reset
    once a new child has recognized an utterance). Every utterance submitted gets one result:
    the one the child was decoding when it died gets ``dropped: recognizer restarted`` (it may
    be what killed it), the others are sent to the new child; utterances heard meanwhile wait
    for it, up to the queue's size. ``status`` says whether recognition runs.
    """

    def __init__(self, factory: Callable, factory_kwargs: dict, *, maxsize: int, channel: str,
                 on_result: Callable, on_error: Callable, startup_timeout_s: float = 120.0,
                 worker: RecognizerProcess | None = None,
                 on_ready: Callable[[], None] | None = None,
                 on_status: Callable[[dict], None] | None = None):
        self._recipe = (factory, factory_kwargs, channel)
        self._on_result = on_result
        self._on_error = on_error
        self._on_ready = on_ready
        self._on_status = on_status
        self._startup_timeout_s = startup_timeout_s
        # Waiting utterances plus the one being decoded, as a queue of ``maxsize`` would hold.
        self._max_in_flight = min(maxsize + 1, MAX_IN_FLIGHT)
        # Submitted and not yet answered, oldest first: the head is the one being decoded.
        self._pending: deque[tuple] = deque()
        self._lock = threading.Lock()
        self._closing = threading.Event()
        self._ready = threading.Event()
        self.restarts = 0
        self.state = 'starting'
        # Set when the first pipeline could not be built; the node ends with it (one line).
        self.startup_error: str | None = None
        self._worker = worker or RecognizerProcess()
        self._worker.requests.put(self._recipe)
        # Utterances may be submitted at once: they wait in the queue while the pipeline builds.
        self._reader = threading.Thread(target=self._supervise, name='asr_results', daemon=True)
        self._reader.start()

    @property
    def ready(self) -> bool:
        """Return True once the first pipeline is built."""
        return self._ready.is_set()

    @property
    def alive(self) -> bool:
        """Return True while a recognizer process runs."""
        return self._worker.process.is_alive()

    @property
    def status(self) -> dict:
        """Return the state (starting, running, restarting, failed), restarts, utterances."""
        with self._lock:
            return {'recognizer': self.state, 'restarts': self.restarts,
                    'pending': len(self._pending)}

    def _set_state(self, state: str) -> None:
        with self._lock:
            self.state = state
        if self._on_status is not None:
            self._on_status(self.status)

    def submit(self, item: tuple) -> str | None:
        """Queue an utterance; return None, or why it was not queued (full, or gone)."""
        with self._lock:
            if self.state == 'failed':
                return NOT_RUNNING
            if len(self._pending) >= self._max_in_flight:
                return QUEUE_FULL
            if self.state != 'restarting':     # else the next child gets it
                try:
                    self._worker.requests.put_nowait(item)
                except queue.Full:
                    return QUEUE_FULL
            self._pending.append(item)
        return None

    def _await_ready(self) -> str | None:
        """In the supervisor: wait for the child's pipeline; return why it failed, or None."""
        deadline = time.monotonic() + self._startup_timeout_s
        while not self._closing.is_set():
            try:
                kind, payload = self._worker.results.get(timeout=0.2)
            except queue.Empty:
                if not self._worker.process.is_alive():
                    return f'it exited (code {self._worker.process.exitcode})'
                if time.monotonic() > deadline:
                    self._worker.process.terminate()
                    return f'it did not start within {self._startup_timeout_s:.0f} s'
                continue
            return None if kind == 'ready' else str(payload)
        return 'the node is shutting down'

    def _serve(self) -> tuple[bool, int]:
        """Publish results until the child dies or the node closes: (died, results published)."""
        published = 0
        while True:
            try:
                kind, payload = self._worker.results.get(timeout=0.2)
            except queue.Empty:
                if not self._worker.process.is_alive():
                    return not self._closing.is_set(), published
                continue
            if kind == 'done':
                return False, published
            with self._lock:
                if self._pending:
                    self._pending.popleft()
            published += 1
            self._on_result(payload)

    def _start_child(self) -> str | None:
        """Build the pipeline in the current child; send it what waits; return why not."""
        why = self._await_ready()
        if why is not None:
            return why
        first = not self._ready.is_set()
        self._ready.set()
        if first and self._on_ready is not None:
            self._on_ready()
        with self._lock:
            if self.state == 'restarting':    # what waited for this child, oldest first
                for item in self._pending:
                    self._worker.requests.put(item)
            self.state = 'running'
        self._set_state('running')
        return None

    def _supervise(self) -> None:
        failures = 0
        while True:
            why = self._start_child()
            if why is not None and not self._ready.is_set():
                self.startup_error = f'the recognizer failed to start: {why}'
                self._set_state('failed')
                return
            lost = None
            if why is None:
                died, published = self._serve()
                if not died:
                    return
                failures = 0 if published else failures
                why = f'it died (exit code {self._worker.process.exitcode})'
                with self._lock:
                    lost = self._pending.popleft() if self._pending else None
            if self._closing.is_set():
                return
            delay_s = RESTART_BACKOFF_S[failures]
            failures = min(failures + 1, len(RESTART_BACKOFF_S) - 1)
            with self._lock:
                self.restarts += 1
                waiting = len(self._pending)
            self._set_state('restarting')
            self._on_error(f'recognizer down: {why}; restart {self.restarts} in {delay_s:g} s, '
                           f'{waiting} utterance(s) wait for it')
            if lost is not None:
                self._on_result(dropped_result(lost[1], lost[2], RESTARTED))
            # What the dead child never read must not hold this process at its exit.
            self._worker.requests.cancel_join_thread()
            if self._closing.wait(delay_s):
                return
            self._worker = RecognizerProcess()
            self._worker.requests.put(self._recipe)

    def close(self, timeout_s: float = SHUTDOWN_TIMEOUT_S) -> None:
        """
        Stop within about ``timeout_s``: results still coming are published, the rest dropped.

        Every utterance still pending then gets ``dropped: the node is shutting down``, so that
        each one submitted has its result.
        """
        self._closing.set()
        worker = self._worker
        try:
            worker.requests.put_nowait(None)
        except (queue.Full, ValueError, OSError):
            pass
        worker.requests.cancel_join_thread()   # a dead child never drains it: do not wait
        self._reader.join(timeout=timeout_s)
        if worker.process.is_alive():
            worker.process.terminate()
            worker.process.join(timeout=0.5)
        self._reader.join(timeout=0.5)        # it ends once it sees the child gone
        with self._lock:
            left, self._pending = list(self._pending), deque()
        for item in left:
            self._on_result(dropped_result(item[1], item[2], SHUTTING_DOWN))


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
        domain = load_domain(value('domain_path').value or None)
        # Topics first, so that discovery runs while the detector and the recognizer load. No
        # callback runs before the constructor returns (spinning starts after it); audio sent
        # meanwhile waits in the subscription's history (AUDIO_QOS: 50 chunks, ~3 s).
        self._sentence_pub = self.create_publisher(String, ASR_SENTENCE, RESULT_QOS)
        self._result_pub = self.create_publisher(String, ASR_RESULT, RESULT_QOS)
        self._status_pub = self.create_publisher(String, ASR_STATUS, STATUS_QOS)
        self.counts = {'chunks': 0, 'dropped_malformed': 0, 'lost_chunks': 0, 'lost_frames': 0,
                       'utterances': 0, 'accepted': 0, 'rejected': 0, 'dropped': 0}
        self._loss = FrameLoss()
        self._audio_sub = self.create_subscription(
            Int16MultiArray, AUDIO, self._on_audio, AUDIO_QOS)
        if self.channel == 'ssl':
            self._azimuth_sub = self.create_subscription(
                PoseWithCovarianceStamped, SSL_AZIMUTH, self._on_azimuth, ESTIMATE_QOS)
        detector_factory = detector_factory or default_detector_factory
        pipeline_factory = pipeline_factory or default_pipeline_factory
        self._detector_factory = detector_factory
        pipeline_kwargs = {'domain': domain, 'sample_rate_hz': ASR_RATE_HZ,
                           'channel': self.channel, 'nbest': value('nbest').value,
                           'reject_threshold': value('reject_threshold').value,
                           'min_gap': value('min_gap').value,
                           'min_margin': value('min_margin').value, 'engine': engine}
        worker = value('worker').value
        self._lock = threading.Lock()
        prestarted = _take_prestarted()
        if worker == 'process':
            self._recognizer = ProcessRecognizer(
                pipeline_factory, pipeline_kwargs, maxsize=value('queue_size').value,
                channel=self.channel, on_result=self._publish_safely,
                on_error=lambda text: self.get_logger().error(text), worker=prestarted,
                on_ready=lambda: self._startup.mark('model'), on_status=self._publish_status)
        elif worker == 'thread':
            if prestarted is not None:
                prestarted.discard()
            self._recognizer = ThreadRecognizer(
                pipeline_factory(**pipeline_kwargs), maxsize=value('queue_size').value,
                channel=self.channel, on_result=self._publish_safely)
        else:
            raise AuditionError(f'worker must be process or thread, got {worker!r}')
        # The detector is built, and /audio/stereo heard, while the recognizer process still
        # builds the pipeline: utterances wait in its queue, so the talker need not wait.
        self._detector = detector_factory(sample_rate_hz=ASR_RATE_HZ)
        if worker == 'thread':
            self._startup.mark('model')
        self._queue_size = value('queue_size').value
        self._resampler = None if self.sample_rate_hz == ASR_RATE_HZ else StreamingResampler(
            from_rate_hz=self.sample_rate_hz, to_rate_hz=ASR_RATE_HZ)
        self._audio_clock = AudioClock(sample_rate_hz=self.sample_rate_hz, max_gap_s=1.0)
        self._previous_anchor_s = 0.0
        self._azimuths: deque[tuple[float, float]] = deque(maxlen=200)   # (stamp_s, deg)

        self.get_logger().info(
            f'recognizing {len(domain)} domain sentences from /audio/stereo at '
            f'{self.sample_rate_hz} Hz, channel {self.channel}, in a {worker}')
        log_when_matched(self, self._startup, lambda: self._recognizer.ready
                         and self._audio_sub.get_publisher_count() > 0)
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
                description='domain sentences file; empty = config/domain_sentences.txt',
                read_only=True)),
            ('channel', 'louder', descriptor(
                description='ear selection: ' + ' | '.join(POLICIES), read_only=True,
                choices=POLICIES)),
            ('engine', DEFAULT_ENGINE, descriptor(
                description='domain-independent recognizer: whisper (Whisper tiny.en, pure '
                            'DOCKS) | pocketsphinx (general en-US LM + grammar hypothesis); '
                            'NaN thresholds take its calibrated defaults', read_only=True,
                choices=tuple(sorted(ENGINES)))),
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
        ])

    def _check_recognizer(self) -> None:
        if self._recognizer.startup_error is not None:
            raise AuditionError(self._recognizer.startup_error)

    # -- callbacks (DDS thread: cheap only) -------------------------------------------------
    def _on_azimuth(self, msg: PoseWithCovarianceStamped) -> None:
        q = msg.pose.pose.orientation
        azimuth_deg = math.degrees(2.0 * math.atan2(q.z, q.w))
        stamp_s = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        with self._lock:
            self._azimuths.append((stamp_s, azimuth_deg))

    def _azimuth_for(self, start_s: float, end_s: float) -> float | None:
        with self._lock:
            inside = [az for stamp, az in self._azimuths if start_s <= stamp <= end_s + 0.1]
            if inside:
                return circular_mean_deg(inside)
            max_age_s = self.get_parameter('azimuth_max_age_s').value
            recent = [az for stamp, az in self._azimuths if end_s - max_age_s <= stamp]
        return recent[-1] if recent else None

    def _on_audio(self, msg: Int16MultiArray) -> None:
        try:
            frames = msg_to_stereo(msg)
            if frames.shape[0] == 0:
                raise AudioFormatError('message holds 0 frames')
        except AudioFormatError as exc:
            self.counts['dropped_malformed'] += 1
            self.get_logger().warning(
                f'dropped /audio/stereo message ({self.counts["dropped_malformed"]} so far): '
                f'{exc}', throttle_duration_sec=2.0)
            return
        self.counts['chunks'] += 1
        lost = self._loss.push(first_frame_of(msg), frames.shape[0])
        if lost:
            self._audio_clock.skip(lost)
            with self._lock:
                self.counts['lost_chunks'] = self._loss.lost_chunks
                self.counts['lost_frames'] = self._loss.lost_frames
            self.get_logger().warning(self._loss.describe(lost, self.sample_rate_hz),
                                      throttle_duration_sec=2.0)
        now_s = self.get_clock().now().nanoseconds * 1e-9
        if self._audio_clock.push(now_s, frames.shape[0]):
            # A new stream (start, gap, clock jump): finish what was heard of the old one and
            # restart the detector so its times count from the new anchor.
            self._submit_all(self._detector.flush(), anchor_s=self._previous_anchor_s)
            self._detector = self._detector_factory(sample_rate_hz=ASR_RATE_HZ)
            if self._resampler is not None:
                self._resampler.reset()
        self._previous_anchor_s = self._audio_clock.anchor_s
        audio = to_float32(frames)
        if self._resampler is not None:
            audio = self._resampler.process(audio)
        if audio.shape[0]:
            self._submit_all(self._detector.push(audio), anchor_s=self._audio_clock.anchor_s)

    def _submit_all(self, utterances, *, anchor_s: float) -> None:
        for utterance in utterances:
            self.counts['utterances'] += 1
            start_s = anchor_s + float(utterance.start_s)
            end_s = anchor_s + float(utterance.end_s)
            azimuth_deg = self._azimuth_for(start_s, end_s) if self.channel == 'ssl' else None
            noise_floor = getattr(utterance, 'noise_floor', None)
            item = (utterance.audio, start_s, end_s, azimuth_deg, noise_floor, time.time())
            refused = self._recognizer.submit(item)
            if refused is not None:
                self._publish_result(dropped_result(
                    start_s, end_s, f'dropped: {refused.format(queue_size=self._queue_size)}'))

    def _publish_safely(self, result: dict) -> None:
        try:
            self._publish_result(result)
            self._publish_status(self._recognizer.status)
        except Exception as exc:   # noqa: B902 - the context may be shutting down
            self.get_logger().warning(f'could not publish a result: {exc}')

    def _publish_status(self, status: dict) -> None:
        """Publish ``/asr/status``: the recognizer's state, restarts and the node's counts."""
        with self._lock:
            counts = dict(self.counts)
        try:
            self._status_pub.publish(String(data=json.dumps({**status, **counts})))
        except Exception:   # noqa: B902 - the context may be shutting down
            pass

    def _publish_result(self, result: dict) -> None:
        status = result_status(result)
        with self._lock:
            self.counts[status] += 1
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
        self._recognizer.close()
        try:
            self.get_logger().info(', '.join(f'{v} {k}' for k, v in self.counts.items()))
        except Exception:   # noqa: B902 - logging may be gone at interpreter exit
            pass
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
