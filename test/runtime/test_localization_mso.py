"""Tests of the MSO: Jeffress coincidence detection of interaural delays."""

from binaural_ssl.localization.features import FeatureSpec, window_features
from binaural_ssl.localization.mso import max_itd_s, n_delay_neurons
import numpy as np
import pytest


def test_number_of_delay_neurons_follows_head_and_rate():
    """KEMAR-sized head: ~0.68 ms largest ITD -> 23 neurons at 16 kHz, 67 at 48 kHz."""
    assert max_itd_s(0.18) == pytest.approx(0.675e-3, rel=0.01)
    assert n_delay_neurons(0.18, sample_rate_hz=16000) == 23
    assert n_delay_neurons(0.18, sample_rate_hz=48000) == 67
    assert n_delay_neurons(0.30, sample_rate_hz=16000) > 23


def _delayed_noise(rng, delay: int, n: int = 8000):
    x = rng.standard_normal(n + 64)
    left = x[32:32 + n]
    right = x[32 - delay:32 - delay + n]   # right[k] = left[k - delay]: the left ear leads
    return np.stack([left, right], axis=1)


@pytest.mark.parametrize('delay', [-6, -2, 0, 3, 7])
def test_pure_interaural_delay_lights_the_right_neuron(rng, delay):
    """Right lagging by d samples fires neuron middle + d in every channel with 2 f dt < 1."""
    spec = FeatureSpec()
    bank = spec.make_filterbank()
    bands = bank.process(_delayed_noise(rng, delay))
    s_mso, _ = window_features(bands, spec=spec, centres_hz=bank.centres_hz)
    middle = (spec.n_neurons - 1) // 2
    dt_s = abs(delay) / spec.sample_rate_hz
    for i, freq in enumerate(bank.centres_hz):
        if 2 * freq * dt_s < 0.8:
            assert np.argmax(s_mso[i]) == middle + delay, (i, freq)


def test_delays_beyond_half_a_period_are_not_counted(rng):
    """At 3 kHz a 0.44 ms delay (2 f dt = 2.6) cannot fire its neuron; it aliases instead."""
    spec = FeatureSpec()
    bank = spec.make_filterbank()
    bands = bank.process(_delayed_noise(rng, 7))
    s_mso, _ = window_features(bands, spec=spec, centres_hz=bank.centres_hz)
    middle = (spec.n_neurons - 1) // 2
    high = int(np.argmin(np.abs(bank.centres_hz - 3000.0)))
    assert s_mso[high, middle + 7] == 0
    assert s_mso[high].sum() > 0
    half_period = spec.sample_rate_hz / (2 * bank.centres_hz[high])
    fired = np.nonzero(s_mso[high])[0] - middle
    assert np.all(np.abs(fired) < half_period + 0.5)
