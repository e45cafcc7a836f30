"""
Steady ego-noise reduction of the selected ear before recognition (spectral subtraction).

The fan noise of a robot head is stationary, so its power spectrum is estimated from the
quietest STFT frames of the utterance (its padding and pauses) and subtracted with
over-subtraction ``over_subtraction`` and a spectral floor ``floor`` (Boll 1979 / Berouti
1979). This is not part of the paper's DOCKS; it is measured in ``binaural-ssl benchmark asr``.
"""

from dataclasses import dataclass

from binaural_ssl.audio import validate_sample_rate
from binaural_ssl.errors import AudioFormatError
from binaural_ssl.ranges import check_ranges, Range
import numpy as np
import numpy.typing as npt
import scipy.signal


# DenoiseConfig's bounds (``binaural_ssl.ranges``).
RANGES = {
    'over_subtraction': Range(1.0, 6.0, '', 'factor on the subtracted noise power'),
    'floor': Range(0.001, 1.0, '', 'smallest power gain kept per bin'),
    'noise_quantile': Range(0.02, 0.5, '', 'fraction of the quietest frames that is noise'),
    'noisy_share': Range(0.0, 1.0, '', 'share of the noisy input added back (observation '
                                       'adding)'),
}


@dataclass(frozen=True)
class DenoiseConfig:
    """
    Spectral subtraction settings.

    Parameters
    ----------
    over_subtraction
        Factor on the noise power that is subtracted (1..6).
    floor
        Smallest power gain kept per bin (0.001..1), against musical noise.
    noise_quantile
        Fraction of the quietest frames whose mean spectrum is the noise estimate.
    noisy_share
        Share of the noisy input in the output (0..1, observation adding): 0 = the enhanced
        signal alone, 1 = no enhancement.

    """

    over_subtraction: float = 3.0
    floor: float = 0.05
    noise_quantile: float = 0.1
    noisy_share: float = 0.0

    def __post_init__(self) -> None:
        """Validate the ranges."""
        check_ranges(self, RANGES)


def spectral_subtraction(mono: npt.NDArray, *, sample_rate_hz: int,
                         config: DenoiseConfig | None = None) -> npt.NDArray[np.float32]:
    """Return ``(n,)`` float32 with the stationary noise of ``mono (n,)`` reduced."""
    config = config if config is not None else DenoiseConfig()
    rate = validate_sample_rate(sample_rate_hz)
    mono = np.asarray(mono, dtype=np.float64)
    if mono.ndim != 1 or mono.size == 0:
        raise AudioFormatError(f'denoise input must be non-empty mono (n,), got {mono.shape}')
    nperseg = 512 if rate <= 24000 else 1024
    if mono.size < 2 * nperseg:
        return mono.astype(np.float32)
    noverlap = nperseg * 3 // 4
    _, _, spec = scipy.signal.stft(mono, fs=rate, nperseg=nperseg, noverlap=noverlap)
    power = spec.real ** 2 + spec.imag ** 2
    energy = power.sum(axis=0)
    count = max(5, int(round(config.noise_quantile * energy.size)))
    quiet = np.argsort(energy)[:count]
    noise = power[:, quiet].mean(axis=1, keepdims=True)
    gain = np.maximum(1.0 - config.over_subtraction * noise / np.maximum(power, 1e-20),
                      config.floor)
    _, out = scipy.signal.istft(spec * np.sqrt(gain), fs=rate, nperseg=nperseg,
                                noverlap=noverlap)
    out = out[:mono.size]
    if out.size < mono.size:
        out = np.pad(out, (0, mono.size - out.size))
    if config.noisy_share > 0.0:
        out = (1.0 - config.noisy_share) * out + config.noisy_share * mono
    return out.astype(np.float32)
