"""Per-channel SNR masking (``LocalizerConfig.channel_snr_db``): noisy channels drop out."""

from binaural_ssl.errors import ParameterError
from binaural_ssl.lab.sim.noise import speech_shaped_noise
from binaural_ssl.lab.sim.render import render_source
from binaural_ssl.localization.gate import ActivityGate
from binaural_ssl.localization.localizer import Localizer, LocalizerConfig
from binaural_ssl.localization.model import load_model
import numpy as np
import pytest

RATE = 16000
LEAD_S = 3.0


@pytest.fixture(scope='module')
def model():
    return load_model()


@pytest.fixture(scope='module')
def talker_in_noise() -> np.ndarray:
    """Return a talker at -30 deg after 3 s of steady noise at +60 deg, 5 dB SNR, (n, 2)."""
    from binaural_ssl.lab.sim import tts

    speech = np.concatenate([np.asarray(tts.load_utterance(u)[0], np.float64)
                             for u in tts.shipped_utterances()[:2]])
    mono = np.concatenate([np.zeros(int(LEAD_S * RATE)), speech])
    talker = render_source(mono, source_rate_hz=RATE, azimuth_deg=-30.0, speech_db_spl=60.0,
                           rng=np.random.default_rng(1))
    steady = speech_shaped_noise(mono.size, reference=speech, sample_rate_hz=RATE,
                                 rng=np.random.default_rng(2))
    noise = render_source(steady, source_rate_hz=RATE, azimuth_deg=60.0, speech_db_spl=55.0,
                          distance_m=2.0, rng=np.random.default_rng(3))
    n = min(talker.shape[0], noise.shape[0])
    return talker[:n] + noise[:n]


@pytest.mark.parametrize('value', [-1.0, 41.0])
def test_channel_snr_db_out_of_range_is_refused(value):
    with pytest.raises(ParameterError, match='channel_snr_db'):
        LocalizerConfig(channel_snr_db=value)


def test_channel_snr_db_is_off_by_default():
    assert LocalizerConfig().channel_snr_db == 0.0


def test_gate_reports_each_band_excess_over_its_floor():
    gate = ActivityGate(3, sample_rate_hz=1000, activity_db=3.5, floor_s=1.0)
    assert np.all(gate.channel_excess_db(np.ones(3)) == 0.0)        # no floor yet
    gate.push(np.ones((2, 3, 1000)))
    window = np.array([1.0, 10.0, 2.0])
    gate.decide(window, end_sample=1000)
    np.testing.assert_allclose(gate.channel_excess_db(window),
                               [0.0, 10.0, 10.0 * np.log10(2.0)], atol=1e-9)


def test_every_channel_dropped_gives_the_no_evidence_posterior(model, talker_in_noise):
    """channel_snr_db at its top: every active window sees only uniform channels."""
    estimates = Localizer(model, config=LocalizerConfig(channel_snr_db=40.0)).process(
        talker_in_noise)
    active = [e.posterior for e in estimates if e.active]
    assert len(active) >= 3
    for posterior in active[1:]:
        np.testing.assert_allclose(posterior, active[0])


def test_masking_keeps_the_talker_against_a_steady_noise_source(model, talker_in_noise):
    def near_talker(config):
        found = [e.azimuth_deg for e in Localizer(model, config=config).process(talker_in_noise)
                 if e.active and e.t_end_s > LEAD_S]
        assert len(found) >= 5
        return float(np.mean(np.abs(np.array(found) + 30.0) <= 15.0))

    plain = near_talker(LocalizerConfig())
    masked = near_talker(LocalizerConfig(channel_snr_db=3.0))
    assert masked >= 0.75       # free field, 5 dB SNR: 7 of 8 windows (6 of 8 without)
    assert masked >= plain
