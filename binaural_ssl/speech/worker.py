"""
The ASR bridge's recognizer worker: queued utterances -> ``SpeechPipeline`` -> result dicts.

No rclpy: the node (``binaural_ssl.nodes.asr_bridge_node``) hands each detected utterance to a
worker as a :class:`QueuedUtterance` and publishes the result dicts it calls back with. Every
utterance submitted gets exactly one result: recognized (accepted or rejected by the pipeline),
or ``dropped`` with the reason (queue full, recognizer restarted, node shutting down).

- :class:`ProcessRecognizer` (the default): the pipeline in a supervised child process. The
  decoder holds Python's GIL for seconds per utterance; in a thread it would starve the node's
  audio callback. A child that dies is replaced after a back-off.
- :class:`ThreadRecognizer`: the pipeline on a thread of this process (fakes in tests, light
  work).
"""

from collections import deque
import math
import multiprocessing
import os
import queue
import signal
import threading
import time
from typing import Callable, NamedTuple

from binaural_ssl.errors import AuditionError
from binaural_ssl.speech.engines import DEFAULT_ENGINE, general_engine
import numpy as np
import numpy.typing as npt


class QueuedUtterance(NamedTuple):
    """One detected utterance waiting for recognition (times on the node's audio clock, s)."""

    audio: npt.NDArray[np.float32]
    """``(frames, 2)`` at the pipeline's rate."""
    start_s: float
    end_s: float
    azimuth_deg: float | None = None
    """The talker's head-relative azimuth during it (``channel: ssl``), None when unknown."""
    noise_floor: object | None = None
    """The detector's noise-floor estimate at its start (the pipeline's SNR), if any."""
    detected_at: float | None = None
    """Wall clock (UNIX s) when the detector closed it, for latency."""
    kind: str = 'final'
    """``final`` (a whole utterance) or a snapshot of an open one (``speech.detector``)."""


class DomainSwap(NamedTuple):
    """A new domain for the recognizer, taken between two utterances in the queue's order."""

    serial: int
    """Counts the swaps of a node (1, 2, ...); the recognizer answers with it."""
    sentences: list[str]


def apply_swap(pipeline, swap: DomainSwap):
    """Return ``(pipeline, None)`` for the swap's domain, or ``(the old pipeline, why)``."""
    if not hasattr(pipeline, 'with_domain'):
        return pipeline, f'{type(pipeline).__name__} cannot swap its domain'
    try:
        return pipeline.with_domain(swap.sentences), None
    except AuditionError as exc:
        return pipeline, str(exc)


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
MAX_SWAPS_WAITING = 16
SWAPS_FULL = f'{MAX_SWAPS_WAITING} domain swaps wait for the recognizer already'


def default_detector_factory(*, sample_rate_hz: int, **overrides):
    """Build the real ``UtteranceDetector`` (imported here so tests can run without it)."""
    from binaural_ssl.speech import UtteranceDetector

    return UtteranceDetector(sample_rate_hz=sample_rate_hz, **overrides)


def default_pipeline_factory(*, domain: list[str], sample_rate_hz: int, channel: str,
                             nbest: int, reject_threshold: float = math.nan,
                             min_gap: float = math.nan, min_margin: float = math.nan,
                             engine: str = DEFAULT_ENGINE, whisper_model_path: str = ''):
    """
    Build the real ``SpeechPipeline`` (recognizer ``engine`` + DOCKS matching).

    A NaN ``reject_threshold``, ``min_gap`` or ``min_margin`` (a ROS parameter has no other
    way to say it) means the engine's calibrated default (``CALIBRATED``: tiny.en's, also for
    another ``whisper_model_path``, a CTranslate2 Whisper folder; '' = the shipped tiny.en).
    """
    from binaural_ssl.speech import SpeechConfig, SpeechPipeline
    from binaural_ssl.speech.calibration import CALIBRATED

    def setting(value: float):
        return CALIBRATED if math.isnan(value) else value

    config = SpeechConfig(channel=channel, nbest=nbest,
                          reject_threshold=setting(reject_threshold),
                          min_gap=setting(min_gap), min_margin=setting(min_margin))
    if whisper_model_path:
        engine = general_engine(engine, nbest=nbest, whisper_model_path=whisper_model_path)
    return SpeechPipeline(domain, config, engine=engine, sample_rate_hz=sample_rate_hz)


def result_status(result: dict) -> str:
    """
    Return 'accepted', 'confirm', 'rejected' or 'dropped' for an ``/asr/result`` dict.

    Only 'accepted' carries a ``sentence`` to act on; 'confirm' (the pipeline's ``status``)
    names a likely sentence, too uncertain to act on, in ``candidate``.
    """
    if result.get('sentence') is not None:
        return 'accepted'
    if str(result.get('reason') or '').startswith('dropped'):
        return 'dropped'
    return 'confirm' if result.get('status') == 'confirm' else 'rejected'


def dropped_result(start_s: float, end_s: float, reason: str, *, kind: str = 'final') -> dict:
    """Return the ``/asr/result`` of an utterance that was not recognized (dropped, error)."""
    return {'start_s': start_s, 'end_s': end_s, 'sentence': None, 'channel': None,
            'hypotheses': [], 'distance': None, 'confidence': 0.0, 'reason': reason,
            'kind': kind}


def recognize_item(pipeline, item: 'QueuedUtterance', *, channel: str) -> dict:
    """
    Recognize one queued utterance; return its ``/asr/result`` dict.

    The result carries wall-clock stamps (UNIX s) for latency: ``detected_at`` (when the
    detector closed the utterance, if known), ``recognition_started_at`` and
    ``recognition_finished_at``.
    """
    from binaural_ssl.speech.pipeline import channel_azimuth

    kwargs = {} if item.noise_floor is None else {'noise_floor': item.noise_floor}
    kwargs['azimuth_deg'] = channel_azimuth(channel, item.azimuth_deg)   # none: the louder ear
    started = time.time()
    try:
        result = pipeline.recognize(item.audio, start_s=item.start_s, end_s=item.end_s,
                                    **kwargs).to_dict()
    except AuditionError as exc:
        result = dropped_result(item.start_s, item.end_s, f'dropped: recognition failed: {exc}')
    if channel == 'ssl':
        result.setdefault('azimuth_deg', item.azimuth_deg)
    result.update(kind=item.kind, detected_at=item.detected_at, recognition_started_at=started,
                  recognition_finished_at=time.time())
    return result


class ThreadRecognizer:
    """Recognize queued utterances on a thread of this process (fakes in tests, light work)."""

    def __init__(self, pipeline, *, maxsize: int, channel: str, on_result: Callable,
                 on_domain: Callable[[int, str | None], None] | None = None):
        self._pipeline = pipeline
        self._channel = channel
        self._on_result = on_result
        self._on_domain = on_domain
        self._maxsize = maxsize
        self._waiting = 0                   # utterances queued (swaps do not count)
        self._lock = threading.Lock()
        self._decoding: QueuedUtterance | None = None
        self._abandoned = False             # closed while decoding: later results are not sent
        self._queue: queue.Queue = queue.Queue()
        self._thread = threading.Thread(target=self._work, name='asr_worker', daemon=True)
        self._thread.start()

    ready = True            # the pipeline was built in the caller's thread
    startup_error = None

    @property
    def status(self) -> dict:
        """Return the state, restarts (a thread never restarts) and utterances waiting."""
        with self._lock:
            return {'recognizer': 'running', 'restarts': 0, 'pending': self._waiting}

    def submit(self, item: QueuedUtterance) -> str | None:
        """Queue an utterance; return None, or why it was not queued."""
        with self._lock:
            if self._waiting >= self._maxsize:
                return QUEUE_FULL
            self._waiting += 1
        self._queue.put(item)
        return None

    def swap_domain(self, swap: DomainSwap) -> str | None:
        """Queue a new domain for the utterances submitted after it; None (always taken)."""
        self._queue.put(swap)
        return None

    def _work(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            if isinstance(item, DomainSwap):
                self._pipeline, error = apply_swap(self._pipeline, item)
                if self._on_domain is not None:
                    self._on_domain(item.serial, error)
                continue
            with self._lock:
                abandoned = self._abandoned
                self._waiting -= 1
                self._decoding = None if abandoned else item
            if abandoned:           # taken just as close() drained the queue: answer it here
                self._on_result(dropped_result(item.start_s, item.end_s, SHUTTING_DOWN,
                                               kind=item.kind))
                return
            result = recognize_item(self._pipeline, item, channel=self._channel)
            with self._lock:
                if self._abandoned:
                    return
                self._decoding = None
            self._on_result(result)

    def close(self, timeout_s: float = SHUTDOWN_TIMEOUT_S) -> None:
        """
        Finish the queued utterances (for at most ``timeout_s``) and stop.

        Those still waiting or being decoded then get ``dropped: the node is shutting down``
        (the thread cannot be stopped: what it decodes after is not sent).
        """
        self._queue.put(None)
        self._thread.join(timeout=timeout_s)
        with self._lock:
            self._abandoned = True
            left = [] if self._decoding is None else [self._decoding]
        while True:
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                break
            if isinstance(item, QueuedUtterance):
                left.append(item)
        for item in left:
            self._on_result(dropped_result(item.start_s, item.end_s, SHUTTING_DOWN,
                                           kind=item.kind))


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
    ``(factory, factory_kwargs, channel)``, then utterances and domain swaps follow (each swap
    answered with ``('domain', (serial, error or None))``), ``None`` ends.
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
        if isinstance(item, DomainSwap):
            pipeline, error = apply_swap(pipeline, item)
            results.put(('domain', (item.serial, error)))
            continue
        results.put(('result', recognize_item(pipeline, item, channel=channel)))


class RecognizerProcess:
    """A started recognizer process and its two queues, not yet told what to build."""

    def __init__(self) -> None:
        context = multiprocessing.get_context('spawn')
        self.requests = context.Queue(maxsize=MAX_IN_FLIGHT + MAX_SWAPS_WAITING)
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


def take_prestarted() -> RecognizerProcess | None:
    """Return the process `prestart_recognizer` started, once; None if there is none."""
    return _PRESTARTED.pop() if _PRESTARTED else None


class ProcessRecognizer:
    """
    Recognize queued utterances in a supervised child process (the default).

    The decoder holds Python's GIL for seconds per utterance; in a thread it would starve the
    DDS callback and audio chunks would be lost. In its own process it cannot.

    Supervision: a child that dies, also while it loads its model, is replaced after a back-off
    (``RESTART_BACKOFF_S``, reset once a new child has recognized an utterance); a pipeline that
    cannot be built (it raises) is final: ``startup_error`` says why. Every utterance submitted
    gets one result: the one the child was decoding when it died gets ``dropped: recognizer
    restarted`` (it may be what killed it), the others are sent to the new child; utterances
    heard meanwhile wait for it, up to the queue's size. ``status`` says whether recognition
    runs. A domain swap (``swap_domain``) goes down the same queue, so the utterances submitted
    before it keep the old domain; the recipe takes the new domain at once, so a child started
    later is built with it, and a swap the child refuses puts the recipe back.
    """

    def __init__(self, factory: Callable, factory_kwargs: dict, *, maxsize: int, channel: str,
                 on_result: Callable, on_error: Callable, startup_timeout_s: float = 120.0,
                 worker: RecognizerProcess | None = None,
                 on_ready: Callable[[], None] | None = None,
                 on_status: Callable[[dict], None] | None = None,
                 on_domain: Callable[[int, str | None], None] | None = None):
        self._recipe = (factory, factory_kwargs, channel)
        self._on_domain = on_domain
        # Domain swaps, as (serial, sentences): the recipe's serial, the domain the current child
        # was built with and the one it uses, the swaps not yet answered.
        self._recipe_serial = 0
        self._built = self._in_use = (0, factory_kwargs.get('domain'))
        self._swaps: dict[int, list[str]] = {}
        self._on_result = on_result
        self._on_error = on_error
        self._on_ready = on_ready
        self._on_status = on_status
        self._startup_timeout_s = startup_timeout_s
        # Waiting utterances plus the one being decoded, as a queue of ``maxsize`` would hold.
        self._max_in_flight = min(maxsize + 1, MAX_IN_FLIGHT)
        # Submitted and not yet answered, oldest first: the head is the one being decoded.
        self._pending: deque[QueuedUtterance] = deque()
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

    def submit(self, item: QueuedUtterance) -> str | None:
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

    def swap_domain(self, swap: DomainSwap) -> str | None:
        """Send a new domain for the utterances submitted after it; None, or why it is not."""
        with self._lock:
            if self.state == 'failed':
                return NOT_RUNNING
            if len(self._swaps) >= MAX_SWAPS_WAITING:
                return SWAPS_FULL
            try:                             # a dead child's queue: the next child is built
                self._worker.requests.put_nowait(swap)   # from the recipe instead
            except queue.Full:
                return SWAPS_FULL
            self._swaps[swap.serial] = swap.sentences
            self._set_recipe_domain(swap.serial, swap.sentences)
        return None

    def _set_recipe_domain(self, serial: int, sentences: list[str]) -> None:
        factory, kwargs, channel = self._recipe
        self._recipe = (factory, {**kwargs, 'domain': sentences}, channel)
        self._recipe_serial = serial

    def _answered(self, serial: int, error: str | None) -> None:
        """Take the child's answer to a swap (the recipe goes back if it was refused)."""
        with self._lock:
            sentences = self._swaps.pop(serial, None)
            if error is None:
                self._in_use = (serial, sentences)
            elif serial == self._recipe_serial:
                self._set_recipe_domain(*self._in_use)
        if self._on_domain is not None:
            self._on_domain(serial, error)

    def _await_ready(self) -> tuple[str | None, bool]:
        """
        In the supervisor: wait for the child's pipeline; return ``(why it failed, died)``.

        ``died``: the child ended without a word (killed, crashed), which a restart may mend;
        a pipeline that raised, or one that did not start in time, is reported and final.
        """
        deadline = time.monotonic() + self._startup_timeout_s
        while not self._closing.is_set():
            try:
                kind, payload = self._worker.results.get(timeout=0.2)
            except queue.Empty:
                if not self._worker.process.is_alive():
                    code = self._worker.process.exitcode
                    return f'it died while loading (exit code {code})', True
                if time.monotonic() > deadline:
                    self._worker.process.terminate()
                    return f'it did not start within {self._startup_timeout_s:.0f} s', False
                continue
            return (None if kind == 'ready' else str(payload)), False
        return 'the node is shutting down', False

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
            if kind == 'domain':
                self._answered(*payload)
                continue
            with self._lock:
                if self._pending:
                    self._pending.popleft()
            published += 1
            self._on_result(payload)

    def _start_child(self) -> tuple[str | None, bool]:
        """Build the pipeline in the current child; send it what waits; ``_await_ready``'s."""
        why, died = self._await_ready()
        if why is not None:
            return why, died
        first = not self._ready.is_set()
        self._ready.set()
        if first and self._on_ready is not None:
            self._on_ready()
        with self._lock:
            restarted = self.state == 'restarting'
            if restarted:                     # what waited for this child, oldest first
                for item in self._pending:
                    self._worker.requests.put(item)
            self.state = 'running'
            # Built from the recipe: every swap up to its serial is in effect.
            superseded = [serial for serial in self._swaps if serial <= self._built[0]]
            for serial in superseded:
                del self._swaps[serial]
            if superseded:
                self._in_use = self._built
        if superseded and self._on_domain is not None:
            self._on_domain(self._built[0], None)
        self._set_state('running')
        return None, False

    def _supervise(self) -> None:
        failures = 0
        while True:
            why, died_loading = self._start_child()
            if why is not None and not died_loading and not self._ready.is_set():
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
                self._on_result(dropped_result(lost.start_s, lost.end_s, RESTARTED,
                                               kind=lost.kind))
            # What the dead child never read must not hold this process at its exit.
            self._worker.requests.cancel_join_thread()
            if self._closing.wait(delay_s):
                return
            worker = RecognizerProcess()
            with self._lock:                  # the recipe with the latest domain swap
                self._worker = worker
                worker.requests.put(self._recipe)
                self._built = (self._recipe_serial, self._recipe[1].get('domain'))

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
            self._on_result(dropped_result(item.start_s, item.end_s, SHUTTING_DOWN,
                                           kind=item.kind))
