"""
GCC-PHAT with an ITD-to-azimuth map measured on the same head.

The generalized cross-correlation with phase transform (Knapp and Carter 1976) estimates the
interaural time difference (ITD) of a window; a map measured by rendering white-noise bursts
at known azimuths through the head's HRIRs (the same HRTF the audio was made with) turns the
ITD into an azimuth. This is the strongest classical two-microphone baseline a user would
calibrate on their own head, so it is the fair comparison for the biomimetic model.

Sign convention: ``itd_s = t_right - t_left``, positive when the left ear leads, i.e. for a
source on the robot's left (positive REP 103 azimuth).
"""

from dataclasses import dataclass
import json
from pathlib import Path

from binaural_ssl.audio import validate_stereo
from binaural_ssl.errors import DataFormatError, ParameterError
from binaural_ssl.lab.baselines.base import BaselineConfig, WindowBaseline
import numpy as np
import numpy.typing as npt
import scipy.signal

DEFAULT_MAP_AZIMUTHS_DEG = np.arange(-90.0, 90.1, 5.0)
"""Directions of the calibration bursts: the frontal half-plane every 5 degrees."""


def gcc_phat(left: npt.ArrayLike, right: npt.ArrayLike, *, sample_rate_hz: int,
             max_lag_s: float = 1e-3, interp: int = 8, min_freq_hz: float = 0.0,
             max_freq_hz: float | None = None) -> tuple[float, float]:
    """
    Estimate the delay of ``right`` relative to ``left`` by GCC-PHAT.

    Parameters
    ----------
    left, right : array_like, shape (frames,)
        The two ear signals of one window.
    sample_rate_hz : int
        Their sample rate.
    max_lag_s : float
        Only lags within +-max_lag_s are searched (the head's largest ITD plus a margin).
    interp : int
        Upsampling factor of the cross-correlation (zero-padded inverse FFT); the peak is
        then refined by a parabola through its neighbours.
    min_freq_hz, max_freq_hz : float
        Band of the phase transform (bins outside get zero weight); None = Nyquist.

    Returns
    -------
    lag_s : float
        ``t_right - t_left`` in seconds (positive: the left ear leads).
    peak : float
        Height of the PHAT correlation peak relative to its maximum possible value (0..1).

    """
    left = np.asarray(left, dtype=np.float64)
    right = np.asarray(right, dtype=np.float64)
    if left.ndim != 1 or left.shape != right.shape or left.size < 2:
        raise ParameterError(
            f'left and right must be 1-D of the same length >= 2, got {left.shape} and '
            f'{right.shape}')
    if max_lag_s <= 0.0:
        raise ParameterError(f'max_lag_s must be > 0, got {max_lag_s}')
    if not 1 <= interp <= 64:
        raise ParameterError(f'interp must be between 1 and 64, got {interp}')
    n = left.size
    nfft = 1 << int(np.ceil(np.log2(2 * n)))
    spec = np.conj(np.fft.rfft(left, nfft)) * np.fft.rfft(right, nfft)
    freqs = np.fft.rfftfreq(nfft, 1.0 / sample_rate_hz)
    top = sample_rate_hz / 2.0 if max_freq_hz is None else max_freq_hz
    weight = ((freqs >= min_freq_hz) & (freqs <= top)).astype(np.float64)
    magnitude = np.abs(spec)
    weight[magnitude < 1e-12 * max(float(magnitude.max()), 1e-300)] = 0.0
    if not np.any(weight):
        return 0.0, 0.0
    phat = np.where(weight > 0, spec / np.maximum(magnitude, 1e-300), 0.0) * weight
    n_out = nfft * interp
    cc = np.fft.irfft(phat, n_out)
    # The largest value an all-in-phase unit spectrum can reach (DC and Nyquist count once).
    ceiling = (weight[0] + 2.0 * weight[1:-1].sum() + weight[-1]) / n_out
    max_shift = min(int(np.ceil(max_lag_s * sample_rate_hz * interp)), n_out // 2 - 1)
    window = np.concatenate((cc[-max_shift:], cc[:max_shift + 1]))
    k = int(np.argmax(window))
    offset = 0.0
    if 0 < k < window.size - 1:
        y0, y1, y2 = window[k - 1], window[k], window[k + 1]
        denom = y0 - 2.0 * y1 + y2
        if denom < 0.0:
            offset = float(np.clip(0.5 * (y0 - y2) / denom, -0.5, 0.5))
    lag_s = (k - max_shift + offset) / (sample_rate_hz * interp)
    return float(lag_s), float(np.clip(window[k] / ceiling, 0.0, 1.0))


@dataclass(frozen=True)
class ItdMap:
    """
    A measured, monotone ITD -> azimuth map of one head at one sample rate.

    Attributes
    ----------
    azimuths_deg : tuple of float
        Calibration directions, increasing, in [-90, 90].
    itds_s : tuple of float
        Measured ITD (``t_right - t_left``) per direction, made non-decreasing.
    sample_rate_hz : int
        Rate the map was measured at.
    head_name : str
        Which head (for the cache file and the benchmark's report).

    """

    azimuths_deg: tuple[float, ...]
    itds_s: tuple[float, ...]
    sample_rate_hz: int
    head_name: str = 'kemar'

    def __post_init__(self) -> None:
        """Check the map is usable: same lengths, increasing azimuths, finite ITDs."""
        az = np.asarray(self.azimuths_deg, dtype=np.float64)
        itd = np.asarray(self.itds_s, dtype=np.float64)
        if az.ndim != 1 or az.size < 2 or az.shape != itd.shape:
            raise ParameterError(
                f'an ITD map needs >= 2 azimuths and as many ITDs, got {az.size} and {itd.size}')
        if not np.all(np.isfinite(itd)) or not np.all(np.isfinite(az)):
            raise ParameterError('an ITD map must hold finite values')
        if np.any(np.diff(az) <= 0.0) or az[0] < -90.0 or az[-1] > 90.0:
            raise ParameterError('ITD map azimuths must increase within [-90, 90] deg')
        if np.any(np.diff(itd) < 0.0):
            raise ParameterError('ITD map ITDs must not decrease with azimuth')

    @property
    def max_itd_s(self) -> float:
        """Return the largest absolute ITD of the map."""
        return float(np.max(np.abs(self.itds_s)))

    def azimuth_from_itd(self, itd_s: npt.ArrayLike) -> npt.NDArray[np.float64] | float:
        """Return the azimuth (deg) of an ITD (s), linear between calibration points."""
        itd = np.asarray(self.itds_s, dtype=np.float64)
        # Plateaus (equal ITDs at neighbouring lateral angles) get a vanishing slope so that
        # np.interp sees strictly increasing points; the answer there is their mean angle.
        ramp = np.arange(itd.size) * 1e-12
        result = np.interp(itd_s, itd + ramp, np.asarray(self.azimuths_deg, dtype=np.float64))
        return float(result) if np.ndim(result) == 0 else result

    def to_dict(self) -> dict:
        """Return a JSON-serialisable dict."""
        return {'azimuths_deg': list(self.azimuths_deg), 'itds_s': list(self.itds_s),
                'sample_rate_hz': self.sample_rate_hz, 'head_name': self.head_name}

    def save(self, path: str | Path) -> None:
        """Write the map as JSON."""
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(self.to_dict(), indent=1))

    @classmethod
    def load(cls, path: str | Path) -> 'ItdMap':
        """Read a map written by ``save`` (clear error for a foreign or corrupt file)."""
        try:
            data = json.loads(Path(path).read_text())
            return cls(tuple(float(a) for a in data['azimuths_deg']),
                       tuple(float(t) for t in data['itds_s']), int(data['sample_rate_hz']),
                       str(data.get('head_name', 'kemar')))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise DataFormatError(f'{path}: not an ITD map ({exc})') from None


def measure_itd_map(head, *, sample_rate_hz: int, rng: np.random.Generator,
                    azimuths_deg: npt.ArrayLike = DEFAULT_MAP_AZIMUTHS_DEG,
                    burst_s: float = 0.5, config: BaselineConfig | None = None,
                    head_name: str = 'kemar') -> ItdMap:
    """
    Measure the ITD of white-noise bursts rendered at known azimuths through ``head``.

    Parameters
    ----------
    head : HeadModel
        Anything with ``hrir(azimuth_deg, *, sample_rate_hz) -> (taps, 2)`` (left, right).
    sample_rate_hz : int
        Rate of the map (the rate of the audio it will be used on).
    rng : np.random.Generator
        Source of the bursts (a new burst per direction).
    azimuths_deg : array_like
        Calibration directions in [-90, 90], increasing.
    burst_s : float
        Burst length (s).
    config : BaselineConfig, optional
        Its band is used for the phase transform, as at run time.
    head_name : str
        Recorded in the map.

    Returns
    -------
    ItdMap
        The measured map (ITDs made non-decreasing by a running maximum, so that the
        inverse exists; pinna effects can make the raw curve wiggle near +-90 deg).

    """
    config = config or BaselineConfig(sample_rate_hz=sample_rate_hz)
    azimuths = np.asarray(azimuths_deg, dtype=np.float64)
    n = int(round(burst_s * sample_rate_hz))
    if n < 64:
        raise ParameterError(f'burst_s must give at least 64 frames, got {n}')
    itds = []
    for azimuth in azimuths:
        hrir = np.asarray(head.hrir(float(azimuth), sample_rate_hz=sample_rate_hz))
        burst = rng.standard_normal(n)
        ears = np.stack([scipy.signal.fftconvolve(burst, hrir[:, ch]) for ch in (0, 1)], 1)
        lag_s, _ = gcc_phat(ears[:, 0], ears[:, 1], sample_rate_hz=sample_rate_hz,
                            max_lag_s=1.5e-3, min_freq_hz=config.min_freq_hz,
                            max_freq_hz=config.max_freq_hz)
        itds.append(lag_s)
    monotone = np.maximum.accumulate(np.asarray(itds))
    return ItdMap(tuple(azimuths.tolist()), tuple(monotone.tolist()), int(sample_rate_hz),
                  head_name)


class GccPhat(WindowBaseline):
    """
    GCC-PHAT ITD estimate mapped to azimuth by a map measured on the same head.

    Parameters
    ----------
    head : HeadModel
        The head whose HRIRs give the map (unused when ``itd_map`` is given).
    config : BaselineConfig
        Rate, band and window.
    itd_map : ItdMap, optional
        A map measured beforehand (e.g. loaded from a cache); measured on ``head`` if None.
    rng : np.random.Generator, optional
        Bursts for measuring the map (seed 0 if None).

    """

    name = 'gcc_phat'

    def __init__(self, *, head, config: BaselineConfig, itd_map: ItdMap | None = None,
                 rng: np.random.Generator | None = None) -> None:
        super().__init__(head=head, config=config)
        if itd_map is None:
            itd_map = measure_itd_map(head, sample_rate_hz=config.sample_rate_hz,
                                      rng=rng or np.random.default_rng(0), config=config)
        if itd_map.sample_rate_hz != config.sample_rate_hz:
            raise ParameterError(
                f'the ITD map was measured at {itd_map.sample_rate_hz} Hz but the audio is at '
                f'{config.sample_rate_hz} Hz')
        self.itd_map = itd_map
        self.max_lag_s = itd_map.max_itd_s + 1e-4

    def itd_s(self, window: npt.NDArray) -> tuple[float, float]:
        """Return ``(itd_s, peak)`` of a ``(frames, 2)`` window."""
        return self._lag(validate_stereo(window, name='window'))

    def _lag(self, audio: npt.NDArray[np.float32]) -> tuple[float, float]:
        return gcc_phat(audio[:, 0], audio[:, 1], sample_rate_hz=self.sample_rate_hz,
                        max_lag_s=self.max_lag_s, min_freq_hz=self.config.min_freq_hz,
                        max_freq_hz=self.config.max_freq_hz)

    def _estimate(self, audio: npt.NDArray[np.float32]) -> tuple[float, float]:
        lag_s, peak = self._lag(audio)
        return self.itd_map.azimuth_from_itd(lag_s), peak
