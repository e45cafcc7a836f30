"""Tests of the dB SPL reference and of the fan ego noise (level, tones, coherence)."""

from binaural_ssl.errors import AudioFormatError, ParameterError
from binaural_ssl.lab.sim.levels import (active_rms, db_spl_to_rms, level_db_spl, rms_to_db_spl,
                                         scale_to_db_spl, SPL_REFERENCE_DB)
from binaural_ssl.lab.sim.noise import fan_noise, FanConfig, FanNoise
import numpy as np
import pytest
import scipy.signal

RATE = 16000


def test_reference_is_documented_and_invertible():
    """Full-scale RMS 1.0 is 100 dB SPL; 60 dB SPL is RMS 0.01."""
    assert SPL_REFERENCE_DB == 100.0
    assert db_spl_to_rms(60.0) == pytest.approx(0.01)
    assert db_spl_to_rms(80.0) == pytest.approx(0.1)
    assert rms_to_db_spl(db_spl_to_rms(73.5)) == pytest.approx(73.5)
    assert rms_to_db_spl(0.0) == float('-inf')


def test_scale_to_db_spl_plain_and_active(rng):
    """Plain scaling matches the RMS; active scaling ignores leading/trailing silence."""
    x = rng.standard_normal(RATE)
    assert level_db_spl(scale_to_db_spl(x, 60.0)) == pytest.approx(60.0, abs=0.01)
    padded = np.concatenate([np.zeros(RATE), x, np.zeros(2 * RATE)])
    scaled = scale_to_db_spl(padded, 60.0, sample_rate_hz=RATE)
    assert 100 + 20 * np.log10(active_rms(scaled, sample_rate_hz=RATE)) == pytest.approx(60.0)
    assert level_db_spl(scaled[RATE:2 * RATE]) == pytest.approx(60.0, abs=0.1)


def test_level_errors():
    """Silence, NaN and absurd levels are refused with the value in the message."""
    with pytest.raises(AudioFormatError, match='silent'):
        scale_to_db_spl(np.zeros(100), 60.0)
    with pytest.raises(AudioFormatError, match='NaN'):
        scale_to_db_spl(np.array([np.nan, 1.0]), 60.0)
    with pytest.raises(ParameterError, match='between -50 and 130 dB SPL, got 200'):
        db_spl_to_rms(200)


@pytest.mark.parametrize('level', [40.0, 60.0, 70.0])
def test_fan_noise_level_at_the_ears(rng, level):
    """The fan noise is at the requested level (mean of both ears) within 0.5 dB."""
    noise = fan_noise(4 * RATE, sample_rate_hz=RATE, level_db_spl=level, rng=rng)
    assert noise.shape == (4 * RATE, 2) and noise.dtype == np.float32
    assert level_db_spl(noise) == pytest.approx(level, abs=0.5)
    for ear in (0, 1):
        assert level_db_spl(noise[:, ear]) == pytest.approx(level, abs=1.0)


def test_fan_noise_has_blade_pass_tones_and_partly_correlated_ears(rng):
    """The spectrum peaks at the blade-pass frequency and its harmonics; the ears share some."""
    config = FanConfig()
    noise = fan_noise(4 * RATE, sample_rate_hz=RATE, rng=rng, config=config)
    freqs, power = scipy.signal.welch(noise[:, 0], RATE, nperseg=4096)
    for k in (1, 2):
        near = np.abs(freqs - k * config.blade_pass_hz) < 12
        away = (np.abs(freqs - k * config.blade_pass_hz) > 60) & \
            (np.abs(freqs - k * config.blade_pass_hz) < 200)
        assert power[near].max() > 10 * np.median(power[away])
    correlation = np.corrcoef(noise.T.astype(np.float64))[0, 1]
    assert 0.3 < correlation < 0.95


def test_fan_noise_stream_is_continuous_and_level_stable(rng):
    """Blocks of a stream join without jumps and keep the level of one long call."""
    stream = FanNoise(sample_rate_hz=RATE, level_db_spl=60.0, rng=rng)
    blocks = [stream.generate(160) for _ in range(400)]
    joined = np.concatenate(blocks)
    assert level_db_spl(joined) == pytest.approx(60.0, abs=0.5)
    steps = np.abs(np.diff(joined[:, 0]))
    boundaries = steps[159::160]
    assert boundaries.max() < 6 * steps.std() + steps.mean()


def test_fan_noise_bad_inputs(rng):
    """Bad levels, frame counts and configs are refused."""
    with pytest.raises(ParameterError, match='between 0 and 110 dB SPL'):
        fan_noise(10, sample_rate_hz=RATE, level_db_spl=150, rng=rng)
    with pytest.raises(ParameterError, match='whole number'):
        fan_noise(-1, sample_rate_hz=RATE, rng=rng)
    with pytest.raises(ParameterError, match='coherence must be between 0 and 1, got 2'):
        FanConfig(coherence=2)
    with pytest.raises(ParameterError, match='Generator'):
        fan_noise(10, sample_rate_hz=RATE, rng=None)
