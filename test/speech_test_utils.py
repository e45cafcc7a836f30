"""
Speech test helpers that tests of every floor share (pure: no ROS, no lab).

- ``DOMAIN`` and ``FixedEngine``: a small domain and an engine whose N-best list is given, so a
  test exercises the decision logic, not decoding.
- ``speech_like(duration_s, rng)``, ``stereo(mono, left_gain, right_gain)``: a stand-in for
  speech and its two ears.
- ``cli_error(args, capsys)``: run the CLI, expect exit 1 with a one-line error; return it.
"""

from binaural_ssl.cli import main as cli_main
from binaural_ssl.speech.engines import Hypothesis, RecognizerEngine
import numpy as np

SR = 16000
DOMAIN = ['pick up the red cup', 'pick up the red ball', 'turn left', 'turn right',
          'what is on the chair', 'the cup is on the chair']


class FixedEngine(RecognizerEngine):
    """An engine returning a fixed N-best list (the decision logic is tested, not decoding)."""

    name = 'fixed'
    calibration = 'pocketsphinx'  # stands in for pocketsphinx: its calibrated defaults
    scores_paths = True  # (with the N-best margin)

    def __init__(self, texts):
        self.texts = texts

    def _decode(self, pcm):
        return [Hypothesis(t, -1.0) for t in self.texts]


def speech_like(duration_s, rng, *, syllable_hz=4.0):
    """Return a harmonic complex with a syllabic envelope (a stand-in for speech)."""
    t = np.arange(int(duration_s * SR)) / SR
    f0 = 140.0 + 20.0 * np.sin(2 * np.pi * 0.7 * t)
    phase = 2 * np.pi * np.cumsum(f0) / SR
    voiced = sum(np.sin(k * phase) / k for k in range(1, 25))
    envelope = np.clip(np.sin(np.pi * syllable_hz * t), 0, None) ** 0.5
    return (voiced * envelope + 0.05 * rng.standard_normal(t.size)).astype(np.float32)


def stereo(mono, left_gain, right_gain):
    """Return ``mono`` at the two ears with the given gains, ``(n, 2)`` float32."""
    return np.stack([mono * left_gain, mono * right_gain], axis=1).astype(np.float32)


def cli_error(args, capsys):
    """Run the CLI with ``args``; assert exit 1 with one line and no traceback; return it."""
    code = cli_main(args)
    err = capsys.readouterr().err.strip()
    assert code == 1
    assert len(err.splitlines()) == 1 and 'Traceback' not in err
    return err
