"""
Replayed bag -> ssl_node and asr_bridge_node as separate processes, on sim time.

Expected timeline of the bag (recorded by the module fixture, head fixed at yaw 0, bag time 0
= T0): fan noise throughout; utterance 1 from -60 deg starting at 1.0 s, utterance 2 from
0 deg and utterance 3 from +45 deg, each followed by 1.5 s of noise (about 13 s in all).
``binaural-ssl bag play`` (with /clock) waits until both nodes subscribe to /audio/stereo.
The SSL node's estimates (stamped in bag time) inside each utterance must lie within the SSL
core's tolerance of the true azimuth, and the ASR bridge must publish one result per
utterance with the right sentences.
"""

from dataclasses import dataclass
import json

from binaural_ssl.domain import load_domain
from binaural_ssl.lab.bag_record import record_scene
import numpy as np
import pytest
from ros_test_utils import cli_command, wait_for
from std_msgs.msg import String
from test_integration_helpers import RELIABLE, ssl_params, yaw_deg

pytestmark = [pytest.mark.ros, pytest.mark.integration]

RATE_HZ = 16000
T0_NS = 1_000_000_000_000          # bag time of the scene's t = 0 (1000 s)
AZIMUTHS_DEG = (-60.0, 0.0, 45.0)
SSL_TOLERANCE_DEG = 15.0           # one bin of the paper's 15-degree grid


@dataclass(frozen=True)
class Segment:
    """One utterance of the scene."""

    start_s: float
    end_s: float
    world_azimuth_deg: float
    text: str
    voice: str


class SpeechScene:
    """Three shipped utterances at AZIMUTHS_DEG with fan noise, head still at 0 deg."""

    def __init__(self, rng):
        from binaural_ssl.lab.sim.noise import fan_noise
        from binaural_ssl.lab.sim.render import render_source
        from binaural_ssl.lab.sim.tts import load_utterance, shipped_utterances

        domain = set(load_domain())
        utterances = [u for u in shipped_utterances() if u.text in domain][:len(AZIMUTHS_DEG)]
        pieces = [fan_noise(RATE_HZ, sample_rate_hz=RATE_HZ, level_db_spl=45.0, rng=rng)]
        self.segments = []
        t = 1.0
        for utterance, azimuth in zip(utterances, AZIMUTHS_DEG):
            mono, rate = load_utterance(utterance)
            audio = render_source(mono, source_rate_hz=rate, azimuth_deg=azimuth,
                                  sample_rate_hz=RATE_HZ, speech_db_spl=62.0,
                                  ego_noise_db_spl=45.0, rng=rng)
            self.segments.append(Segment(t, t + audio.shape[0] / RATE_HZ, azimuth,
                                         utterance.text, utterance.voice))
            gap = fan_noise(int(1.5 * RATE_HZ), sample_rate_hz=RATE_HZ, level_db_spl=45.0,
                            rng=rng)
            pieces += [audio, gap]
            t += (audio.shape[0] + gap.shape[0]) / RATE_HZ
        self.audio = np.concatenate(pieces).astype(np.float32)
        self.sample_rate_hz = RATE_HZ

    def head_yaw_deg(self, t_s):
        """Return the head yaw (deg): still."""
        return 0.0


@pytest.fixture(scope='module')
def speech_bag(tmp_path_factory):
    """Record the scene once; return (bag path, scene)."""
    scene = SpeechScene(np.random.default_rng(11))
    path = record_scene(scene, tmp_path_factory.mktemp('speech_bag') / 'bag',
                        start_time_ns=T0_NS)
    return path, scene


def test_replayed_bag_gives_true_azimuths_and_sentences(speech_bag, ros_harness,
                                                        node_processes):
    """SSL estimates match the bag's ground truth; the bridge hears the right sentences."""
    from geometry_msgs.msg import PoseWithCovarianceStamped
    bag, scene = speech_bag
    probe = ros_harness.create_node('bag_probe')
    estimates, results = [], []
    probe.create_subscription(
        PoseWithCovarianceStamped, '/ssl/azimuth',
        lambda m: estimates.append((m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
                                    - T0_NS * 1e-9, yaw_deg(m.pose.pose.orientation))),
        RELIABLE)
    probe.create_subscription(String, '/asr/result',
                              lambda m: results.append(json.loads(m.data)), RELIABLE)
    ssl = node_processes('ssl_node', params=ssl_params(use_sim_time=True))
    asr = node_processes('asr_bridge_node', params={'use_sim_time': True})
    wait_for(lambda: probe.count_publishers('/ssl/azimuth') > 0
             and probe.count_publishers('/asr/result') > 0, 60.0, what='both nodes')
    player = node_processes(cmd=cli_command(
        'bag', 'play', str(bag), '--wait-for-subscribers', '2', '--wait-topics',
        '/audio/stereo'))
    assert player.wait(90.0) == 0, player.output()
    wait_for(lambda: len(results) >= len(scene.segments), 60.0, what='one result per utterance')
    assert ssl.running() and asr.running()

    for segment in scene.segments:
        inside = [az for t, az in estimates if segment.start_s + 0.5 <= t <= segment.end_s]
        assert len(inside) >= 2, f'too few estimates in {segment}: {estimates}'
        error = abs(float(np.median(inside)) - segment.world_azimuth_deg)
        assert error <= SSL_TOLERANCE_DEG, (segment, inside)

    assert len(results) == len(scene.segments), results
    heard = []
    for segment in scene.segments:
        match = [r for r in results
                 if segment.start_s - 0.5 <= r['start_s'] - T0_NS * 1e-9 <= segment.end_s]
        assert len(match) == 1, (segment, results)
        heard.append(match[0]['sentence'])
    truth = [s.text for s in scene.segments]
    correct = sum(h == t for h, t in zip(heard, truth))
    assert correct >= len(truth) - 1, list(zip(truth, heard))
