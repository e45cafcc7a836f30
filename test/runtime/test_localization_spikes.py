"""Tests of phase locking: spikes at the positive half-wave peaks, sub-sample times."""

from binaural_ssl.localization.spikes import pair_spikes, phase_locked_spikes
import numpy as np
import pytest


@pytest.mark.parametrize('freq, phase', [(500.0, 0.3), (1234.5, 2.0), (3000.0, -1.0)])
def test_spike_times_of_a_pure_tone(freq, phase):
    """One spike per period, at the analytic peak times, to a small fraction of a sample."""
    rate = 16000
    n = 4000
    t = np.arange(n) / rate
    tone = 0.5 * np.cos(2 * np.pi * freq * t + phase)
    spikes = phase_locked_spikes(tone[None, :])
    # Peaks of cos(w t + phase): w t + phase = 2 pi m.
    m = np.arange(-2, int(freq * n / rate) + 3)
    peaks = (2 * np.pi * m - phase) / (2 * np.pi * freq) * rate
    peaks = peaks[(peaks > 1.5) & (peaks < n - 2.5)]
    inner = spikes.time[(spikes.time > 1.0) & (spikes.time < n - 2.0)]
    assert inner.size == peaks.size
    np.testing.assert_allclose(inner, peaks, atol=0.03 if freq < 2000 else 0.12)
    np.testing.assert_allclose(spikes.amplitude, 0.5, rtol=0.02 if freq < 2000 else 0.05)
    assert np.all(spikes.channel == 0)


def test_no_spikes_on_the_negative_half_wave():
    """A negative-only signal (peaks below zero) gives no spike."""
    t = np.arange(1000) / 16000
    signal = -1.5 + np.cos(2 * np.pi * 500 * t)
    assert phase_locked_spikes(signal[None, :]).time.size == 0


def test_pairs_stay_within_their_channel():
    """Pairing takes the nearest right spike of the same channel only."""
    t = np.arange(2000) / 16000
    left = np.stack([np.sin(2 * np.pi * 300 * t), np.zeros_like(t)])
    right = np.stack([np.zeros_like(t), np.sin(2 * np.pi * 300 * t)])
    pairs = pair_spikes(phase_locked_spikes(left), phase_locked_spikes(right), n_samples=2000)
    assert pairs.channel.size == 0
    pairs = pair_spikes(phase_locked_spikes(left), phase_locked_spikes(left), n_samples=2000)
    np.testing.assert_allclose(pairs.itd_samples, 0.0)


def test_spike_stream_windows_equal_direct_detection(rng):
    """Spikes detected chunk by chunk and cut into windows equal detection on each window."""
    from binaural_ssl.localization.spikes import SpikeStream

    bands = rng.standard_normal((3, 5000)).astype(np.float32)
    stream = SpikeStream()
    for a, b in [(0, 1), (1, 2), (2, 700), (700, 701), (701, 5000)]:
        stream.push(bands[:, a:b])
    for start, end in [(0, 2000), (1000, 3000), (2999, 5000), (10, 13)]:
        got = stream.window(start, end)
        want = phase_locked_spikes(bands[:, start:end])
        np.testing.assert_array_equal(got.channel, want.channel)
        np.testing.assert_array_equal(got.time, want.time)
        np.testing.assert_array_equal(got.amplitude, want.amplitude)
    stream.discard_before(3000)
    np.testing.assert_array_equal(stream.window(3000, 5000).time,
                                  phase_locked_spikes(bands[:, 3000:5000]).time)
