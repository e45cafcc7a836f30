"""Tests of the LSO: log(A1/A2) at the spike times, sign following the louder ear."""

from binaural_ssl.localization.features import FeatureSpec, window_features
from binaural_ssl.localization.lso import lso_neuron
import numpy as np
import pytest


@pytest.mark.parametrize('gain_left, gain_right, side',
                         [(1.0, 0.25, 1), (0.3, 1.0, -1), (0.5, 0.5, 0)])
def test_lso_sign_follows_the_louder_ear(rng, gain_left, gain_right, side):
    """Left louder -> neurons above the middle, right louder -> below, equal -> middle."""
    spec = FeatureSpec()
    bank = spec.make_filterbank()
    x = rng.standard_normal(8000)
    bands = bank.process(np.stack([gain_left * x, gain_right * x], axis=1))
    _, s_lso = window_features(bands, spec=spec, centres_hz=bank.centres_hz)
    middle = (spec.n_neurons - 1) // 2
    peak = np.argmax(s_lso, axis=1) - middle
    assert np.all(np.sign(peak) == side)


def test_level_difference_maps_linearly_and_clips():
    """+-range_db map to the outer neurons, 0 dB to the middle, beyond clips."""
    ratios = np.log(10.0 ** (np.array([-48.0, -24.0, 0.0, 12.0, 24.0, 90.0]) / 20.0))
    neurons = lso_neuron(ratios, n_neurons=23, range_db=24.0)
    np.testing.assert_array_equal(neurons, [0, 0, 11, 17, 22, 22])
