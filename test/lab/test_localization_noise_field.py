"""The localizer's noise estimates: a steady source in the speech pauses, heard where it is."""

from binaural_ssl.lab.sim.noise import speech_shaped_noise
from binaural_ssl.lab.sim.render import render_source
from binaural_ssl.localization.localizer import Localizer, LocalizerConfig
from binaural_ssl.localization.model import load_model
import numpy as np
import pytest

RATE = 16000


@pytest.fixture(scope='module')
def model():
    return load_model()


def steady_source(azimuth_deg: float, seconds: float = 6.0) -> np.ndarray:
    """Return a steady speech-shaped noise at ``azimuth_deg`` in the free field, (n, 2)."""
    from binaural_ssl.lab.sim import tts

    rng = np.random.default_rng(7)
    speech = tts.load_utterance(tts.shipped_utterances()[0])[0]
    mono = speech_shaped_noise(int(seconds * RATE), reference=speech, sample_rate_hz=RATE,
                               rng=rng)
    return render_source(mono, source_rate_hz=RATE, azimuth_deg=azimuth_deg, rng=rng)


def test_a_steady_source_gives_noise_estimates_near_its_direction(model):
    localizer = Localizer(model, config=LocalizerConfig(noise_every=2))
    estimates = localizer.process(steady_source(45.0))
    noise = [e for e in estimates if e.noise]
    assert len(noise) >= 5
    assert not any(e.active for e in noise)                  # the floor, not a talker
    assert abs(float(np.median([e.azimuth_deg for e in noise])) - 45.0) <= 15.0


def test_without_noise_every_nothing_changes(model):
    audio = steady_source(-60.0, seconds=3.0)
    plain = Localizer(model).process(audio)
    assert not any(e.noise for e in plain)
    noisy = Localizer(model, config=LocalizerConfig(noise_every=3)).process(audio)
    assert [e.active for e in plain] == [e.active for e in noisy]
    assert [e.azimuth_deg for e in plain if e.active] == [e.azimuth_deg for e in noisy
                                                          if e.active]


def test_the_benchmarks_exclusion_drops_windows_at_the_measured_source():
    """``benchmark ssl-noise``'s exclusion: windows near the pauses' source go, others stay."""
    from binaural_ssl.lab.benchmarks.ssl_noise_source import _excluding
    from binaural_ssl.localization.localizer import Estimate

    def estimate(t_s, azimuth_deg, *, active=True, noise=False):
        return Estimate(t_end_s=t_s, azimuth_deg=azimuth_deg, confidence=0.9,
                        variance_deg2=4.0, posterior=np.ones(13) / 13, active=active,
                        front_back_ambiguous=False, noise=noise)

    estimates = [estimate(0.5, 88.0, active=False, noise=True),
                 estimate(0.75, 92.0, active=False, noise=True),
                 estimate(1.0, 85.0), estimate(1.25, -30.0), estimate(1.5, 60.0)]
    kept = _excluding(estimates, exclusion_deg=15.0, rate=RATE)
    assert kept == {20000: -30.0, 24000: 60.0}
    assert len(_excluding(estimates[2:], exclusion_deg=15.0, rate=RATE)) == 3   # no pauses
