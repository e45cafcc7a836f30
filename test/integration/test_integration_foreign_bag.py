"""
Another robot's bag through ``launch_scripts/replay.py --exit-with-bag``, at 16 and 48 kHz.

The bag is written with the ``rosbags`` library as any robot's recorder would: no rate in its
metadata, no frame counter in the audio's layout, ``/tf`` (tf2_msgs, not installed for rclpy
here), ``/joint_states`` and a type no installed package defines. Expected timeline (bag time
0 = T0, head still at yaw 0): fan noise throughout; two shipped utterances, from -45 deg
starting at 1.0 s and from +30 deg, each followed by 2 s of noise (about 9 s in all);
``/audio/stereo`` every 64 ms (stamp = arrival of the chunk's last frame), ``/joint_states``
every 20 ms, ``/tf`` every 100 ms, ``/acme/blob`` every 0.5 s. The replay must skip the two
foreign topics with one line each, take the rate measured from the bag, start the player only
once the nodes are ready, and answer every utterance with the right sentence before it exits.
The same bag at 48 kHz with its audio as an audio_common driver's messages
(``audio_common_test_utils``: ros-drivers' and mgonzs13's, built with colcon) goes through
``--audio-common`` without a rate (the messages declare it) and the relay, which is ready only
once both nodes are: every chunk reaches both nodes and every sentence is right.
"""

from pathlib import Path
import re
import subprocess
import sys

import audio_common_test_utils as audio_common
from binaural_ssl.audio import resample, to_int16
from binaural_ssl.bag import AUDIO_TOPIC, open_bag
from binaural_ssl.bag.topics import jazzy_typestore, qos
from binaural_ssl.domain import load_domain
import numpy as np
import pytest
from ros_test_utils import unique_domain_env

pytestmark = [pytest.mark.ros, pytest.mark.integration]

REPO = Path(__file__).resolve().parents[2]
T0_NS = 1_000_000_000_000
RENDER_HZ = 16000
CHUNK_S = 0.064
AZIMUTHS_DEG = (-45.0, 30.0)
VOICE = 'festival_slt_hts'       # among the shipped voices Whisper reads best


def _scene_audio(rng):
    """Return ``(float32 (frames, 2) at 16 kHz, [sentence, ...])``: two utterances in noise."""
    from binaural_ssl.lab.sim.noise import fan_noise
    from binaural_ssl.lab.sim.render import render_source
    from binaural_ssl.lab.sim.tts import load_utterance, shipped_utterances

    domain = set(load_domain())
    utterances = [u for u in shipped_utterances() if u.text in domain
                  and u.voice == VOICE][:len(AZIMUTHS_DEG)]
    pieces = [fan_noise(RENDER_HZ, sample_rate_hz=RENDER_HZ, level_db_spl=45.0, rng=rng)]
    for utterance, azimuth in zip(utterances, AZIMUTHS_DEG):
        mono, rate = load_utterance(utterance)
        pieces.append(render_source(mono, source_rate_hz=rate, azimuth_deg=azimuth,
                                    sample_rate_hz=RENDER_HZ, speech_db_spl=62.0,
                                    ego_noise_db_spl=45.0, rng=rng))
        pieces.append(fan_noise(2 * RENDER_HZ, sample_rate_hz=RENDER_HZ, level_db_spl=45.0,
                                rng=rng))
    return np.concatenate(pieces).astype(np.float32), [u.text for u in utterances]


def write_foreign_bag(path: Path, *, rate_hz: int, flavor: str | None = None) -> list[str]:
    """
    Write the bag (see the module docstring) at ``rate_hz``; return the sentences spoken.

    With ``flavor`` the audio is that audio_common driver's messages and topics
    (``audio_common_test_utils``) instead of ``/audio/stereo``.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer

    audio, sentences = _scene_audio(np.random.default_rng(5))
    if rate_hz != RENDER_HZ:
        audio = resample(audio, from_rate_hz=RENDER_HZ, to_rate_hz=rate_hz)
    pcm = to_int16(audio)
    store = audio_common.typestore(flavor) if flavor else jazzy_typestore()
    msg = store.types
    Header, Time = msg['std_msgs/msg/Header'], msg['builtin_interfaces/msg/Time']
    Multi, Dim = msg['std_msgs/msg/MultiArrayLayout'], msg['std_msgs/msg/MultiArrayDimension']

    def stamp(ns):
        return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    messages = []        # (bag time ns, topic, CDR bytes)
    chunk = int(round(CHUNK_S * rate_hz))
    if flavor:
        messages += audio_common.audio_events(flavor, store, pcm[:pcm.shape[0] // chunk * chunk],
                                              rate_hz=rate_hz, t0_ns=T0_NS, chunk_frames=chunk)
    else:
        for start in range(0, pcm.shape[0] - chunk + 1, chunk):
            frames = pcm[start:start + chunk]
            layout = Multi(dim=[Dim(label='frames', size=chunk, stride=2 * chunk),
                                Dim(label='channels', size=2, stride=2)], data_offset=0)
            data = msg['std_msgs/msg/Int16MultiArray'](layout=layout, data=frames.reshape(-1))
            t_ns = T0_NS + (start + chunk) * 1_000_000_000 // rate_hz
            messages.append((t_ns, AUDIO_TOPIC, store.serialize_cdr(data, data.__msgtype__)))
    end_ns = max(t_ns for t_ns, _, _ in messages)
    for t_ns in range(T0_NS, end_ns, 20_000_000):
        js = msg['sensor_msgs/msg/JointState'](
            header=Header(stamp=stamp(t_ns), frame_id=''), name=['neck_yaw'],
            position=np.array([0.0]), velocity=np.array([0.0]), effort=np.array([0.0]))
        messages.append((t_ns, '/joint_states', store.serialize_cdr(js, js.__msgtype__)))
    T, V, Q = (msg['geometry_msgs/msg/TransformStamped'], msg['geometry_msgs/msg/Vector3'],
               msg['geometry_msgs/msg/Quaternion'])
    for t_ns in range(T0_NS, end_ns, 100_000_000):
        tf = msg['tf2_msgs/msg/TFMessage'](transforms=[T(
            header=Header(stamp=stamp(t_ns), frame_id='base_link'), child_frame_id='head_link',
            transform=msg['geometry_msgs/msg/Transform'](
                translation=V(x=0.0, y=0.0, z=1.2), rotation=Q(x=0.0, y=0.0, z=0.0, w=1.0)))])
        messages.append((t_ns, '/tf', store.serialize_cdr(tf, tf.__msgtype__)))
    for t_ns in range(T0_NS, end_ns, 500_000_000):
        messages.append((t_ns, '/acme/blob', b'\x00\x01\x00\x00\x07\x00\x00\x00'))

    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = audio_common.audio_connections(flavor, writer, store) if flavor else {
            AUDIO_TOPIC: writer.add_connection(AUDIO_TOPIC, 'std_msgs/msg/Int16MultiArray',
                                               typestore=store, offered_qos_profiles=[
                                                   qos(reliable=False, depth=5)])}
        conns.update({
            '/joint_states': writer.add_connection('/joint_states', 'sensor_msgs/msg/JointState',
                                                   typestore=store, offered_qos_profiles=[
                                                       qos(reliable=True, depth=10)]),
            '/tf': writer.add_connection('/tf', 'tf2_msgs/msg/TFMessage', typestore=store,
                                         offered_qos_profiles=[qos(reliable=True, depth=100)]),
            '/acme/blob': writer.add_connection('/acme/blob', 'acme_msgs/msg/Blob',
                                                msgdef='int32 x\n', rihs01='RIHS01_' + '0' * 64),
        })
        for t_ns, topic, data in sorted(messages, key=lambda m: m[0]):
            writer.write(conns[topic], t_ns, data)
    return sentences


def _replay(bag: Path, *options: str, env: dict | None = None) -> str:
    """Run ``replay.py --bag BAG --exit-with-bag OPTIONS``; check exit 0; return its output."""
    proc = subprocess.run(
        [sys.executable, str(REPO / 'launch_scripts' / 'replay.py'), '--bag', str(bag),
         '--exit-with-bag', *options], env=unique_domain_env(env), capture_output=True,
        text=True, timeout=170)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-6000:]
    return out


def _check_answered(out: str, sentences: list[str]) -> None:
    """Check the foreign topics skipped once each and every utterance answered right."""
    for line in ('skipping /acme/blob: its type acme_msgs/msg/Blob is not installed',
                 'skipping /tf: its type tf2_msgs/msg/TFMessage is not installed'):
        assert out.count(line) == 1, out[-6000:]
    heard = re.findall(r'\[asr_bridge_node\] .*heard: "(.*)"', out)
    assert heard == sentences, out[-6000:]
    (summary,) = re.findall(r'\[asr_bridge_node\] .*(\d+ chunks, .*)', out)
    counts = {key: int(value) for value, key in re.findall(r'(\d+) (\w+)', summary)}
    assert counts['utterances'] == counts['accepted'] == len(sentences), summary
    assert counts['dropped'] == 0 and counts['lost_chunks'] == 0, summary
    assert counts['estimated_lost_frames'] == 0, summary


@pytest.mark.timeout(180)
@pytest.mark.parametrize('rate_hz', [16000, 48000])
def test_foreign_bag_replays_with_every_utterance_answered(tmp_path, rate_hz):
    """Foreign topics skipped, rate measured, every utterance answered, every sentence right."""
    bag = tmp_path / f'robot_{rate_hz}'
    sentences = write_foreign_bag(bag, rate_hz=rate_hz)
    out = _replay(bag)
    assert f'sample_rate_hz:={rate_hz}' in out          # measured: the bag does not say it
    _check_answered(out, sentences)


@pytest.mark.slow
@pytest.mark.timeout(300)
@pytest.mark.parametrize('flavor, rate_hz', [('mgonzs13', 48000), ('ros_drivers', 16000),
                                             ('ros_drivers', 48000)])
def test_foreign_bag_of_audio_common_replays_with_every_utterance_answered(
        tmp_path, flavor, rate_hz, audio_common_env):
    """
    The same bag with the audio as audio_common messages, through the relay.

    No ``--sample-rate-hz``: the rate is the one the messages declare (issue 36: it fell back
    to 16 kHz, and the relay refused every chunk).
    """
    env = audio_common_env(flavor)
    bag = tmp_path / f'robot_{flavor}_{rate_hz}'
    sentences = write_foreign_bag(bag, rate_hz=rate_hz, flavor=flavor)
    out = _replay(bag, '--audio-common', audio_common.FLAVORS[flavor], env=env)
    for node in ('ssl_node', 'asr_bridge_node', 'audio_common_relay'):
        assert re.search(rf'started {node} \(pid \d+\): .* -p sample_rate_hz:={rate_hz}',
                         out), node
    _check_answered(out, sentences)
    with open_bag(bag) as reader:        # every chunk of the bag relayed, and read by both
        (chunks,) = [c.msgcount for c in reader.connections
                     if c.topic == next(iter(audio_common.TOPICS[flavor]))]
    for node, summary in (('audio_common_relay', f'{chunks} chunks relayed, 0 dropped, 0 frames'),
                          ('ssl_node', rf'{chunks} chunks, .* 0 chunks \(0 frames\) lost in'),
                          ('asr_bridge_node', f'{chunks} chunks, ')):
        assert re.search(rf'\[{node}\] .*\]: {summary}', out), (node, out[-6000:])
