"""
The real ASR bridge (Whisper, its recognizer process) swaps its domain over DDS, no restart.

A shipped utterance ("pick up the green cup", flite_slt, the one ``benchmark domain`` uses) is
recognized against the default domain; after ``domain_path`` is set to a file without that
sentence it is not; a missing file is refused in one line and changes nothing.
"""

import json
import time

from binaural_ssl.audio import resample
from binaural_ssl.lab.sim import tts
from binaural_ssl.nodes.conversions import stereo_to_msg
import numpy as np
import pytest
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from ros_test_utils import wait_for
from std_msgs.msg import Int16MultiArray, String

pytestmark = [pytest.mark.integration, pytest.mark.slow]
SENTENCE = 'pick up the green cup'
CHUNK = 1024


def utterance_audio() -> np.ndarray:
    """Return the utterance with 1 s of faint noise either side, ``(n, 2)`` at 16 kHz."""
    mono, rate = tts.find_audio(SENTENCE, voice='flite_slt')
    mono = resample(np.asarray(mono, np.float32), from_rate_hz=rate, to_rate_hz=16000)
    mono = 0.3 * mono / float(np.abs(mono).max())
    quiet = np.zeros(16000, np.float32)
    mono = np.concatenate([quiet, mono, quiet])
    mono = mono + 1e-3 * np.random.default_rng(0).standard_normal(mono.size).astype(np.float32)
    return np.stack([mono, 0.8 * mono], axis=1)


def speak(pub, audio) -> None:
    """Publish ``audio`` in 64 ms chunks at about real time (a microphone's pace)."""
    for start in range(0, audio.shape[0], CHUNK):
        pub.publish(stereo_to_msg(audio[start:start + CHUNK]))
        time.sleep(CHUNK / 16000)


def set_domain_path(node, path: str):
    """Set the bridge's ``domain_path``; return the SetParametersResult."""
    client = node.create_client(SetParameters, '/asr_bridge_node/set_parameters')
    assert client.wait_for_service(timeout_sec=20.0)
    future = client.call_async(SetParameters.Request(
        parameters=[Parameter('domain_path', value=path).to_parameter_msg()]))
    wait_for(future.done, 10.0, what='set_parameters reply')
    return future.result().results[0]


def test_the_real_bridge_swaps_its_domain_while_running(ros_harness, node_processes, tmp_path):
    """Accepted with the default domain, rejected with one without it; a bad file refused."""
    results = ros_harness.collect(String, '/asr/result')
    statuses = ros_harness.collect(String, '/asr/status', 1)
    bridge = node_processes('asr_bridge_node', sigint_timeout_s=10.0)
    bridge.wait_for_output('recognizing', timeout_s=120.0)     # it subscribes last
    pub = ros_harness.publisher(Int16MultiArray, '/audio/stereo', 50)
    bridge.wait_for_output('ready in', timeout_s=120.0)
    audio = utterance_audio()
    speak(pub, audio)
    wait_for(lambda: len(results) == 1, 60.0, what='the first result')
    assert json.loads(results[0].data)['sentence'] == SENTENCE, results[0].data
    other = tmp_path / 'other.txt'
    other.write_text('turn left\nturn right\nwhat time is it\n', encoding='utf-8')
    assert set_domain_path(ros_harness.probe, str(other)).successful
    wait_for(lambda: statuses and json.loads(statuses[-1].data)['domain_path'] == str(other),
             30.0, what='the new domain in /asr/status')
    speak(pub, audio)
    wait_for(lambda: len(results) == 2, 60.0, what='the second result')
    second = json.loads(results[1].data)
    assert second['sentence'] is None and second['status'] == 'rejected', second
    refused = set_domain_path(ros_harness.probe, str(tmp_path / 'missing.txt'))
    assert not refused.successful and refused.reason.endswith('no such domain file')
    assert json.loads(statuses[-1].data)['domain_sentences'] == 3
    assert 'Traceback' not in bridge.output()
