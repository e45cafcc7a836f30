"""Tests of the gammatone filterbank (cochlear stage, Sec. II)."""

from binaural_ssl.errors import ParameterError
from binaural_ssl.localization.filterbank import (
    erb_space, FilterbankConfig, gammatone_sos, GammatoneFilterbank)
import numpy as np
import pytest
import scipy.signal


def test_erb_space_spans_the_range_and_widens_with_frequency():
    """The 20 centres run from 200 to 4000 Hz with growing spacing (ERB scale)."""
    centres = erb_space(200.0, 4000.0, 20)
    assert centres.shape == (20,)
    assert centres[0] == pytest.approx(200.0)
    assert centres[-1] == pytest.approx(4000.0)
    steps = np.diff(centres)
    assert np.all(steps > 0) and np.all(np.diff(steps) > 0)


@pytest.mark.parametrize('rate', [16000, 48000])
def test_unit_gain_at_each_centre_frequency(rate):
    """Each filter has gain ~1 at its centre and peaks there (within a few percent)."""
    centres = FilterbankConfig().centres_hz()
    sos = gammatone_sos(centres, sample_rate_hz=rate)
    for freq, section in zip(centres, sos):
        _, h = scipy.signal.sosfreqz(section, worN=[freq], fs=rate)
        assert abs(h[0]) == pytest.approx(1.0, abs=0.02)
        grid = np.linspace(0.7 * freq, 1.3 * freq, 601)
        _, response = scipy.signal.sosfreqz(section, worN=grid, fs=rate)
        assert grid[np.argmax(np.abs(response))] == pytest.approx(freq, rel=0.03)


def test_streaming_equals_batch(rng):
    """Filtering in uneven chunks continues the state exactly."""
    bank = GammatoneFilterbank(FilterbankConfig(), sample_rate_hz=16000)
    audio = rng.standard_normal((5000, 2)).astype(np.float32)
    whole = bank.process(audio)
    bank.reset()
    cuts = [0, 1, 7, 1000, 1001, 3333, 5000]
    pieces = [bank.process(audio[a:b]) for a, b in zip(cuts[:-1], cuts[1:])]
    np.testing.assert_allclose(np.concatenate(pieces, axis=2), whole, rtol=0, atol=1e-12)


def test_tone_passes_its_own_channel_only():
    """A 1 kHz tone is strongest in the channel centred nearest 1 kHz."""
    bank = GammatoneFilterbank(FilterbankConfig(), sample_rate_hz=16000)
    t = np.arange(8000) / 16000
    tone = np.sin(2 * np.pi * 1000.0 * t)
    out = bank.process(np.stack([tone, tone], axis=1))
    power = np.mean(out[0, :, 2000:] ** 2, axis=1)
    assert np.argmax(power) == np.argmin(np.abs(bank.centres_hz - 1000.0))


def test_bad_designs_are_rejected():
    """Centres at or above Nyquist and inverted ranges give ParameterError."""
    with pytest.raises(ParameterError, match='Nyquist'):
        gammatone_sos([5000.0], sample_rate_hz=8000)
    with pytest.raises(ParameterError, match='low_hz'):
        FilterbankConfig(low_hz=4000.0, high_hz=200.0)
    with pytest.raises(ParameterError, match='n_channels'):
        FilterbankConfig(n_channels=0)


def test_fast_kernel_matches_public_sosfilt(rng):
    """The compiled-kernel path gives the same output and state as scipy.signal.sosfilt."""
    audio = rng.standard_normal((3000, 2))
    fast = GammatoneFilterbank(FilterbankConfig(), sample_rate_hz=16000)
    slow = GammatoneFilterbank(FilterbankConfig(), sample_rate_hz=16000)
    slow.use_kernel = False
    for a, b in [(0, 1000), (1000, 3000)]:
        np.testing.assert_allclose(fast.process(audio[a:b]), slow.process(audio[a:b]),
                                   rtol=0, atol=1e-12)
    reference = np.stack([scipy.signal.sosfilt(fast.sos[3], audio[:, e]) for e in (0, 1)])
    fast.reset()
    np.testing.assert_allclose(fast.process(audio)[:, 3, :], reference, atol=1e-12)
