"""
asr_bridge_node's run-time controls over DDS: the domain swap and muting (issue 30).

The pipeline is the real one (ear selection, DOCKS, the decision) on an engine that always
reads ``READING`` (``speech_test_utils.FixedEngine``), and the detector the real one on a
stand-in for speech: a domain that holds ``READING`` accepts it, one that does not rejects
it, so what the bridge recognizes says which domain is in use.
"""

import json
import time

from binaural_ssl.nodes.asr_bridge_node import AsrBridgeNode
from binaural_ssl.nodes.conversions import stereo_to_msg
from binaural_ssl.speech import SpeechConfig, SpeechPipeline
from binaural_ssl.speech.worker import (default_detector_factory, DomainSwap, QueuedUtterance,
                                        ThreadRecognizer)
import numpy as np
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from ros_test_utils import wait_until
from speech_test_utils import DOMAIN, FixedEngine, speech_like, SR, stereo
from std_msgs.msg import Int16MultiArray, String
from std_srvs.srv import SetBool, Trigger

pytestmark = pytest.mark.ros
READING = 'pick up the red cup'
OTHER_DOMAIN = ['turn left', 'turn right', 'go to the kitchen']


def fixed_pipeline_factory(*, domain, sample_rate_hz, **_):
    """Build the real pipeline on ``FixedEngine([READING])`` (module level: a child imports it)."""
    config = SpeechConfig(grammar_hypothesis=False, phone_hypothesis=False, min_gap=None,
                          min_margin=None, rescore_min_margin=None, span_min_margin=None,
                          denoise=None)
    return SpeechPipeline(domain, config, engine=FixedEngine([READING]),
                          sample_rate_hz=sample_rate_hz)


def write_domain(path, sentences):
    """Write a domain file; return its path as a string."""
    path.write_text('# a domain of the test\n' + '\n'.join(sentences) + '\n', encoding='utf-8')
    return str(path)


class Bridge:
    """The bridge on the probe's DDS: audio in, results and status out, its services."""

    def __init__(self, ros, tmp_path, *, worker='thread'):
        self.ros = ros
        self.path = write_domain(tmp_path / 'first.txt', DOMAIN)
        self.node = ros.add(AsrBridgeNode(
            detector_factory=default_detector_factory, pipeline_factory=fixed_pipeline_factory,
            context=ros.context, parameter_overrides=[
                Parameter('worker', value=worker), Parameter('domain_path', value=self.path)]))
        self.results = ros.collect(String, '/asr/result')
        self.statuses = ros.collect(String, '/asr/status', 1)
        self.audio = ros.publisher(Int16MultiArray, '/audio/stereo', 50)
        self.rng = np.random.default_rng(0)

    def speak(self):
        """Publish 1 s of silence, 1 s of stand-in speech and 1 s of silence in 64 ms chunks."""
        assert wait_until(lambda: self.audio.get_subscription_count() > 0, 30.0)
        quiet = np.zeros(SR, np.float32)
        mono = np.concatenate([quiet, 0.3 * speech_like(1.0, self.rng), quiet])
        audio = stereo(mono + 1e-3 * self.rng.standard_normal(mono.size), 1.0, 0.8)
        for start in range(0, audio.shape[0], 1024):    # at its pace: faster is another rate
            self.audio.publish(stereo_to_msg(audio[start:start + 1024]))
            time.sleep(1024 / SR)

    def heard(self, count, timeout_s=30.0):
        """Wait for ``count`` results in all; return the last one."""
        assert wait_until(lambda: len(self.results) >= count, timeout_s), \
            f'{len(self.results)} results, expected {count}'
        return json.loads(self.results[count - 1].data)

    def status(self):
        """Return the latest ``/asr/status``."""
        return json.loads(self.statuses[-1].data) if self.statuses else {}

    def call(self, srv_type, name, request):
        """Call one of the bridge's services; return the response."""
        client = self.ros.probe.create_client(srv_type, name)
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(request)
        assert wait_until(future.done, 10.0)
        return future.result()

    def set_domain_path(self, path):
        """Set ``domain_path`` through the parameter service; return its SetParametersResult."""
        request = SetParameters.Request(parameters=[ParameterMsg(
            name='domain_path', value=ParameterValue(type=ParameterType.PARAMETER_STRING,
                                                     string_value=path))])
        return self.call(SetParameters, '/asr_bridge_node/set_parameters', request).results[0]


def test_setting_domain_path_swaps_the_domain_and_reload_reads_the_file_again(ros, tmp_path):
    """Accepted, swapped to a domain without it (rejected), the file edited and reloaded."""
    bridge = Bridge(ros, tmp_path)
    bridge.speak()
    assert bridge.heard(1)['sentence'] == READING
    second = write_domain(tmp_path / 'second.txt', OTHER_DOMAIN)
    result = bridge.set_domain_path(second)
    assert result.successful, result.reason
    assert wait_until(lambda: bridge.status().get('domain_path') == second)
    assert bridge.status()['domain_sentences'] == 3 and bridge.status()['domain_swaps'] == 1
    assert bridge.status()['domain_pending'] is False
    bridge.speak()
    assert bridge.heard(2)['status'] == 'rejected'
    write_domain(tmp_path / 'second.txt', OTHER_DOMAIN + [READING])     # edited in place
    response = bridge.call(Trigger, '/asr/reload_domain', Trigger.Request())
    assert response.success and response.message.startswith('4 domain sentences from')
    assert wait_until(lambda: bridge.status().get('domain_sentences') == 4)
    bridge.speak()
    assert bridge.heard(3)['sentence'] == READING
    assert bridge.node.get_parameter('domain_path').value == second


@pytest.mark.parametrize('content, reason', [
    (None, 'no such domain file'),
    ('# only a comment\n\n', 'no sentences'),
    (b'turn \xff left\n', 'not UTF-8'),
    ('#JSGF V1.0;\ngrammar g;\n', 'a JSGF grammar')])
def test_a_bad_domain_file_is_refused_in_one_line_and_the_old_domain_stays(
        ros, tmp_path, content, reason):
    """The parameter set fails with the reason; the old path, domain and results stay."""
    bridge = Bridge(ros, tmp_path)
    bad = tmp_path / 'bad.txt'
    if isinstance(content, bytes):
        bad.write_bytes(content)
    elif content is not None:
        bad.write_text(content, encoding='utf-8')
    result = bridge.set_domain_path(str(bad))
    assert not result.successful
    assert result.reason.startswith('domain refused, the old one stays: ') and \
        reason in result.reason and '\n' not in result.reason
    assert bridge.node.get_parameter('domain_path').value == bridge.path
    bridge.speak()
    assert bridge.heard(1)['sentence'] == READING
    assert wait_until(lambda: bridge.status().get('domain_refused') == 1)
    assert bridge.status()['domain_path'] == bridge.path
    assert reason in bridge.status()['domain_error']


def test_muted_audio_is_counted_not_recognized_until_unmuted(ros, tmp_path):
    """Muted: no result for a whole utterance, the audio counted; unmuted: recognized again."""
    bridge = Bridge(ros, tmp_path)
    response = bridge.call(SetBool, '/asr/mute', SetBool.Request(data=True))
    assert response.success and response.message.startswith('muted')
    assert bridge.call(SetBool, '/asr/mute', SetBool.Request(data=True)).message == \
        'already muted'
    bridge.speak()
    assert wait_until(lambda: bridge.status().get('muted_utterances') == 1, 30.0)
    assert bridge.status()['muted'] is True
    assert wait_until(lambda: bridge.node.counts['chunks'] == 47)     # 3 s in 1024 frames
    assert bridge.node._controls.status['muted_chunks'] == 47
    assert bridge.node._controls.status['muted_s'] == pytest.approx(3.0)      # all of it
    assert bridge.results == [] and bridge.node.counts['utterances'] == 0
    response = bridge.call(SetBool, '/asr/mute', SetBool.Request(data=False))
    assert response.success and response.message.startswith('unmuted')
    bridge.speak()
    assert bridge.heard(1)['sentence'] == READING
    assert bridge.status()['muted'] is False and bridge.status()['muted_utterances'] == 1


def test_a_swap_reaches_the_recognizer_process_and_survives_its_restart(ros, tmp_path):
    """Worker process: the swap is answered; a child started after a kill keeps the new domain."""
    import os
    import signal

    bridge = Bridge(ros, tmp_path, worker='process')
    bridge.speak()
    assert bridge.heard(1, 60.0)['sentence'] == READING
    second = write_domain(tmp_path / 'second.txt', OTHER_DOMAIN)
    assert bridge.set_domain_path(second).successful
    assert wait_until(lambda: bridge.status().get('domain_path') == second, 30.0)
    bridge.speak()
    assert bridge.heard(2, 60.0)['status'] == 'rejected'
    os.kill(bridge.node._recognizer._worker.process.pid, signal.SIGKILL)
    assert wait_until(lambda: bridge.node._recognizer.restarts == 1
                      and bridge.status().get('recognizer') == 'running', 60.0)
    bridge.speak()
    assert bridge.heard(3, 60.0)['status'] == 'rejected'        # built from the new recipe
    assert bridge.status()['domain_path'] == second


def test_the_thread_worker_takes_a_swap_between_utterances_in_queue_order():
    """Utterances queued before a swap keep the old domain; those after it get the new one."""
    results, answers = [], []
    recognizer = ThreadRecognizer(
        fixed_pipeline_factory(domain=DOMAIN, sample_rate_hz=SR), maxsize=4, channel='louder',
        on_result=results.append, on_domain=lambda *answer: answers.append(answer))
    audio = stereo(speech_like(1.0, np.random.default_rng(1)), 1.0, 0.8)
    item = QueuedUtterance(audio, 0.0, 1.0)
    assert recognizer.submit(item) is None
    assert recognizer.swap_domain(DomainSwap(1, OTHER_DOMAIN)) is None
    assert recognizer.swap_domain(DomainSwap(2, [])) is None        # refused by the pipeline
    assert recognizer.submit(item) is None
    assert wait_until(lambda: len(results) == 2)
    recognizer.close()
    assert [r['status'] for r in results] == ['accepted', 'rejected']
    assert answers[0] == (1, None) and answers[1][0] == 2 and 'no sentences' in answers[1][1]


def test_a_refusal_after_a_swap_is_answered_too(ros, tmp_path):
    """A good file then a bad one: both answered (each logged at its own level)."""
    bridge = Bridge(ros, tmp_path)
    assert bridge.set_domain_path(write_domain(tmp_path / 'second.txt', OTHER_DOMAIN)).successful
    assert not bridge.set_domain_path(str(tmp_path / 'missing.txt')).successful
    assert bridge.set_domain_path(bridge.path).successful
