"""The recognizer worker without rclpy: one result per utterance, queue bounds, restarts."""

import os
import signal
import threading
import time

from binaural_ssl.errors import AudioFormatError
from binaural_ssl.speech.azimuths import AzimuthHistory, circular_mean_deg
from binaural_ssl.speech.worker import (ProcessRecognizer, QueuedUtterance, recognize_item,
                                        result_status, ThreadRecognizer)
import numpy as np
import pytest


class EchoResult:
    """What a pipeline's RecognitionResult offers the worker."""

    def __init__(self, values: dict):
        self.values = values

    def to_dict(self) -> dict:
        """Return the result as the pipeline's dict."""
        return dict(self.values)


class EchoPipeline:
    """Accept every utterance as the first domain sentence, after ``delay_s``."""

    def __init__(self, *, domain=('go left',), delay_s: float = 0.0, **_):
        self.domain = list(domain)
        self.delay_s = delay_s

    def recognize(self, audio, *, start_s, end_s, azimuth_deg=None, **_):
        """Return an accepted result naming the azimuth the worker passed."""
        if not np.all(np.isfinite(audio)):
            raise AudioFormatError('utterance audio holds NaN or infinite samples')
        time.sleep(self.delay_s)
        return EchoResult({'start_s': start_s, 'end_s': end_s, 'sentence': self.domain[0],
                           'azimuth_passed': azimuth_deg, 'reason': None})


def echo_pipeline_factory(**kwargs):
    """Build an EchoPipeline (module level: the recognizer process imports it)."""
    return EchoPipeline(**kwargs)


def utterance(k: float, audio=None) -> QueuedUtterance:
    """Return a 0.5 s utterance starting at ``k`` s."""
    return QueuedUtterance(np.zeros((800, 2), np.float32) if audio is None else audio,
                           float(k), k + 0.5, detected_at=100.0 + k)


def collector():
    """Return ``(results, on_result, wait)``: a thread-safe list and a wait for its length."""
    results, lock = [], threading.Lock()

    def on_result(result):
        with lock:
            results.append(result)

    def wait(n, timeout_s=30.0):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with lock:
                if len(results) >= n:
                    return True
            time.sleep(0.01)
        return False

    return results, on_result, wait


def test_recognize_item_passes_the_ssl_azimuth_and_stamps_the_times():
    """ssl: the utterance's azimuth reaches recognize (none: 0, the louder ear) and the result."""
    result = recognize_item(EchoPipeline(), utterance(1.0)._replace(azimuth_deg=-40.0),
                            channel='ssl')
    assert (result['azimuth_passed'], result['azimuth_deg']) == (-40.0, -40.0)
    assert result['detected_at'] == 101.0
    assert result['recognition_started_at'] <= result['recognition_finished_at']
    assert recognize_item(EchoPipeline(), utterance(1.0), channel='ssl')['azimuth_passed'] == 0.0
    louder = recognize_item(EchoPipeline(), utterance(1.0), channel='louder')
    assert louder['azimuth_passed'] is None and 'azimuth_deg' not in louder


def test_a_recognition_error_is_a_drop_that_says_so():
    """The pipeline raising on one utterance: status dropped, the reason names the failure."""
    bad = utterance(1.0, np.full((800, 2), np.nan, np.float32))
    result = recognize_item(EchoPipeline(), bad, channel='louder')
    assert result_status(result) == 'dropped'
    assert result['reason'] == ('dropped: recognition failed: utterance audio holds NaN or '
                                'infinite samples')
    assert (result['start_s'], result['end_s'], result['sentence']) == (1.0, 1.5, None)


class GatedPipeline(EchoPipeline):
    """An EchoPipeline that decodes once ``gate`` (an Event) is set."""

    def __init__(self, gate: threading.Event):
        super().__init__()
        self.gate = gate
        self.decoding = threading.Event()
        """Set once a decode has begun (the worker took an utterance off its queue)."""

    def recognize(self, audio, **kwargs):
        """Wait for the gate, then echo."""
        self.decoding.set()
        self.gate.wait(30.0)
        return super().recognize(audio, **kwargs)


def test_the_thread_worker_answers_in_order_and_refuses_beyond_its_queue():
    """A queue of 2 behind a decode that holds: the fourth utterance is refused, three answered."""
    results, on_result, wait = collector()
    gate = threading.Event()
    pipeline = GatedPipeline(gate)
    worker = ThreadRecognizer(pipeline, maxsize=2, channel='louder', on_result=on_result)
    try:
        assert worker.submit(utterance(0)) is None
        assert pipeline.decoding.wait(30.0)      # the first is decoding: two more fit
        refusals = [worker.submit(utterance(k)) for k in (1, 2, 3)]
        assert refusals[:2] == [None, None]
        assert refusals[2] is not None and refusals[2].startswith('recognition queue full')
        gate.set()
        assert wait(3)
        assert [r['start_s'] for r in results] == [0.0, 1.0, 2.0]
    finally:
        gate.set()
        worker.close(timeout_s=5.0)


def test_the_process_worker_survives_a_kill_and_answers_every_utterance():
    """A child killed mid-queue: the one it decoded is dropped as restarted, the rest answered."""
    results, on_result, wait = collector()
    errors = []
    worker = ProcessRecognizer(echo_pipeline_factory, {'delay_s': 0.5}, maxsize=8,
                               channel='louder', on_result=on_result, on_error=errors.append)
    try:
        for k in range(4):
            assert worker.submit(utterance(k)) is None
        assert wait(1)
        os.kill(worker._worker.process.pid, signal.SIGKILL)
        assert wait(4, timeout_s=60.0)
        statuses = [result_status(r) for r in results]
        assert statuses.count('dropped') == 1 and statuses.count('accepted') == 3
        (lost,) = [r for r in results if result_status(r) == 'dropped']
        assert lost['reason'].startswith('dropped: recognizer restarted')
        assert sorted(r['start_s'] for r in results) == [0.0, 1.0, 2.0, 3.0]
        assert worker.restarts == 1 and errors and 'recognizer down' in errors[0]
    finally:
        worker.close(timeout_s=5.0)


def test_closing_answers_what_is_still_pending():
    """Closed with utterances waiting: each gets one result, the undecoded ones as shutdown."""
    results, on_result, _ = collector()
    worker = ProcessRecognizer(echo_pipeline_factory, {'delay_s': 2.0}, maxsize=8,
                               channel='louder', on_result=on_result, on_error=lambda _: None)
    for k in range(3):
        worker.submit(utterance(k))
    worker.close(timeout_s=0.5)
    assert sorted(r['start_s'] for r in results) == [0.0, 1.0, 2.0]
    assert {result_status(r) for r in results} <= {'accepted', 'dropped'}
    assert any(r['reason'] == 'dropped: the node is shutting down' for r in results)


def test_circular_mean_wraps():
    """Angles either side of 180 deg average to 180, not 0."""
    assert abs(circular_mean_deg([170.0, -170.0])) == pytest.approx(180.0)


def test_the_talker_azimuth_during_an_utterance():
    """The mean of the estimates inside; else the latest within max_age_s; else None."""
    history = AzimuthHistory(maxlen=3)
    assert history.during(0.0, 1.0, max_age_s=3.0) is None
    for stamp_s, azimuth_deg in ((0.5, 40.0), (1.0, 50.0), (5.0, -20.0)):
        history.add(stamp_s, azimuth_deg)
    assert len(history) == 3
    assert history.during(0.4, 1.0, max_age_s=3.0) == pytest.approx(45.0)
    assert history.during(5.5, 6.0, max_age_s=3.0) == -20.0          # the latest, 1 s old
    assert history.during(9.0, 9.5, max_age_s=3.0) is None           # too old
    history.add(6.0, 10.0)             # maxlen 3: the estimate at 0.5 s is forgotten
    assert history.during(0.45, 0.55, max_age_s=0.0) == 10.0         # none inside: the latest


def slow_loading_factory(**kwargs):
    """Build an EchoPipeline after 1.5 s, as a real recognizer loads its model."""
    time.sleep(1.5)
    return EchoPipeline(**kwargs)


def test_a_child_killed_while_loading_is_restarted_and_the_utterance_kept():
    """Killed before its pipeline was built: restarted, not failed; what waited is answered."""
    results, on_result, wait = collector()
    errors = []
    worker = ProcessRecognizer(slow_loading_factory, {}, maxsize=4, channel='louder',
                               on_result=on_result, on_error=errors.append)
    try:
        assert worker.submit(utterance(0)) is None
        time.sleep(0.5)                          # importing or building: not ready yet
        assert not worker.ready
        os.kill(worker._worker.process.pid, signal.SIGKILL)
        assert wait(1, timeout_s=60.0)
        assert worker.startup_error is None and worker.restarts == 1
        assert result_status(results[0]) == 'accepted' and results[0]['start_s'] == 0.0
        assert 'died while loading' in errors[0]
    finally:
        worker.close(timeout_s=5.0)


def test_a_confirm_is_its_own_status_and_never_carries_a_sentence():
    """The pipeline's confirm: status confirm; a result without a status stays rejected."""
    confirm = {'sentence': None, 'status': 'confirm', 'candidate': 'turn left',
               'reason': 'confirm: ...'}
    assert result_status(confirm) == 'confirm'
    assert result_status({'sentence': None, 'reason': 'out of domain'}) == 'rejected'
    assert result_status({'sentence': 'turn left', 'status': 'accepted'}) == 'accepted'


def test_closing_the_thread_worker_answers_what_is_still_pending():
    """Closed while it decodes: the one decoding and those waiting are dropped, once each."""
    results, on_result, wait = collector()
    gate = threading.Event()
    worker = ThreadRecognizer(GatedPipeline(gate), maxsize=4, channel='louder',
                              on_result=on_result)
    for k in range(3):
        assert worker.submit(utterance(k)) is None
    worker.close(timeout_s=0.2)
    assert sorted(r['start_s'] for r in results) == [0.0, 1.0, 2.0]
    assert {r['reason'] for r in results} == {'dropped: the node is shutting down'}
    gate.set()                               # the decode it abandoned ends: nothing more
    worker._thread.join(timeout=5.0)
    assert not worker._thread.is_alive() and len(results) == 3
