"""
Phase locking of the organ of Corti (Sec. II, Fig. 1): one spike per positive half-wave peak.

A spike is emitted where a band signal reaches a local maximum on its positive side. The spike
time is refined below one sample by fitting a parabola through the peak sample and its two
neighbours, so that interaural delays finer than a sample period survive (at 16 kHz one sample
is 62.5 us, a tenth of the largest ITD of a human-sized head). Everything is vectorized over
channels and samples; no Python loop runs over spikes.
"""

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt


@dataclass(frozen=True)
class Spikes:
    """
    Spikes of one ear, all channels together, sorted by (channel, time).

    Attributes
    ----------
    channel : np.ndarray, shape (S,), int
        Channel index ``i`` of each spike.
    time : np.ndarray, shape (S,), float
        Sub-sample peak time in samples from the start of the analysed block.
    amplitude : np.ndarray, shape (S,), float
        Interpolated (positive) peak amplitude ``A`` of each spike.

    """

    channel: npt.NDArray[np.intp]
    time: npt.NDArray[np.float64]
    amplitude: npt.NDArray[np.float64]


def phase_locked_spikes(bands: npt.NDArray[np.floating]) -> Spikes:
    """
    Return the spikes at the positive half-wave peaks of every channel.

    Parameters
    ----------
    bands : np.ndarray, shape (I, n)
        Band signals of one ear (output of the gammatone filterbank).

    Returns
    -------
    Spikes
        Peaks at samples ``1..n-2`` with ``y[k-1] < y[k] >= y[k+1]`` and ``y[k] > 0``; the
        time and amplitude come from the parabola through ``y[k-1], y[k], y[k+1]``.

    """
    y = np.asarray(bands)
    slope = np.diff(y, axis=1)
    mask = (slope[:, :-1] > 0.0) & (slope[:, 1:] <= 0.0) & (y[:, 1:-1] > 0.0)
    channel, k = np.nonzero(mask)
    k1 = k + 1
    y0 = y[channel, k].astype(np.float64)
    y1 = y[channel, k1].astype(np.float64)
    y2 = y[channel, k1 + 1].astype(np.float64)
    curvature = y0 - 2.0 * y1 + y2  # < 0 at a strict maximum, 0 only on a flat top
    safe = np.where(curvature < 0.0, curvature, -1.0)
    offset = np.where(curvature < 0.0, 0.5 * (y0 - y2) / safe, 0.0)
    offset = np.clip(offset, -0.5, 0.5)
    time = k1.astype(np.float64) + offset
    amplitude = y1 - 0.25 * (y0 - y2) * offset
    return Spikes(channel=channel, time=time, amplitude=amplitude)


@dataclass(frozen=True)
class SpikePairs:
    """
    Left spikes paired with their nearest right spike of the same channel.

    Attributes
    ----------
    channel : np.ndarray, shape (P,), int
        Channel index of the pair.
    itd_samples : np.ndarray, shape (P,), float
        ``t_right - t_left`` in samples: positive when the left ear leads (source on the left).
    amplitude_left, amplitude_right : np.ndarray, shape (P,), float
        Peak amplitudes ``A1`` (left) and ``A2`` (right) of the two spikes.

    """

    channel: npt.NDArray[np.intp]
    itd_samples: npt.NDArray[np.float64]
    amplitude_left: npt.NDArray[np.float64]
    amplitude_right: npt.NDArray[np.float64]


def pair_spikes(left: Spikes, right: Spikes, *, n_samples: int) -> SpikePairs:
    """
    Pair each left spike with the closest right spike in time within the same channel.

    Parameters
    ----------
    left, right : Spikes
        Spikes of the two ears of one block of ``n_samples`` samples.
    n_samples : int
        Length of the block (spike times lie in ``[0, n_samples)``).

    Returns
    -------
    SpikePairs
        One pair per left spike that has a right spike in its channel.

    """
    if left.time.size == 0 or right.time.size == 0:
        empty = np.zeros(0)
        return SpikePairs(np.zeros(0, dtype=np.intp), empty, empty, empty)
    stride = float(n_samples + 8)
    # One sorted key axis for all channels: channel * stride + time.
    key_left = left.channel * stride + left.time
    key_right = right.channel * stride + right.time
    idx = np.searchsorted(key_right, key_left)
    before = np.clip(idx - 1, 0, key_right.size - 1)
    after = np.clip(idx, 0, key_right.size - 1)
    use_after = np.abs(key_right[after] - key_left) < np.abs(key_right[before] - key_left)
    match = np.where(use_after, after, before)
    same = right.channel[match] == left.channel
    match = match[same]
    return SpikePairs(
        channel=left.channel[same],
        itd_samples=right.time[match] - left.time[same],
        amplitude_left=left.amplitude[same],
        amplitude_right=right.amplitude[match])
