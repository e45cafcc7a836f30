"""
audio_common's audio messages -> ``audio_common_relay`` -> ``/audio/stereo`` -> the nodes.

Each flavor of ``audio_common_msgs`` (ros-drivers' AudioDataStamped + AudioInfo, mgonzs13's
AudioStamped) is built from its published definitions with colcon, once per session
(``audio_common_test_utils``), and every process that touches it runs in the sourced
environment of that build; this test process never imports it.

- Live: a child publishes real rclpy messages of the flavor (one chunk left out, so its
  header stamps show a gap); the relay's ``/audio/stereo`` holds the same frames, numbered with
  the gap. Then messages of another rate: each is dropped, counted, with one ERROR line that
  names the ``sample_rate_hz`` to restart with.
- Bag: a speech scene (one sentence from +45 deg, fan noise; 16 kHz for ros-drivers, 48 kHz
  for mgonzs13) recorded as the driver's topics with rosbags, played by ``binaural-ssl bag
  play`` (which waits for the relay, which waits for ssl_node): ssl_node's estimates inside
  the sentence lie within one 15-degree bin of the truth and no chunk is lost.
"""

from audio_common_test_utils import FLAVORS, write_bag
from binaural_ssl.launch import node_command
import numpy as np
import pytest
from ros_test_utils import cli_command, python_command, wait_for, wait_until
from test_integration_helpers import RELIABLE, ssl_params, yaw_deg

pytestmark = [pytest.mark.ros, pytest.mark.integration, pytest.mark.slow]

CHUNK = 512
MISSING = 10           # the chunk the live publisher leaves out
T0_NS = 1_000_000_000_000
RELAY = node_command('audio_common_relay')

PUBLISHER = """
import sys, time
import numpy as np
import rclpy
from rclpy.qos import qos_profile_sensor_data
from audio_common_msgs.msg import *
flavor, rate, first, count, skip = sys.argv[1], *map(int, sys.argv[2:6])
rclpy.init()
node = rclpy.create_node('audio_common_driver')
if flavor == 'ros_drivers':
    pub = node.create_publisher(AudioDataStamped, 'audio_stamped', 10)
    info_pub = node.create_publisher(AudioInfo, 'audio_info', 1)
else:
    pub = node.create_publisher(AudioStamped, 'audio', qos_profile_sensor_data)
deadline = time.monotonic() + 60
while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
    time.sleep(0.01)
pcm = np.random.default_rng(3).integers(-20000, 20000, (100 * {chunk}, 2)).astype(np.int16)
if flavor == 'ros_drivers':
    while info_pub.get_subscription_count() < 1 and time.monotonic() < deadline:
        time.sleep(0.01)
    info = AudioInfo(channels=2, sample_rate=rate, sample_format='S16LE',
                     bitrate=rate * 32, coding_format='wave')
for k in range(first, first + count):
    if k == skip:
        continue
    stamp = 10**9 + k * {chunk} * 10**9 // 16000
    chunk = pcm[k * {chunk}:(k + 1) * {chunk}].reshape(-1)
    if flavor == 'ros_drivers':
        info_pub.publish(info)
        msg = AudioDataStamped()
        msg.audio.data = chunk.tobytes()
    else:
        msg = AudioStamped()
        msg.audio.audio_data.int16_data = chunk.tolist()
        msg.audio.info.format, msg.audio.info.channels = 8, 2
        msg.audio.info.rate, msg.audio.info.chunk = rate, {chunk}
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 10**9)
    pub.publish(msg)
    time.sleep(0.02)
time.sleep(0.5)
print('published', flush=True)
""".replace('{chunk}', str(CHUNK))


def _chunks(first: int, count: int) -> list[np.ndarray]:
    pcm = np.random.default_rng(3).integers(-20000, 20000, (100 * CHUNK, 2)).astype(np.int16)
    return [pcm[k * CHUNK:(k + 1) * CHUNK] for k in range(first, first + count)]


def test_the_relay_without_its_messages_ends_with_one_line(node_processes):
    """No audio_common_msgs installed: exit 1 and one line that says what to build."""
    relay = node_processes(cmd=RELAY + ['--ros-args', '-p', 'input:=AudioStamped'])
    assert relay.wait(60.0) == 1
    lines = relay.output().strip().splitlines()
    assert len(lines) == 1 and 'audio_common_msgs is not installed' in lines[0], lines
    assert 'mgonzs13/audio_common' in lines[0]


@pytest.mark.parametrize('flavor', sorted(FLAVORS))
def test_live_messages_are_relayed_frame_for_frame(flavor, audio_common_env, ros_harness,
                                                   node_processes):
    """Real rclpy messages: the same frames, a counter that skips the lost chunk; bad rate out."""
    from binaural_ssl.nodes.conversions import first_frame_of, msg_to_stereo
    from std_msgs.msg import Int16MultiArray
    env = audio_common_env(flavor)
    other = sorted(set(FLAVORS.values()) - {FLAVORS[flavor]})[0]
    wrong = node_processes(cmd=RELAY + ['--ros-args', '-p', f'input:={other}'], env=env)
    assert wrong.wait(60.0) == 1
    assert f'the installed audio_common_msgs has no {other}' in wrong.output()

    received = ros_harness.collect(Int16MultiArray, '/audio/stereo', RELIABLE)
    relay = node_processes(cmd=RELAY + ['--ros-args', '-p', f'input:={FLAVORS[flavor]}',
                                        '-p', 'min_subscribers:=1'], env=env)
    # The relay reads the driver once it sees the probe's reader; the probe's reader may match
    # the relay's writer later (discovery is not symmetric), and chunks sent before are lost.
    wait_for(lambda: ros_harness.probe.count_publishers('/audio/stereo') > 0, 60.0,
             what="the probe matched to the relay's /audio/stereo")
    driver = node_processes(cmd=python_command(PUBLISHER) + [flavor, '16000', '0', '20',
                                                             str(MISSING)], env=env)
    assert driver.wait(90.0) == 0, driver.output() + relay.output()
    wait_for(lambda: len(received) >= 19, 30.0, what='19 relayed chunks')
    sent = [c for k, c in enumerate(_chunks(0, 20)) if k != MISSING]
    assert all(np.array_equal(msg_to_stereo(m), c) for m, c in zip(received, sent))
    assert [first_frame_of(m) for m in received] == [
        k * CHUNK for k in range(20) if k != MISSING]

    bad = node_processes(cmd=python_command(PUBLISHER) + [flavor, '48000', '20', '5', '-1'],
                         env=env)
    assert bad.wait(90.0) == 0, bad.output()
    assert relay.stop() == 0
    log = relay.output()
    assert log.count('ERROR') >= 1 and 'at 48000 Hz' in log and 'expected' in log, log
    # the rate to restart with (the readers' rate is read-only: the relay cannot pass it on)
    assert 'restart the relay, ssl_node and asr_bridge_node with sample_rate_hz:=48000' in log
    relayed = int(log.split(' chunks relayed')[0].split()[-1])
    assert relayed == len(received) and f'{24 - relayed} dropped' in log, log
    assert relayed < 24      # the ros-drivers relay drops from the first AudioInfo that disagrees


def test_the_relay_is_ready_once_the_nodes_it_feeds_are(
        audio_common_env, ros_harness, node_processes):
    """
    Its latched ~/ready says true only once its subscribers' nodes say they are ready.

    Issue 36: the bag player, waiting for the relay (which offered no ready state), played
    into an ASR bridge still loading its recognizer; the first sentence was never answered.
    """
    from binaural_ssl.nodes.topics import STATUS_QOS
    from std_msgs.msg import Bool, Int16MultiArray
    fed = ros_harness.create_node('fed_node')
    fed.create_subscription(Int16MultiArray, '/audio/stereo', lambda m: None, RELIABLE)
    fed_ready = fed.create_publisher(Bool, '~/ready', STATUS_QOS)
    fed_ready.publish(Bool(data=False))
    states = ros_harness.collect(Bool, '/audio_common_relay/ready', STATUS_QOS)
    relay = node_processes(cmd=RELAY + ['--ros-args', '-p', 'input:=AudioStamped',
                                        '-p', 'min_subscribers:=1'],
                           env=audio_common_env('mgonzs13'))
    relay.wait_for_output('listening on /audio', 60.0)      # its subscriber is there
    wait_for(lambda: states, 30.0, what="the relay's ready state")
    assert not wait_until(lambda: states[-1].data, 3.0), relay.output()  # past the 2 s grace
    fed_ready.publish(Bool(data=True))
    wait_for(lambda: states[-1].data, 30.0, what='the relay ready')
    assert 'ready in' in relay.output()


def _speech(rate_hz: int, rng) -> tuple[np.ndarray, float, float]:
    """Return int16 audio of 1 s of fan noise, a sentence from +45 deg, 1 s of noise."""
    from binaural_ssl.audio import to_int16
    from binaural_ssl.domain import load_domain
    from binaural_ssl.lab.sim.noise import fan_noise
    from binaural_ssl.lab.sim.render import render_source
    from binaural_ssl.lab.sim.tts import load_utterance, shipped_utterances

    utterance = next(u for u in shipped_utterances() if u.text in set(load_domain()))
    mono, rate = load_utterance(utterance)
    speech = render_source(mono, source_rate_hz=rate, azimuth_deg=45.0, sample_rate_hz=rate_hz,
                           speech_db_spl=62.0, ego_noise_db_spl=45.0, rng=rng)
    noise = [fan_noise(rate_hz, sample_rate_hz=rate_hz, level_db_spl=45.0, rng=rng)
             for _ in range(2)]
    audio = np.concatenate([noise[0], speech, noise[1]])
    return to_int16(audio), 1.0, 1.0 + speech.shape[0] / rate_hz


@pytest.mark.parametrize('flavor, rate_hz', [('ros_drivers', 16000), ('mgonzs13', 48000)])
def test_a_bag_of_audio_common_reaches_ssl_node(flavor, rate_hz, audio_common_env,
                                                ros_harness, node_processes, tmp_path, rng):
    """The bag player -> relay -> ssl_node: estimates at +45 deg, nothing lost."""
    from geometry_msgs.msg import PoseWithCovarianceStamped
    env = audio_common_env(flavor)
    pcm, start_s, end_s = _speech(rate_hz, rng)
    bag = write_bag(flavor, tmp_path / 'bag', pcm, rate_hz=rate_hz, t0_ns=T0_NS,
                    chunk_frames=rate_hz // 16)
    estimates = []
    ros_harness.probe.create_subscription(
        PoseWithCovarianceStamped, '/ssl/azimuth',
        lambda m: estimates.append((m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
                                    - T0_NS * 1e-9, yaw_deg(m.pose.pose.orientation))),
        RELIABLE)
    ssl = node_processes('ssl_node', params=ssl_params(use_sim_time=True,
                                                       sample_rate_hz=rate_hz))
    relay = node_processes(cmd=RELAY + [
        '--ros-args', '-p', f'input:={FLAVORS[flavor]}', '-p', f'sample_rate_hz:={rate_hz}',
        '-p', 'min_subscribers:=1'], env=env)
    # The player waits for the relay and the relay for ssl_node; the probe's own reader of
    # /ssl/azimuth must have matched too, or the first estimates are lost.
    wait_for(lambda: ros_harness.probe.count_publishers('/ssl/azimuth') > 0, 60.0,
             what="the probe matched to ssl_node's /ssl/azimuth")
    player = node_processes(cmd=cli_command('bag', 'play', str(bag), '--wait-for-subscribers',
                                            '1'), env=env)
    assert player.wait(120.0) == 0, player.output() + relay.output()
    wait_for(lambda: any(t >= end_s - 0.5 for t, _ in estimates) or not ssl.running(), 30.0,
             what='estimates up to the end of the sentence')
    assert relay.stop() == 0 and ssl.stop() == 0
    inside = [az for t, az in estimates if start_s + 0.5 <= t <= end_s]
    assert len(inside) >= 2, (estimates, ssl.output())
    assert abs(float(np.median(inside)) - 45.0) <= 15.0, inside
    assert ' 0 dropped' in relay.output(), relay.output()
    assert '0 chunks (0 frames) lost in transit' in ssl.output(), ssl.output()
