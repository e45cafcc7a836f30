"""Spectral subtraction and observation adding (``binaural_ssl.speech.enhance``)."""

from binaural_ssl.errors import ParameterError
from binaural_ssl.speech.enhance import DenoiseConfig, spectral_subtraction
import numpy as np
import pytest

SR = 16000


def _noisy(rng):
    """Return a tone burst (1-2 s of 3 s) in white noise, and the noise."""
    t = np.arange(3 * SR) / SR
    tone = 0.3 * np.sin(2 * np.pi * 440 * t) * ((t > 1.0) & (t < 2.0))
    noise = 0.05 * rng.standard_normal(t.size)
    return (tone + noise).astype(np.float32), noise


def test_observation_adding_mixes_the_enhanced_and_the_noisy_signal(rng):
    """noisy_share s: (1 - s) * enhanced + s * noisy; 0 is enhancement alone, 1 the input."""
    noisy, _ = _noisy(rng)
    enhanced = spectral_subtraction(noisy, sample_rate_hz=SR)
    half = spectral_subtraction(noisy, sample_rate_hz=SR, config=DenoiseConfig(noisy_share=0.5))
    assert half.dtype == np.float32 and half.shape == noisy.shape
    np.testing.assert_allclose(half, 0.5 * enhanced + 0.5 * noisy, atol=1e-6)
    whole = spectral_subtraction(noisy, sample_rate_hz=SR, config=DenoiseConfig(noisy_share=1.0))
    np.testing.assert_allclose(whole, noisy, atol=1e-6)
    # The noise in the pause: enhanced < half < noisy.
    pause = slice(0, int(0.9 * SR))
    powers = [float(np.mean(x[pause] ** 2)) for x in (enhanced, half, noisy)]
    assert powers[0] < powers[1] < powers[2]


def test_noisy_share_out_of_range_is_refused():
    """A share outside 0..1 is a ParameterError naming the bound."""
    with pytest.raises(ParameterError, match='noisy_share'):
        DenoiseConfig(noisy_share=1.5)
