"""
Medial superior olive (Sec. II, Fig. 2): a Jeffress coincidence detector per channel (ITD).

Each channel has ``J`` delay neurons ``m_{i,j}``; neuron ``j`` is tuned to the interaural
delay ``(j - (J - 1) / 2)`` sample periods (right minus left spike time, so neurons above the
middle one prefer sources on the left). ``J`` follows from the interaural distance and the
sample rate: the largest ITD of a spherical head of diameter ``d`` (Woodworth,
``(d / 2c)(pi/2 + 1)``, ~0.68 ms for KEMAR's 0.18 m) in whole samples, on both sides. Only
delays shorter than half a period of the channel count (``2 f_i dt < 1``), as the mammalian
MSO relies on them.
"""

import math

from binaural_ssl.errors import ParameterError
from binaural_ssl.localization.spikes import SpikePairs
import numpy as np
import numpy.typing as npt

SPEED_OF_SOUND_M_S = 343.0


def max_itd_s(interaural_distance_m: float) -> float:
    """Return the largest ITD (s) of a spherical head: Woodworth's ``(r / c)(pi/2 + 1)``."""
    if not 0.05 <= interaural_distance_m <= 1.0:
        raise ParameterError(
            f'interaural_distance_m must be between 0.05 and 1.0 m, got {interaural_distance_m}')
    return interaural_distance_m / 2.0 / SPEED_OF_SOUND_M_S * (math.pi / 2.0 + 1.0)


def n_delay_neurons(interaural_distance_m: float, *, sample_rate_hz: float) -> int:
    """
    Return the number ``J`` of MSO delay neurons per channel (odd; the middle one is ITD 0).

    ``J = 2 * ceil(max_itd_s * sample_rate_hz) + 1``: one neuron per sample period of delay.
    """
    return 2 * int(math.ceil(max_itd_s(interaural_distance_m) * sample_rate_hz)) + 1


def mso_counts(pairs: SpikePairs, *, centres_hz: npt.NDArray[np.float64], n_neurons: int,
               sample_rate_hz: float, weights: npt.NDArray[np.float64] | None = None
               ) -> npt.NDArray[np.float64]:
    """
    Count the coincidences of each MSO neuron in one window: ``S^MSO``.

    Parameters
    ----------
    pairs : SpikePairs
        Left spikes with their nearest right spike (``spikes.pair_spikes``).
    centres_hz : np.ndarray, shape (I,)
        Centre frequency of each channel.
    n_neurons : int
        ``J``, odd.
    sample_rate_hz : float
        Sample rate of the band signals.
    weights : np.ndarray, shape (P,), optional
        Weight of each pair's spike (default 1: plain counts).

    Returns
    -------
    np.ndarray, shape (I, J)
        Spike counts; pairs with ``2 f_i dt >= 1`` or beyond the outer neurons are dropped.

    """
    n_channels = int(centres_hz.size)
    half = (n_neurons - 1) // 2
    neuron = np.rint(pairs.itd_samples).astype(np.intp) + half
    keep = mso_valid_pairs(pairs, centres_hz=centres_hz, n_neurons=n_neurons,
                           sample_rate_hz=sample_rate_hz)
    flat = pairs.channel[keep] * n_neurons + neuron[keep]
    counts = np.bincount(flat, weights=None if weights is None else weights[keep],
                         minlength=n_channels * n_neurons)
    return counts.reshape(n_channels, n_neurons).astype(np.float64)


def mso_valid_pairs(pairs: SpikePairs, *, centres_hz: npt.NDArray[np.float64], n_neurons: int,
                    sample_rate_hz: float) -> npt.NDArray[np.bool_]:
    """Return the mask of the pairs the MSO counts (same rule as ``mso_counts``), shape (P,)."""
    half = (n_neurons - 1) // 2
    dt_s = pairs.itd_samples / float(sample_rate_hz)
    neuron = np.rint(pairs.itd_samples).astype(np.intp) + half
    # Fig. 2: only delays below half a period of f_i, 2 f_i dt < 1.
    return ((2.0 * centres_hz[pairs.channel] * np.abs(dt_s) < 1.0)
            & (neuron >= 0) & (neuron < n_neurons))
