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


def _peaks(y: npt.NDArray[np.floating]
           ) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp], npt.NDArray[np.float64],
                      npt.NDArray[np.float64]]:
    """Return (channel, peak sample, sub-sample offset, amplitude) of the half-wave peaks."""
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
    amplitude = y1 - 0.25 * (y0 - y2) * offset
    return channel, k1, offset, amplitude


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
    channel, k1, offset, amplitude = _peaks(np.asarray(bands))
    return Spikes(channel=channel, time=k1.astype(np.float64) + offset, amplitude=amplitude)


class SpikeStream:
    """
    Phase-locked spikes of a band stream, detected once per sample and cut into windows.

    ``push`` detects the peaks of each new chunk (with two samples of context, so a peak on a
    chunk boundary is found once); ``window(start, end)`` returns the spikes that
    ``phase_locked_spikes`` would find in the samples ``start..end-1`` alone, with times
    relative to ``start``, bit for bit. Overlapping windows so share the detection work.
    """

    def __init__(self) -> None:
        """Start empty."""
        self.reset()

    def reset(self) -> None:
        """Forget all spikes and the context."""
        self._context: npt.NDArray[np.float32] | None = None
        self._position = 0
        self._chunks: list[tuple[int, int, npt.NDArray[np.intp], npt.NDArray[np.intp],
                                 npt.NDArray[np.float64], npt.NDArray[np.float64]]] = []

    def push(self, bands: npt.NDArray[np.floating]) -> None:
        """Add the next ``(I, n)`` samples of one ear."""
        n = bands.shape[1]
        if self._context is None:
            y, origin = bands, self._position
        else:
            y = np.concatenate([self._context, bands], axis=1)
            origin = self._position - self._context.shape[1]
        if y.shape[1] >= 3:
            channel, k1, offset, amplitude = _peaks(y)
            index = k1 + origin
            if index.size:
                self._chunks.append((int(index.min()), int(index.max()), channel, index,
                                     offset, amplitude))
        self._context = y[:, -2:].copy() if y.shape[1] >= 2 else y.copy()
        self._position += n

    def window(self, start: int, end: int) -> Spikes:
        """Return the spikes of samples ``start..end-1`` (peaks at ``start+1..end-2``)."""
        parts = []
        for first, last, channel, index, offset, amplitude in self._chunks:
            if last < start + 1 or first > end - 2:
                continue
            keep = (index >= start + 1) & (index <= end - 2)
            parts.append((channel[keep], index[keep], offset[keep], amplitude[keep]))
        if not parts:
            empty = np.zeros(0)
            return Spikes(np.zeros(0, dtype=np.intp), empty, empty)
        channel = np.concatenate([p[0] for p in parts])
        # Chunks are in time order and each is sorted by (channel, time): a stable sort by
        # channel (a radix sort on small integers) gives the (channel, time) order.
        order = np.argsort(channel.astype(np.uint8 if channel.max() < 256 else np.int32),
                           kind='stable')
        index = np.concatenate([p[1] for p in parts])[order]
        offset = np.concatenate([p[2] for p in parts])[order]
        amplitude = np.concatenate([p[3] for p in parts])[order]
        return Spikes(channel=channel[order], time=(index - start).astype(np.float64) + offset,
                      amplitude=amplitude)

    def discard_before(self, start: int) -> None:
        """Drop the chunks whose spikes all lie before sample ``start``."""
        self._chunks = [c for c in self._chunks if c[1] >= start]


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
