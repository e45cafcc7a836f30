"""asr_bridge_node in-process: one result per utterance, worker thread, queue, ssl policy."""

from dataclasses import dataclass
import json
import math
import os
import subprocess
import sys
import threading
import time

from binaural_ssl.errors import AuditionError, ModelError
from binaural_ssl.nodes.asr_bridge_node import AsrBridgeNode
from binaural_ssl.nodes.conversions import stereo_to_msg
from binaural_ssl.speech.worker import QueuedUtterance
from geometry_msgs.msg import PoseWithCovarianceStamped
import numpy as np
import pytest
from rclpy.parameter import Parameter
from ros_test_utils import domain_id, unique_domain_env, wait_until
from speech_test_utils import speech_like, stereo
from std_msgs.msg import Int16MultiArray, String

pytestmark = pytest.mark.ros
RATE = 16000


@dataclass
class FakeUtterance:
    """The fields of the core's Utterance."""

    start_s: float
    end_s: float
    audio: np.ndarray


class FakeDetector:
    """An utterance is a run of loud chunks (RMS > 0.01) ended by a quiet chunk."""

    def __init__(self, *, sample_rate_hz, **options):
        self.sample_rate_hz = sample_rate_hz
        self.frames = 0
        self.current = []
        self.start = None
        self.chunks = 0

    def push(self, chunk):
        """Return the utterances that ended in ``chunk``."""
        self.chunks += 1
        out = []
        loud = float(np.sqrt(np.mean(chunk ** 2))) > 0.01
        if loud:
            if self.start is None:
                self.start = self.frames
            self.current.append(chunk)
        elif self.start is not None:
            out = self.flush()
        self.frames += chunk.shape[0]
        return out

    def flush(self):
        """Return the utterance in progress, if any."""
        if self.start is None:
            return []
        audio = np.concatenate(self.current)
        utterance = FakeUtterance(self.start / self.sample_rate_hz,
                                  (self.start + audio.shape[0]) / self.sample_rate_hz, audio)
        self.current, self.start = [], None
        return [utterance]


@dataclass
class FakeResult:
    """A recognition result: accepted when loud (amplitude > 0.2), a confirm when medium."""

    values: dict

    def to_dict(self):
        """Return the result as the core's dict."""
        return dict(self.values)


class FakePipeline:
    """'Recognize' by amplitude; ``gate`` (an Event) blocks decoding until set."""

    def __init__(self, *, domain, sample_rate_hz, channel, nbest, reject_threshold, min_gap,
                 min_margin, engine, whisper_model_path):
        self.domain = domain
        self.channel = channel
        self.engine = engine
        self.whisper_model_path = whisper_model_path
        self.thresholds = (reject_threshold, min_gap, min_margin)
        self.gate = threading.Event()
        self.gate.set()
        self.entered = threading.Event()
        self.calls = []

    def recognize(self, audio, *, start_s, end_s, azimuth_deg=None, noise_floor=None):
        """Return a FakeResult after the gate opens."""
        self.entered.set()
        self.gate.wait(30.0)
        self.calls.append(azimuth_deg)
        peak = float(np.max(np.abs(audio)))
        loud = peak > 0.2
        if 0.1 < peak <= 0.2:
            return FakeResult({
                'start_s': start_s, 'end_s': end_s, 'sentence': None, 'channel': 'left',
                'hypotheses': ['a hypothesis'], 'distance': 0.2, 'confidence': 0.5,
                'status': 'confirm', 'candidate': self.domain[0],
                'reason': 'confirm: the words fit the audio worse than the reading'})
        return FakeResult({
            'start_s': start_s, 'end_s': end_s,
            'sentence': self.domain[0] if loud else None, 'channel': 'left',
            'hypotheses': ['a hypothesis'], 'distance': 0.1 if loud else 0.9,
            'confidence': 0.9 if loud else 0.1,
            'reason': None if loud else 'distance above threshold'})


def make_bridge(ros, *, overrides=()):
    """Start the bridge with fakes; return (node, detectors, pipeline)."""
    detectors, pipelines = [], []

    def detector_factory(**kwargs):
        detectors.append(FakeDetector(**kwargs))
        return detectors[-1]

    def pipeline_factory(**kwargs):
        pipelines.append(FakePipeline(**kwargs))
        return pipelines[-1]

    overrides = dict((('worker', 'thread'),) + tuple(overrides))
    node = AsrBridgeNode(detector_factory=detector_factory, pipeline_factory=pipeline_factory,
                         context=ros.context,
                         parameter_overrides=[Parameter(n, value=v) for n, v in overrides.items()])
    ros.add(node)
    return node, detectors, pipelines[0] if pipelines else None


def speak(pub, amplitude, *, chunks=8, chunk=1024):
    """Publish a tone burst then two quiet chunks (ends the fake utterance)."""
    t = np.arange(chunks * chunk) / RATE
    mono = amplitude * np.sin(2 * np.pi * 300 * t)
    audio = np.stack([mono, mono], axis=1).astype(np.float32)
    for start in range(0, audio.shape[0], chunk):
        pub.publish(stereo_to_msg(audio[start:start + chunk]))
    for _ in range(2):
        pub.publish(stereo_to_msg(np.zeros((chunk, 2), np.int16)))


def publisher(ros, msg_type, topic):
    """Return a probe publisher once the bridge has subscribed."""
    return ros.publisher(msg_type, topic, 50)


def test_every_utterance_gets_a_result_and_accepted_ones_a_sentence(ros):
    """A loud and a quiet utterance: two results, one sentence, statuses and times."""
    node, _, pipeline = make_bridge(ros)
    results = ros.collect(String, '/asr/result')
    sentences = ros.collect(String, '/asr/sentence')
    pub = publisher(ros, Int16MultiArray, '/audio/stereo')
    speak(pub, 0.5)
    speak(pub, 0.05)
    assert wait_until(lambda: len(results) == 2)
    first, second = (json.loads(m.data) for m in results)
    assert first['status'] == 'accepted' and first['sentence'] == pipeline.domain[0]
    assert second['status'] == 'rejected' and second['sentence'] is None and second['reason']
    assert first['end_s'] - first['start_s'] == pytest.approx(8 * 1024 / RATE)
    # The chunks came in one burst: the audio clock dates no sample after its arrival (it moves
    # its anchor back), so the second utterance starts after the first, at most 10 chunks later.
    assert first['start_s'] < second['start_s'] <= first['start_s'] + 10 * 1024 / RATE + 1e-6
    assert second['end_s'] <= ros.now_s() + 1e-6
    assert wait_until(lambda: len(sentences) == 1)
    assert sentences[0].data == pipeline.domain[0]
    assert node.counts['accepted'] == 1 and node.counts['rejected'] == 1


def test_a_confirm_is_offered_in_the_result_and_never_published_as_a_sentence(ros):
    """A confirm: its candidate in /asr/result, nothing on /asr/sentence, counted apart."""
    node, _, pipeline = make_bridge(ros)
    results = ros.collect(String, '/asr/result')
    sentences = ros.collect(String, '/asr/sentence')
    pub = publisher(ros, Int16MultiArray, '/audio/stereo')
    speak(pub, 0.15)
    speak(pub, 0.5)
    assert wait_until(lambda: len(results) == 2)
    first, second = (json.loads(m.data) for m in results)
    assert first['status'] == 'confirm' and first['sentence'] is None
    assert first['candidate'] == pipeline.domain[0]
    assert second['status'] == 'accepted'
    assert wait_until(lambda: len(sentences) == 1)
    time.sleep(0.2)
    assert [m.data for m in sentences] == [pipeline.domain[0]]
    assert node.counts['confirm'] == 1 and node.counts['accepted'] == 1
    assert node.counts['rejected'] == 0


def test_decoding_never_blocks_audio_and_a_full_queue_reports_drops(ros):
    """While decoding hangs, audio keeps flowing; overflow gives 'dropped' results."""
    node, detectors, pipeline = make_bridge(ros, overrides=[('queue_size', 1)])
    results = ros.collect(String, '/asr/result')
    pub = publisher(ros, Int16MultiArray, '/audio/stereo')
    pipeline.gate.clear()
    speak(pub, 0.5)
    assert pipeline.entered.wait(10.0)
    for _ in range(3):
        speak(pub, 0.5)
    # 4 x 10 chunks arrive although the worker is stuck on the first utterance.
    assert wait_until(lambda: detectors[-1].chunks == 40)
    assert wait_until(lambda: len(results) == 2)       # 1 decoding, 1 queued, 2 dropped
    dropped = [json.loads(m.data) for m in results]
    assert all(r['status'] == 'dropped' and r['reason'] ==
               'dropped: recognition queue full (1 utterances waiting)' for r in dropped)
    pipeline.gate.set()
    assert wait_until(lambda: len(results) == 4)
    statuses = sorted(json.loads(m.data)['status'] for m in results)
    assert statuses == ['accepted', 'accepted', 'dropped', 'dropped']
    assert node.counts['utterances'] == 4


def test_ssl_policy_passes_the_talker_azimuth(ros):
    """With channel ssl, the azimuth of /ssl/azimuth during the utterance reaches recognize."""
    node, _, pipeline = make_bridge(ros, overrides=[('channel', 'ssl')])
    results = ros.collect(String, '/asr/result')
    azimuth_pub = publisher(ros, PoseWithCovarianceStamped, '/ssl/azimuth')
    pub = publisher(ros, Int16MultiArray, '/audio/stereo')
    pose = PoseWithCovarianceStamped()
    pose.header.stamp = node.get_clock().now().to_msg()
    pose.pose.pose.orientation.z = math.sin(math.radians(-40) / 2)
    pose.pose.pose.orientation.w = math.cos(math.radians(-40) / 2)
    azimuth_pub.publish(pose)
    assert wait_until(lambda: len(node._azimuths) == 1)
    speak(pub, 0.5)
    assert wait_until(lambda: len(results) == 1)
    assert pipeline.calls == [pytest.approx(-40.0)]
    assert json.loads(results[0].data)['azimuth_deg'] == pytest.approx(-40.0)


def test_rejection_thresholds_reach_the_pipeline(ros):
    """The rejection thresholds default to NaN (the calibrated ones) and pass through."""
    _, _, pipeline = make_bridge(ros)
    assert len(pipeline.thresholds) == 3 and all(math.isnan(v) for v in pipeline.thresholds)
    _, _, pipeline = make_bridge(ros, overrides=[('reject_threshold', 0.8), ('min_gap', -7.1),
                                                 ('min_margin', -12.5)])
    assert pipeline.thresholds == (0.8, -7.1, -12.5)


def test_the_engine_parameter_reaches_the_pipeline(ros):
    """The recognizer is Whisper by default; 'pocketsphinx' passes through."""
    assert make_bridge(ros)[2].engine == 'whisper'
    assert make_bridge(ros, overrides=[('engine', 'pocketsphinx')])[2].engine == 'pocketsphinx'


def test_the_whisper_model_path_reaches_the_pipeline(ros, tmp_path):
    """'' (the shipped tiny.en) by default; a folder of one's own passes through."""
    from binaural_ssl.model_files import WHISPER_FILES

    assert make_bridge(ros)[2].whisper_model_path == ''
    for name in WHISPER_FILES:
        (tmp_path / name).write_text('{}')
    assert make_bridge(ros, overrides=[('whisper_model_path', str(tmp_path))])[2] \
        .whisper_model_path == str(tmp_path)


def test_a_bad_whisper_model_path_ends_the_node_in_one_line(tmp_path):
    """A missing folder or file, or a folder that is no Whisper model: exit 1, one line."""
    empty, garbage = tmp_path / 'empty', tmp_path / 'garbage'
    empty.mkdir()
    garbage.mkdir()
    for name in ('model.bin', 'config.json', 'tokenizer.json'):
        (garbage / name).write_text('not a model')
    for folder, message in [
            (tmp_path / 'absent', f'{tmp_path / "absent"}: no such Whisper model folder'),
            (empty, f'{empty / "model.bin"}: Whisper model file missing'),
            (garbage, f'the recognizer failed to start: ModelError: {garbage}: cannot load the '
                      'Whisper model')]:
        proc = subprocess.run(
            [sys.executable, '-m', 'binaural_ssl.nodes.asr_bridge_node', '--ros-args', '-p',
             f'whisper_model_path:={folder}'], capture_output=True, text=True, timeout=120,
            env=unique_domain_env())
        output = proc.stdout + proc.stderr
        errors = [line for line in output.splitlines() if 'error' in line.lower()]
        assert proc.returncode == 1, output
        assert len(errors) == 1 and errors[0].startswith(f'asr_bridge_node: error: {message}'), \
            output
        assert 'Traceback' not in output


def test_malformed_audio_is_counted_and_dropped(ros):
    """A message with a wrong layout is dropped and counted; the next audio is used."""
    node, detectors, _ = make_bridge(ros)
    pub = publisher(ros, Int16MultiArray, '/audio/stereo')
    msg = stereo_to_msg(np.zeros((64, 2), np.int16))
    msg.layout.dim[1].size = 3
    pub.publish(msg)
    pub.publish(Int16MultiArray())
    assert wait_until(lambda: node.counts['dropped_malformed'] == 2)
    pub.publish(stereo_to_msg(np.zeros((64, 2), np.int16)))
    assert wait_until(lambda: detectors[-1].chunks == 1)


def test_chunks_lost_in_transit_are_counted_by_the_frame_counter(ros):
    """A counter that skips two chunks: 2 chunks, 2048 frames lost, in the counts and status."""
    node, detectors, _ = make_bridge(ros)
    statuses = ros.collect(String, '/asr/status')
    pub = publisher(ros, Int16MultiArray, '/audio/stereo')
    quiet = np.zeros((1024, 2), np.int16)
    for first_frame in (0, 1024, 4096, 5120):           # 2048 and 3072 never sent
        pub.publish(stereo_to_msg(quiet, first_frame=first_frame))
    assert wait_until(lambda: detectors[-1].chunks == 4)
    assert node.counts['lost_chunks'] == 2 and node.counts['lost_frames'] == 2048
    pub.publish(stereo_to_msg(quiet))                   # no counter: never counted as lost
    speak(pub, 0.5)                                     # a result publishes the status
    assert wait_until(lambda: statuses and json.loads(statuses[-1].data).get('utterances'))
    assert json.loads(statuses[-1].data)['lost_chunks'] == 2


@pytest.mark.parametrize('overrides, message', [
    ([('channel', 'nose')], 'channel must be one of'),
    ([('engine', 'google')], 'engine must be one of'),
    ([('engine', 'pocketsphinx'), ('whisper_model_path', '/models')],
     "whisper_model_path needs engine whisper, got 'pocketsphinx'")])
def test_unknown_channel_policy_or_engine_is_refused(overrides, message):
    """An unknown ear policy or recognizer (or a Whisper folder for another) is refused."""
    from binaural_ssl.errors import AuditionError
    import rclpy
    from rclpy.context import Context
    context = Context()
    rclpy.init(context=context, domain_id=domain_id())
    try:
        with pytest.raises(AuditionError, match=message):
            make_bridge(type('R', (), {'context': context, 'add': None})(),
                        overrides=overrides)
    finally:
        rclpy.try_shutdown(context=context)


class SlowPipeline:
    """Take 1 s of CPU per utterance in pure Python, then accept it."""

    def __init__(self, *, domain, sample_rate_hz, channel, nbest, reject_threshold, min_gap,
                 min_margin, engine, whisper_model_path):
        self.domain = domain

    def recognize(self, audio, *, start_s, end_s, azimuth_deg=None, noise_floor=None):
        """Spin in pure Python, then return an accepted result."""
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            pass
        return FakeResult({'start_s': start_s, 'end_s': end_s, 'sentence': self.domain[0],
                           'channel': 'left', 'hypotheses': [], 'distance': 0.0,
                           'confidence': 1.0, 'reason': None})


def slow_pipeline_factory(**kwargs):
    """Build a SlowPipeline (module level: the recognizer process imports it)."""
    return SlowPipeline(**kwargs)


def test_recognizer_process_never_starves_the_audio_callback(ros):
    """Recognition in the child process: results come back; chunks flow while it decodes."""
    detectors = []

    def detector_factory(**kwargs):
        detectors.append(FakeDetector(**kwargs))
        return detectors[-1]

    ros.add(AsrBridgeNode(detector_factory=detector_factory,
                          pipeline_factory=slow_pipeline_factory, context=ros.context,
                          parameter_overrides=[Parameter('worker', value='process')]))
    results = ros.collect(String, '/asr/result')
    pub = publisher(ros, Int16MultiArray, '/audio/stereo')
    for _ in range(3):
        speak(pub, 0.5)
    assert wait_until(lambda: detectors[-1].chunks == 30, timeout_s=5.0)
    assert len(results) < 3                  # decoding is still going on meanwhile
    assert wait_until(lambda: len(results) == 3, timeout_s=20.0)
    assert all(json.loads(m.data)['status'] == 'accepted' for m in results)


def late_pipeline_factory(**kwargs):
    """Build a SlowPipeline after 2 s, as a real recognizer loads its models."""
    time.sleep(2.0)
    return SlowPipeline(**kwargs)


def failing_pipeline_factory(**kwargs):
    """Fail as a recognizer whose model file is missing."""
    raise ModelError('/models/model.bin: model file missing')


def test_utterances_heard_while_the_recognizer_loads_wait_for_it(ros):
    """The bridge listens at once; what it hears before the pipeline is built is not lost."""
    node = ros.add(AsrBridgeNode(detector_factory=FakeDetector,
                                 pipeline_factory=late_pipeline_factory, context=ros.context,
                                 parameter_overrides=[Parameter('worker', value='process')]))
    results = ros.collect(String, '/asr/result')
    pub = publisher(ros, Int16MultiArray, '/audio/stereo')
    speak(pub, 0.5)
    speak(pub, 0.5)
    assert not node._recognizer.ready       # both utterances were heard before it was built
    assert wait_until(lambda: len(results) == 2, timeout_s=30.0)
    assert [json.loads(m.data)['status'] for m in results] == ['accepted', 'accepted']


LOADED = 'BINAURAL_SSL_TEST_LOADED'


def gated_pipeline_factory(**kwargs):
    """Build a FakePipeline once the file named by $BINAURAL_SSL_TEST_LOADED exists."""
    deadline = time.monotonic() + 60.0
    while not os.path.exists(os.environ[LOADED]) and time.monotonic() < deadline:
        time.sleep(0.01)
    return FakePipeline(**kwargs)


def test_an_utterance_heard_while_the_recognizer_loads_is_answered_when_it_stops(
        ros, tmp_path, monkeypatch):
    """
    The real detector, a recognizer still loading, the node stopped: one drop per utterance.

    Its pause snapshot waited in the queue and the whole utterance for its recognition; the
    stop's new stream forgot the snapshot, so its drop answered nothing: the summary read
    '1 utterances, 0 accepted, 0 rejected, 0 dropped'.
    """
    monkeypatch.setenv(LOADED, str(tmp_path / 'loaded'))     # never: it is still loading
    node = AsrBridgeNode(pipeline_factory=gated_pipeline_factory, context=ros.context,
                         parameter_overrides=[Parameter('worker', value='process'),
                                              Parameter('shutdown_timeout_s', value=0.5)])
    answered = []
    publish = node._publish
    node._publish = lambda where, result: (answered.append((where, result)),
                                           publish(where, result))
    rng = np.random.default_rng(5)
    mono = np.concatenate([np.zeros(RATE), 0.05 * speech_like(1.0, rng), np.zeros(RATE)])
    audio = stereo(mono + 0.001 * rng.standard_normal(mono.size), 1.0, 0.8)
    try:
        for k in range(0, audio.shape[0], 1024):
            node._on_audio(stereo_to_msg(audio[k:k + 1024], first_frame=k))
        assert not node._recognizer.ready and node.counts['snapshots'] == 1
    finally:
        node.destroy_node()
    assert [(where, r['reason']) for where, r in answered] == [
        ('result', 'dropped: the node is shutting down')]
    assert node.counts['utterances'] == node.counts['dropped'] == 1


def test_a_recognizer_that_cannot_start_ends_the_node_in_one_line(ros):
    """A pipeline that cannot be built: the node's watch raises one AuditionError line."""
    node = AsrBridgeNode(detector_factory=FakeDetector, pipeline_factory=failing_pipeline_factory,
                         context=ros.context,
                         parameter_overrides=[Parameter('worker', value='process')])
    try:
        assert wait_until(lambda: node._recognizer.startup_error is not None, timeout_s=30.0)
        with pytest.raises(AuditionError, match=r'^the recognizer failed to start: ModelError: '
                                                r'/models/model.bin: model file missing$'):
            node._check_recognizer()
        assert wait_until(lambda: not node._recognizer.alive, timeout_s=10.0)
        assert node._recognizer.submit(QueuedUtterance(np.zeros(160), 0.0, 0.01)) == \
            'the recognizer process is not running'
    finally:
        node.destroy_node()


def test_a_killed_recognizer_is_restarted_and_every_utterance_gets_one_result(ros):
    """A child killed mid-queue: one drop names the restart, the rest are recognized."""
    import os
    import signal

    node = ros.add(AsrBridgeNode(detector_factory=FakeDetector,
                                 pipeline_factory=slow_pipeline_factory, context=ros.context,
                                 parameter_overrides=[Parameter('worker', value='process'),
                                                      Parameter('queue_size', value=8)]))
    results = ros.collect(String, '/asr/result')
    statuses = ros.collect(String, '/asr/status')
    pub = publisher(ros, Int16MultiArray, '/audio/stereo')
    for _ in range(5):
        speak(pub, 0.5)
    assert wait_until(lambda: len(results) == 1, timeout_s=30.0)
    os.kill(node._recognizer._worker.process.pid, signal.SIGKILL)
    assert wait_until(lambda: len(results) == 5, timeout_s=60.0)
    rows = [json.loads(m.data) for m in results]
    assert [r['status'] for r in rows].count('accepted') == 4
    (lost,) = [r for r in rows if r['status'] == 'dropped']
    assert lost['reason'].startswith('dropped: recognizer restarted')
    assert [r['start_s'] for r in rows] == sorted(r['start_s'] for r in rows)
    assert node._recognizer.restarts == 1
    assert wait_until(lambda: statuses and json.loads(statuses[-1].data)['recognizer']
                      == 'running', timeout_s=10.0)
    assert 'restarting' in [json.loads(m.data)['recognizer'] for m in statuses]
    speak(pub, 0.5)                          # recovered: new utterances are recognized
    assert wait_until(lambda: len(results) == 6, timeout_s=30.0)
    assert json.loads(results[-1].data)['status'] == 'accepted'


def test_stopping_with_a_dead_recognizer_ends_at_once_and_answers_every_utterance(ros):
    """The child killed with utterances waiting: destroy_node returns within 2 s, none lost."""
    import os
    import signal

    node = AsrBridgeNode(detector_factory=FakeDetector, pipeline_factory=slow_pipeline_factory,
                         context=ros.context,
                         parameter_overrides=[Parameter('worker', value='process')])
    answered = []
    node._publish_result = answered.append
    try:
        assert wait_until(lambda: node._recognizer.ready, timeout_s=30.0)
        for k in range(3):
            item = QueuedUtterance(np.zeros(160), float(k), k + 0.5)
            assert node._recognizer.submit(item) is None
        os.kill(node._recognizer._worker.process.pid, signal.SIGKILL)
        assert wait_until(lambda: node._recognizer.state == 'restarting', timeout_s=10.0)
    finally:
        started = time.monotonic()
        node.destroy_node()
        stopped_s = time.monotonic() - started
    assert stopped_s < 2.0
    assert sorted(r['start_s'] for r in answered) == [0.0, 1.0, 2.0]
    assert {r['reason'].split(' (')[0] for r in answered} <= {
        'dropped: recognizer restarted', 'dropped: the node is shutting down'}


def test_a_link_down_gives_the_lost_span_and_the_utterance_it_cut_off_one_drop(ros):
    """
    5 s lost by the frame counter: one 'dropped' result spans the cut utterance and the loss.

    Half a sentence is not recognized; a loss in silence is reported too; audio after it is
    recognized as usual.
    """
    node, detectors, pipeline = make_bridge(ros)
    results = ros.collect(String, '/asr/result')
    pub = publisher(ros, Int16MultiArray, '/audio/stereo')
    t = np.arange(1024) / RATE
    tone = np.repeat((0.5 * np.sin(2 * np.pi * 300 * t))[:, None], 2, axis=1)
    quiet = np.zeros((1024, 2), np.float32)
    frame = 0

    def send(chunks, *, skip_s=0.0):
        nonlocal frame
        frame += int(skip_s * RATE)
        for chunk in chunks:
            pub.publish(stereo_to_msg((chunk * 32767).astype(np.int16), first_frame=frame))
            frame += 1024
    send([quiet] * 2 + [tone] * 4)                        # speaking when the link goes down
    send([quiet] * 2 + [tone] * 8 + [quiet] * 2, skip_s=5.0)
    send([quiet] * 4, skip_s=3.0)                         # a loss in silence
    send([tone] * 8 + [quiet] * 2)
    assert wait_until(lambda: len(results) == 4)
    got = [json.loads(m.data) for m in results]
    assert sorted(r['status'] for r in got) == ['accepted', 'accepted', 'dropped', 'dropped']
    assert sorted(r['reason'] for r in got if r['status'] == 'dropped') == [
        'dropped: 3.0 s of audio lost in transit (nothing said then was heard)',
        'dropped: 5.0 s of audio lost in transit (the utterance it cut off is not recognized)']
    assert all(r['start_s'] <= r['end_s'] for r in got)
    assert len(pipeline.calls) == 2                       # the cut-off tone never reached it
    assert node.counts['utterances'] == 3 and node.counts['dropped'] == 2


def test_the_bridge_listens_only_once_it_can_read_the_audio(ros):
    """
    While the constructor runs, a source sees no subscriber.

    A room that waits for its listeners never plays into a queue nobody reads (9 s at load 20
    outlasted its ~3 s).
    """
    pub = ros.probe.create_publisher(Int16MultiArray, '/audio/stereo', 50)
    matched_while_building = []

    def detector_factory(**kwargs):
        matched_while_building.append(
            wait_until(lambda: pub.get_subscription_count() > 0, timeout_s=1.0))
        return FakeDetector(**kwargs)

    node = AsrBridgeNode(detector_factory=detector_factory, pipeline_factory=FakePipeline,
                         context=ros.context,
                         parameter_overrides=[Parameter('worker', value='thread')])
    ros.add(node)
    assert matched_while_building == [False]
    assert wait_until(lambda: pub.get_subscription_count() == 1)


class FakeEarlyDetector(FakeDetector):
    """The first quiet chunk after a loud run gives a 'pause' snapshot, the second the end."""

    def __init__(self, *, sample_rate_hz, early_pause_s, **options):
        super().__init__(sample_rate_hz=sample_rate_hz)
        self.quiet = 0

    def push(self, chunk):
        """Return the snapshot or the utterance that ``chunk`` brings."""
        loud = float(np.sqrt(np.mean(chunk ** 2))) > 0.01
        self.quiet = 0 if loud else self.quiet + 1
        if self.start is not None and self.quiet == 1:
            self.frames += chunk.shape[0]
            audio = np.concatenate(self.current)
            return [FakeSnapshot(self.start / self.sample_rate_hz,
                                 (self.start + audio.shape[0]) / self.sample_rate_hz, audio)]
        return super().push(chunk)

    def commit(self, snapshot):
        """End the open utterance (that ``snapshot`` is of) now."""
        if self.start is None or snapshot.start_s != self.start / self.sample_rate_hz:
            return False
        self.current, self.start = [], None
        return True


@dataclass
class FakeSnapshot(FakeUtterance):
    """A pause snapshot of the core's Utterance."""

    kind: str = 'pause'


class FakeExactPipeline(FakePipeline):
    """Loud (> 0.4): the first reading is the domain sentence, margin 2: safe to end early."""

    def recognize(self, audio, **kwargs):
        """Return FakePipeline's result, exact and clear when very loud."""
        result = super().recognize(audio, **kwargs)
        if float(np.max(np.abs(audio))) > 0.4:
            result.values.update(hypotheses=[self.domain[0]], normalized_distance=0.0,
                                 nbest_margin=2.0, status='accepted')
        return result


@pytest.mark.parametrize('amplitude, early', [(0.5, True), (0.3, False)])
def test_a_safe_pause_ends_the_utterance_early_and_an_unsafe_one_is_partial(ros, amplitude,
                                                                            early):
    """Safe: one early result, nothing partial; unsafe: a partial, then the final result."""
    node = ros.add(AsrBridgeNode(
        detector_factory=FakeEarlyDetector, pipeline_factory=FakeExactPipeline,
        context=ros.context, parameter_overrides=[
            Parameter('worker', value='thread'), Parameter('early_end_pause_s', value=0.1),
            Parameter('domain_path', value=''), Parameter('queue_size', value=4)]))
    results = ros.collect(String, '/asr/result')
    partials = ros.collect(String, '/asr/partial')
    pub = publisher(ros, Int16MultiArray, '/audio/stereo')
    t = np.arange(8 * 1024) / RATE
    mono = amplitude * np.sin(2 * np.pi * 300 * t)
    for start in range(0, mono.size, 1024):
        pub.publish(stereo_to_msg(np.stack([mono, mono], axis=1)[start:start + 1024]))
    pub.publish(stereo_to_msg(np.zeros((1024, 2), np.int16)))   # the short pause
    # The first recognition imports the pipeline's modules: seconds on a busy machine.
    assert wait_until(lambda: len(results) + len(partials) == 1, timeout_s=120.0)
    pub.publish(stereo_to_msg(np.zeros((1024, 2), np.int16)))   # the long pause
    assert wait_until(lambda: node.counts['utterances'] == 1 and len(results) == 1)
    result = json.loads(results[0].data)
    assert result['final'] and result['early'] is early and result['status'] == 'accepted'
    if early:
        time.sleep(0.3)
        assert not partials and len(results) == 1 and node.counts['early'] == 1
    else:
        partial = json.loads(partials[0].data)
        assert partial['final'] is False and partial['status'] == 'partial'
        assert partial['sentence'] is None and partial['candidate'] is None
        assert partial['early_end'] == 'not what the recognizer read first'
        assert node.counts['early'] == 0 and node.counts['snapshots'] == 1


def test_stopping_answers_every_pending_utterance_within_shutdown_timeout_s(ros):
    """
    Stopped with 3 s of decoding pending, the bridge answers every utterance.

    replay.py --exit-with-bag stops the nodes as the bag ends (issue 36: all 3 utterances
    'dropped: the node is shutting down'); shutdown_timeout_s gives the bridge the time.
    """
    node = AsrBridgeNode(detector_factory=FakeDetector, pipeline_factory=slow_pipeline_factory,
                         context=ros.context,
                         parameter_overrides=[Parameter('worker', value='process'),
                                              Parameter('shutdown_timeout_s', value=20.0)])
    answered = []
    node._publish_result = answered.append
    try:
        assert wait_until(lambda: node._recognizer.ready, timeout_s=30.0)
        for k in range(3):                   # 1 s of decoding each
            assert node._recognizer.submit(QueuedUtterance(np.zeros(160), float(k), k + 0.5)) \
                is None
    finally:
        node.destroy_node()
    from binaural_ssl.domain import load_domain
    assert [(r['sentence'], r['reason']) for r in answered] == [(load_domain()[0], None)] * 3


def test_utterances_read_in_a_burst_keep_the_time_of_their_audio(ros):
    """
    Two utterances read in one burst (a queue read at once) are stamped as their audio lies.

    Issue 36: stamped 0.85-3.3 s late, overlapping and out of order, as the first was timed
    from an anchor the burst was still moving back. Now the second starts 2 chunks after the
    first ends, as in the audio, and nothing ends after it arrived.
    """
    node, _, _ = make_bridge(ros)
    results = ros.collect(String, '/asr/result')
    pub = publisher(ros, Int16MultiArray, '/audio/stereo')
    speak(pub, 0.5)
    speak(pub, 0.5)
    assert wait_until(lambda: len(results) == 2, timeout_s=30.0)   # imports the pipeline
    first, second = (json.loads(m.data) for m in results)
    assert second['start_s'] - first['end_s'] == pytest.approx(2 * 1024 / RATE, abs=1e-6)
    assert second['end_s'] <= ros.now_s() + 1e-6
