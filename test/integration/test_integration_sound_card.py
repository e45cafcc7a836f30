"""
audio_capture_node through PortAudio on a virtual sound card, into ssl_node over DDS.

The fixture starts a user-mode PulseAudio daemon of its own (its own runtime directory) with a
null sink ``ears``; an ALSA PCM ``binaural_ears`` (the ``pulse`` plugin, on the sink's
monitor) is the capture device PortAudio's ALSA host API lists. A talker rendered through the
KEMAR head is played into the sink; the node records its monitor.
"""

import math
import os
from pathlib import Path
import shutil
import subprocess
import sys
import time

from binaural_ssl.audio import write_wav
from geometry_msgs.msg import PoseWithCovarianceStamped
import numpy as np
import pytest
from ros_test_utils import wait_for, wait_until

pytestmark = [pytest.mark.ros, pytest.mark.integration]

SINK = 'ears'
PCM = 'binaural_ears'
ASOUNDRC = f"""pcm.{PCM} {{
    type pulse
    device "{SINK}.monitor"
    hint {{ show on description "the null sink {SINK}'s monitor" }}
}}
"""


def _skip(reason: str):
    pytest.skip(' '.join(reason.split())[:300])


class SoundCard:
    """A PulseAudio daemon of a test's own: ``env`` for its clients, ``stop()`` to end it."""

    def __init__(self, root: Path):
        for program in ('pulseaudio', 'pactl', 'paplay'):
            if shutil.which(program) is None:
                _skip(f'{program} is not installed (bash .ci/setup installs PulseAudio)')
        (root / 'config' / 'alsa').mkdir(parents=True)
        (root / 'config' / 'pulse').mkdir()
        (root / 'config' / 'alsa' / 'asoundrc').write_text(ASOUNDRC)
        (root / 'config' / 'pulse' / 'client.conf').write_text('autospawn = no\n')
        (root / 'runtime').mkdir(mode=0o700)
        self.env = {**os.environ, 'XDG_RUNTIME_DIR': f'{root}/runtime',
                    'XDG_CONFIG_HOME': f'{root}/config', 'HOME': str(root),
                    'PULSE_RUNTIME_PATH': f'{root}/runtime/pulse',
                    'PULSE_SERVER': f'unix:{root}/runtime/pulse/native'}
        self._log = root / 'daemon.log'
        with open(self._log, 'wb') as out:
            self._daemon = subprocess.Popen(
                ['pulseaudio', '-n', '--daemonize=no', '--exit-idle-time=-1',
                 '--use-pid-file=no', '--system=no', '-L', 'module-native-protocol-unix',
                 '-L', f'module-null-sink sink_name={SINK} rate=48000 channels=2'],
                env=self.env, stdout=out, stderr=subprocess.STDOUT)

    def check(self) -> None:
        """Wait for the daemon to answer and PortAudio to list the PCM; else skip in one line."""
        if not wait_until(lambda: self._daemon.poll() is not None or self._answers(), 20.0,
                          poll_s=0.1) or self._daemon.poll() is not None:
            errors = [line for line in self._log.read_text().splitlines()
                      if line.startswith('E:')]
            _skip(f'PulseAudio did not start: {(errors or ["no error line"])[-1]}')
        probe = subprocess.run(
            [sys.executable, '-c', 'import sounddevice; '
             'print([d["name"] for d in sounddevice.query_devices()])'],
            env=self.env, capture_output=True, text=True)
        if PCM not in probe.stdout:
            _skip(f'PortAudio does not list the ALSA PCM {PCM} (libasound2-plugins missing?): '
                  f'{probe.stdout.strip() or probe.stderr.strip().splitlines()[-1:]}')

    def _answers(self) -> bool:
        return subprocess.run(['pactl', 'info'], env=self.env,
                              capture_output=True).returncode == 0

    def play(self, path: Path) -> None:
        """Play a file into the sink, at its pace (returns when it has been played)."""
        subprocess.run(['paplay', f'--device={SINK}', str(path)], env=self.env, check=True,
                       timeout=60.0)

    def stop(self) -> None:
        """End the daemon (idempotent)."""
        if self._daemon.poll() is None:
            self._daemon.terminate()
            try:
                self._daemon.wait(10.0)
            except subprocess.TimeoutExpired:
                self._daemon.kill()
                self._daemon.wait()


@pytest.fixture
def sound_card(tmp_path):
    """Give a running ``SoundCard`` (skips in one line where none can run); stop it after."""
    card = SoundCard(tmp_path / 'pulse')
    try:
        card.check()
        yield card
    finally:
        card.stop()


def _talker(path: Path, azimuth_deg: float, rate_hz: int) -> None:
    """Write a talker at ``azimuth_deg``: two utterances between pauses of 1 s."""
    from binaural_ssl.lab.sim.render import render_source
    from binaural_ssl.lab.sim.tts import load_utterance, shipped_utterances

    mono, rate = load_utterance(shipped_utterances()[0])
    pause = np.zeros(rate, np.float32)
    ears = render_source(np.concatenate([pause, mono, pause, mono, pause]),
                         source_rate_hz=rate, azimuth_deg=azimuth_deg, sample_rate_hz=rate_hz,
                         ego_noise_db_spl=40.0, rng=np.random.default_rng(3))
    write_wav(path, ears / max(1.0, float(np.max(np.abs(ears)))), rate_hz)


def _azimuths(ros_harness) -> list:
    """Collect ``(azimuth, sd)`` in degrees from ``/ssl/azimuth``."""
    azimuths = []
    ros_harness.probe.create_subscription(
        PoseWithCovarianceStamped, '/ssl/azimuth',
        lambda m: azimuths.append((
            math.degrees(2.0 * math.atan2(m.pose.pose.orientation.z, m.pose.pose.orientation.w)),
            math.degrees(math.sqrt(m.pose.covariance[35])))),
        10)
    return azimuths


@pytest.mark.parametrize('rate_hz', [16000, 48000])
def test_a_talker_played_into_a_sound_card_is_localized(tmp_path, sound_card, ros_harness,
                                                        node_processes, rate_hz):
    """
    +60 deg played into the card, captured at 16 kHz or 48 kHz: ssl_node near +60 deg.

    The card delivers audio at the pace of the wall clock, and no input overrun is counted.
    (Windows that hold little speech are uncertain, sd > 40 deg, and may be anywhere: the
    median is checked; ``-s`` prints the errors of all and of the confident estimates.)
    """
    from binaural_ssl.nodes.topics import AUDIO, AUDIO_QOS
    from std_msgs.msg import Int16MultiArray

    _talker(tmp_path / 'talker.wav', 60.0, 48000)
    azimuths = _azimuths(ros_harness)
    chunks = ros_harness.collect(Int16MultiArray, AUDIO, AUDIO_QOS)
    ssl = node_processes('ssl_node', params={'sample_rate_hz': rate_hz})
    capture = node_processes('audio_capture_node', env=sound_card.env,
                             params={'device': PCM, 'sample_rate_hz': rate_hz})
    ssl.wait_for_output('listening on', timeout_s=60.0)
    capture.wait_for_output('ready in', timeout_s=60.0)      # a subscription is matched
    wait_for(lambda: chunks, 20.0, what='the first chunk from the card')
    first = time.monotonic()
    sound_card.play(tmp_path / 'talker.wav')
    wait_for(lambda: len(azimuths) >= 6, 20.0, what='six /ssl/azimuth estimates')
    received, wall_s = list(chunks), time.monotonic() - first
    capture.stop()
    summary = [line for line in capture.output().splitlines() if 'chunks published' in line]
    azimuth, sd = np.array(azimuths).T
    error, sure = np.abs(azimuth - 60.0), sd < 10.0
    print(f'\n{rate_hz} Hz: {len(azimuth)} estimates, median {np.median(azimuth):.2f} deg, '
          f'|error| median {np.median(error):.2f} max {error.max():.2f} deg; {sure.sum()} '
          f'with sd < 10 deg: |error| max {error[sure].max(initial=0.0):.2f} deg; '
          f'{summary[-1:]}')
    assert abs(float(np.median(azimuth)) - 60.0) < 10.0, azimuths
    frames = sum(m.layout.dim[0].size for m in received)
    assert frames / rate_hz > 0.8 * wall_s, (frames, wall_s)
    assert len(summary) == 1 and summary[0].endswith(' 0 input overruns'), capture.output()


def test_a_sound_card_that_goes_away_ends_the_node_in_one_line(sound_card, ros_harness,
                                                               node_processes):
    """The sound server ends under the node: one error line and exit code 1, not silence."""
    from binaural_ssl.nodes.topics import AUDIO, AUDIO_QOS
    from std_msgs.msg import Int16MultiArray

    chunks = ros_harness.collect(Int16MultiArray, AUDIO, AUDIO_QOS)
    capture = node_processes('audio_capture_node', env=sound_card.env, params={'device': PCM})
    wait_for(lambda: chunks, 60.0, what='the first chunk from the card')
    sound_card.stop()
    assert capture.wait(20.0) == 1, capture.output()
    lines = [line for line in capture.output().splitlines() if 'error' in line.lower()]
    assert lines == [f"audio_capture_node: error: the input device '{PCM}' stopped delivering "
                     'audio (unplugged, or its sound server ended)'], capture.output()
