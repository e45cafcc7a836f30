"""
Lateral superior olive (Sec. II): interaural level differences at the MSO spike times.

For every left spike paired with a right spike (the same points in time the MSO uses), the
LSO takes ``log(A1 / A2)`` of the two peak amplitudes (Fig. 1) and the neuron whose level band
holds it fires. The paper sets the number of LSO neurons equal to the MSO's (``l_J = m_J``);
the ``J`` neurons split ``[-range_db, +range_db]`` evenly (values beyond clip to the outer
neurons), neurons above the middle one preferring a louder left ear.
"""

from binaural_ssl.localization.spikes import SpikePairs
import numpy as np
import numpy.typing as npt

DEFAULT_LSO_RANGE_DB = 24.0


def log_level_ratio(pairs: SpikePairs) -> npt.NDArray[np.float64]:
    """Return ``log(A1 / A2)`` (natural log, left over right) per pair, shape (P,)."""
    return np.log(pairs.amplitude_left) - np.log(pairs.amplitude_right)


def lso_neuron(log_ratio: npt.NDArray[np.float64], *, n_neurons: int,
               range_db: float = DEFAULT_LSO_RANGE_DB) -> npt.NDArray[np.intp]:
    """Return the LSO neuron index (0..J-1) of each ``log(A1/A2)`` value."""
    half = (n_neurons - 1) // 2
    range_log = range_db / 20.0 * np.log(10.0)
    neuron = np.rint(log_ratio / range_log * half).astype(np.intp) + half
    return np.clip(neuron, 0, n_neurons - 1)


def lso_counts(pairs: SpikePairs, *, valid: npt.NDArray[np.bool_], n_channels: int,
               n_neurons: int, range_db: float = DEFAULT_LSO_RANGE_DB,
               weights: npt.NDArray[np.float64] | None = None) -> npt.NDArray[np.float64]:
    """
    Count the firings of each LSO neuron in one window: ``S^LSO``.

    Parameters
    ----------
    pairs : SpikePairs
        Left spikes with their nearest right spike.
    valid : np.ndarray, shape (P,), bool
        The pairs the MSO counted (same points in time for both cues).
    n_channels, n_neurons : int
        ``I`` and ``J`` (``l_J = m_J``).
    range_db : float
        Level difference mapped to the outer neurons.
    weights : np.ndarray, shape (P,), optional
        Weight of each pair's spike (default 1: plain counts).

    Returns
    -------
    np.ndarray, shape (I, J)
        Spike counts.

    """
    neuron = lso_neuron(log_level_ratio(pairs)[valid], n_neurons=n_neurons, range_db=range_db)
    flat = pairs.channel[valid] * n_neurons + neuron
    counts = np.bincount(flat, weights=None if weights is None else weights[valid],
                         minlength=n_channels * n_neurons)
    return counts.reshape(n_channels, n_neurons).astype(np.float64)
