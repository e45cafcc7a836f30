"""
Cochlear stage of the SSL model (Sec. II, Fig. 4): an ERB-spaced gammatone filterbank.

Both ear signals are split into ``I`` frequency components ``f_i in F`` (20 channels between
200 and 4000 Hz in the paper). The filters are designed by ``scipy.signal.gammatone`` (4th-order
IIR; poles placed analytically, unit gain at the centre frequency) and run as second-order
sections, which stay
numerically stable at 48 kHz where the low channels' poles crowd the unit circle. The
streaming class keeps the filter state between chunks, so that filtering a signal in pieces
gives the same output as filtering it at once.
"""

from dataclasses import dataclass

from binaural_ssl.errors import ParameterError
from binaural_ssl.ranges import check_ranges, Range
import numpy as np
import numpy.typing as npt
import scipy.signal

try:  # The compiled kernel behind scipy.signal.sosfilt, without its per-call checks (which
    # cost more than the filtering itself for 20 channels x 1024-frame chunks).
    from scipy.signal._sosfilt import _sosfilt as _sosfilt_kernel
except ImportError:  # pragma: no cover - other scipy layouts fall back to the public call
    _sosfilt_kernel = None

# Glasberg & Moore (1990) ERB scale constants.
_EAR_Q = 9.26449
_MIN_BW_HZ = 24.7


def erb_space(low_hz: float, high_hz: float, n_channels: int) -> npt.NDArray[np.float64]:
    """
    Return ``n_channels`` centre frequencies equally spaced on the ERB-rate scale.

    Parameters
    ----------
    low_hz, high_hz : float
        The lowest and highest centre frequencies (both included), Hz.
    n_channels : int
        Number of channels ``I``.

    Returns
    -------
    np.ndarray, shape (n_channels,)
        Centre frequencies in Hz, ascending.

    """
    if n_channels < 1:
        raise ParameterError(f'n_channels must be at least 1, got {n_channels}')
    if not 0.0 < low_hz < high_hz:
        raise ParameterError(
            f'need 0 < low_hz < high_hz, got low_hz={low_hz}, high_hz={high_hz}')
    if n_channels == 1:
        return np.array([float(low_hz)])
    # ERB-rate (number of ERBs below f): E(f) = Q log(1 + f / (Q * minBW)).
    scale = _EAR_Q * _MIN_BW_HZ
    erb_lo, erb_hi = np.log1p(low_hz / scale), np.log1p(high_hz / scale)
    return scale * np.expm1(np.linspace(erb_lo, erb_hi, n_channels))


# FilterbankConfig's bounds (``binaural_ssl.ranges``; low_hz is also below high_hz).
RANGES = {
    'n_channels': Range(1, 128, '', 'frequency components I'),
    'low_hz': Range(20.0, 24000.0, 'Hz', 'lowest centre frequency'),
    'high_hz': Range(20.0, 24000.0, 'Hz', 'highest centre frequency'),
}


@dataclass(frozen=True)
class FilterbankConfig:
    """
    Design of the gammatone filterbank (Sec. II: 20 channels, 200-4000 Hz).

    Attributes
    ----------
    n_channels : int
        Number of frequency components ``I``.
    low_hz, high_hz : float
        Lowest and highest centre frequency, Hz.

    """

    n_channels: int = 20
    low_hz: float = 200.0
    high_hz: float = 4000.0

    def __post_init__(self) -> None:
        """Validate the ranges."""
        check_ranges(self, RANGES)
        if not self.low_hz < self.high_hz:
            raise ParameterError(
                f'need 20 Hz <= low_hz < high_hz, got low_hz={self.low_hz}, '
                f'high_hz={self.high_hz}')

    def centres_hz(self) -> npt.NDArray[np.float64]:
        """Return the ERB-spaced centre frequencies, shape (n_channels,)."""
        return erb_space(self.low_hz, self.high_hz, self.n_channels)


def gammatone_sos(centres_hz: npt.ArrayLike, *,
                  sample_rate_hz: float) -> npt.NDArray[np.float64]:
    """
    Design one 4th-order gammatone IIR filter per centre frequency, as second-order sections.

    Parameters
    ----------
    centres_hz : array_like, shape (I,)
        Centre frequencies, each below the Nyquist frequency.
    sample_rate_hz : float
        Sample rate of the signal.

    Returns
    -------
    np.ndarray, shape (I, n_sections, 6)
        ``sos`` arrays for ``scipy.signal.sosfilt`` (unit gain at each centre frequency).

    """
    centres = np.atleast_1d(np.asarray(centres_hz, dtype=np.float64))
    nyquist = sample_rate_hz / 2.0
    if np.any(centres >= nyquist) or np.any(centres <= 0):
        raise ParameterError(
            f'centre frequencies must be between 0 and {nyquist:g} Hz (Nyquist), '
            f'got {centres.min():g}..{centres.max():g} Hz')
    sections = []
    for freq in centres:
        b, _ = scipy.signal.gammatone(float(freq), 'iir', fs=float(sample_rate_hz))
        # The 4th-order gammatone has a fourfold complex pole pair at
        # exp((-2 pi 1.019 ERB(f) +- j 2 pi f) / fs). Rooting scipy's expanded 8th-order
        # denominator for it is ill-conditioned (at 48 kHz a pole lands outside the unit
        # circle), so the poles are placed analytically; the zeros come from scipy's
        # numerator (distinct, well-conditioned) and the gain is set to 1 at f.
        erb_hz = float(freq) / _EAR_Q + _MIN_BW_HZ
        pole = np.exp((-2.0 * np.pi * 1.019 * erb_hz + 2j * np.pi * float(freq))
                      / float(sample_rate_hz))
        poles = np.array([pole, np.conj(pole)] * 4)
        sos = scipy.signal.zpk2sos(np.roots(b), poles, 1.0)
        _, response = scipy.signal.sosfreqz(sos, worN=[float(freq)], fs=float(sample_rate_hz))
        sos[0, :3] /= np.abs(response[0])
        sections.append(sos)
    return np.stack(sections)


class GammatoneFilterbank:
    """
    Streaming binaural gammatone filterbank.

    ``process`` takes ``(frames, 2)`` chunks and returns ``(2, I, frames)`` float32 band
    signals (ear, channel, time), continuing the filter state (``zi``, float64) from the
    previous chunk. The filters run in float64; only their output is stored as float32, which
    halves the memory traffic of the spike stages.
    """

    def __init__(self, config: FilterbankConfig, *, sample_rate_hz: float) -> None:
        """Design the filters for ``sample_rate_hz`` and zero the state."""
        self.config = config
        self.sample_rate_hz = float(sample_rate_hz)
        self.centres_hz = config.centres_hz()
        self.sos = gammatone_sos(self.centres_hz, sample_rate_hz=sample_rate_hz)
        # State per channel: (ears, sections, 2), the layout of the compiled kernel.
        self._zi = np.zeros((self.n_channels, 2, self.sos.shape[1], 2))
        self.use_kernel = _sosfilt_kernel is not None

    @property
    def n_channels(self) -> int:
        """Return the number of frequency channels ``I``."""
        return int(self.centres_hz.size)

    def reset(self) -> None:
        """Forget the filter state (as if silence preceded the next chunk)."""
        self._zi[...] = 0.0

    def process(self, chunk: npt.NDArray[np.floating]) -> npt.NDArray[np.float32]:
        """
        Filter one chunk of both ears through every channel.

        Parameters
        ----------
        chunk : np.ndarray, shape (frames, 2)
            Float audio, channel 0 = left ear.

        Returns
        -------
        np.ndarray, shape (2, I, frames), float32
            Band signals per ear and channel.

        """
        x = np.ascontiguousarray(np.asarray(chunk, dtype=np.float64).T)  # (2, frames)
        out = np.empty((2, self.n_channels, x.shape[1]), dtype=np.float32)
        if x.shape[1] == 0:
            return out
        for i in range(self.n_channels):
            # One call per channel filters both ears, continuing the state zi.
            if self.use_kernel:
                y = x.copy()
                zi = self._zi[i]
                _sosfilt_kernel(self.sos[i], y, zi)   # in place on y and zi
                out[:, i, :] = y
            else:
                out[:, i, :], zi = scipy.signal.sosfilt(
                    self.sos[i], x, axis=-1, zi=np.moveaxis(self._zi[i], 0, 1))
                self._zi[i] = np.moveaxis(zi, 1, 0)
        return out
