"""Tests of the IC layer: Eqs. (1)-(9) against a hand computation on a toy data set."""

import math

from binaural_ssl.errors import ParameterError
from binaural_ssl.localization.ic import (
    channel_softmax, fit_ic, ic_posterior, ic_response, ICConfig, mean_counts)
import numpy as np
import pytest

# Toy set: 2 channels (500 Hz below f_tau, 2000 Hz above), 3 neurons, 2 angles, 10 slots.
CENTRES = np.array([500.0, 2000.0])
COUNTS = np.array([
    [[4, 1, 0], [2, 2, 0]],   # angle 0
    [[2, 1, 0], [2, 0, 0]],   # angle 0
    [[0, 1, 3], [0, 1, 1]],   # angle 1
    [[0, 3, 5], [0, 1, 3]],   # angle 1
], dtype=float)
LABELS = np.array([0, 0, 1, 1])
CONFIG = ICConfig(omega_e_mso=0.6, omega_e_lso=0.6, omega_i_lso=0.5, f_tau_hz=1400.0)


def _p1_channel0_neuron1() -> float:
    # lambda = 1 (angle 0) and 2 (angle 1) spikes over 10 slots: rates 0.1 and 0.2, Eq. (2).
    like0 = 0.1 * math.exp(-0.1)
    like1 = 0.2 * math.exp(-0.2)
    return like1 / (like0 + like1)    # Eqs. (4)-(5), the uniform prior cancels


def test_mean_counts_is_eq_3():
    """Eq. (3): the per-angle mean of the counts."""
    lam = mean_counts(COUNTS, LABELS, n_angles=2)
    np.testing.assert_allclose(lam[0], [[3, 1, 0], [2, 1, 0]])
    np.testing.assert_allclose(lam[1], [[0, 2, 4], [0, 1, 2]])


def test_weights_match_hand_computation_of_eqs_2_to_8():
    """E^MSO, E^LSO, I^LSO of the toy set equal the hand-computed values."""
    w = fit_ic(COUNTS, COUNTS, LABELS, n_angles=2, n_slots=10, centres_hz=CENTRES,
               config=CONFIG)
    p1 = _p1_channel0_neuron1()      # ~0.644; 1 - p1 ~0.356 < 0.6 * p1 is pruned (Eq. 6)
    expected_e_mso = np.array([[[1, 0], [0, p1], [0, 1]],
                               [[1, 0], [0.5, 0.5], [0, 1]]])
    np.testing.assert_allclose(w.e_mso, expected_e_mso, atol=1e-12)
    # Eq. (7): LSO only at f >= f_tau (channel 1); same counts, so same posteriors.
    np.testing.assert_allclose(w.e_lso[0], 0.0)
    np.testing.assert_allclose(w.e_lso[1], expected_e_mso[1], atol=1e-12)
    # Eq. (8): inhibit 1 - P where P < 0.5 max P: angle 1 for neuron 0, angle 0 for neuron 2.
    np.testing.assert_allclose(w.i_lso[0], 0.0)
    np.testing.assert_allclose(w.i_lso[1], [[0, 1], [0, 0], [1, 0]], atol=1e-12)


def test_ic_response_is_eq_1_on_channel_fractions():
    """Eq. (1) on a test window, by hand."""
    w = fit_ic(COUNTS, COUNTS, LABELS, n_angles=2, n_slots=10, centres_hz=CENTRES,
               config=CONFIG)
    window = np.array([[1, 1, 2], [0, 2, 2]], dtype=float)
    s_ic = ic_response(window, window, w)
    p1 = _p1_channel0_neuron1()
    # channel 0 fractions (.25, .25, .5): MSO only.
    assert s_ic[0, 0] == pytest.approx(0.25)
    assert s_ic[0, 1] == pytest.approx(0.25 * p1 + 0.5)
    # channel 1 fractions (0, .5, .5): MSO .25/.75, LSO (E - I) -.25/.75.
    assert s_ic[1, 0] == pytest.approx(0.25 - 0.25)
    assert s_ic[1, 1] == pytest.approx(0.75 + 0.75)


def test_softmax_per_channel_is_eq_9():
    """Eq. (9): each channel's IC outputs normalized by a softmax."""
    s_ic = np.array([[0.0, math.log(3.0)], [1.0, 1.0]])
    out = channel_softmax(s_ic)
    np.testing.assert_allclose(out, [[0.25, 0.75], [0.5, 0.5]])
    post = ic_posterior(s_ic, gain=1.0)
    np.testing.assert_allclose(post, [0.25, 0.75])


def test_angles_without_training_windows_are_rejected():
    """Every angle needs data; thresholds outside [0, 1] are rejected."""
    with pytest.raises(ParameterError, match='needs training windows'):
        mean_counts(COUNTS, np.zeros(4, dtype=int), n_angles=2)
    with pytest.raises(ParameterError, match='omega_e_mso'):
        ICConfig(omega_e_mso=1.5)
