"""
Per-band better-ear selection: each third-octave band from the ear with the higher SNR.

Head shadow makes the ear facing the talker the better one mostly at high frequencies; at
low frequencies the head is small against the wavelength and the ears hear the talker alike,
so the fan (or another noise) may decide which ear is better there. ``better_ear_bands``
splits both ears into STFT bins, groups them into third-octave bands, estimates each band's
SNR per ear over the utterance (the noise power spectrum from the utterance's quietest STFT
frames, its pre-roll and pauses: the detector's noise floor is one speech-band power per ear,
not a spectrum), takes every band from its better ear and resynthesizes mono. The choice is
made once per band and utterance, not per time-frequency tile, so that the spectrum Whisper
hears does not switch ears frame by frame. Not part of the paper; the ``bands`` policy of
``binaural_ssl.speech.channels``, measured in ``binaural-ssl benchmark asr --condition fan``.
"""

from binaural_ssl.audio import validate_sample_rate, validate_stereo
import numpy as np
import numpy.typing as npt
import scipy.signal

NOISE_QUANTILE = 0.15
"""Fraction of the utterance's quietest STFT frames taken as noise."""
MIN_NOISE_FRAMES = 8
LOWEST_BAND_HZ = 100.0
"""Bins below this frequency join the lowest third-octave band."""


def _nperseg(rate: int) -> int:
    return 512 if rate <= 24000 else 1024


def third_octave_bands(frequencies_hz: npt.ArrayLike) -> npt.NDArray[np.int64]:
    """
    Return the third-octave band index of each frequency ``(bins,)``, from 0 upwards.

    Bands are centred on ``1000 * 2 ** (k / 3)`` Hz (IEC 61260); band 0 holds
    ``LOWEST_BAND_HZ`` (100 Hz), and frequencies below it join band 0.
    """
    def index(f):
        return np.floor(3.0 * np.log2(f / 1000.0) + 0.5).astype(np.int64)

    f = np.maximum(np.asarray(frequencies_hz, dtype=np.float64), LOWEST_BAND_HZ)
    return index(f) - index(LOWEST_BAND_HZ)


def band_snr_db(audio: npt.NDArray, *, sample_rate_hz: int
                ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]] | None:
    """
    Return ``(snr_db (bands, 2), band of each STFT bin (bins,))`` of ``(n, 2)`` audio.

    A band's SNR per ear is its mean power over the utterance less the noise power (the
    mean over the quietest ``NOISE_QUANTILE`` frames, both ears' energy summed), over that
    noise power, clipped to -60..60 dB. ``None`` when the utterance has too few frames for a
    noise estimate (``MIN_NOISE_FRAMES``).
    """
    rate = validate_sample_rate(sample_rate_hz)
    audio = validate_stereo(audio)
    spec, freqs = _stft(audio, rate)
    return _band_snr(spec, freqs)


def _stft(audio: npt.NDArray[np.float32], rate: int
          ) -> tuple[npt.NDArray[np.complex128], npt.NDArray[np.float64]]:
    nperseg = _nperseg(rate)
    freqs, _, spec = scipy.signal.stft(audio.T.astype(np.float64), fs=rate, nperseg=nperseg,
                                       noverlap=nperseg * 3 // 4)
    return spec, freqs


def _band_snr(spec: npt.NDArray[np.complex128], freqs: npt.NDArray[np.float64]
              ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]] | None:
    power = spec.real ** 2 + spec.imag ** 2                # (2, bins, frames)
    energy = power.sum(axis=(0, 1))
    count = int(round(NOISE_QUANTILE * energy.size))
    if count < MIN_NOISE_FRAMES:
        return None
    quiet = np.argsort(energy, kind='stable')[:count]
    bands = third_octave_bands(freqs)
    n_bands = int(bands.max()) + 1
    total = np.zeros((2, n_bands))
    noise = np.zeros((2, n_bands))
    np.add.at(total.T, bands, power.mean(axis=2).T)
    np.add.at(noise.T, bands, power[:, :, quiet].mean(axis=2).T)
    speech = np.maximum(total - noise, 0.0)
    ratio = np.maximum(speech, 1e-30) / np.maximum(noise, 1e-30)
    return np.clip(10.0 * np.log10(ratio), -60.0, 60.0).T, bands


def better_ear_bands(audio: npt.NDArray, *, sample_rate_hz: int, fallback: int = 0
                     ) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.int64] | None]:
    """
    Return ``(mono (n,) float32, ear of each band (bands,))`` of ``(n, 2)`` audio.

    Each third-octave band comes from the ear with the higher ``band_snr_db`` (``fallback``
    on a tie, e.g. silence); too short an utterance for a noise estimate is ear ``fallback``
    whole, with ``None`` for the bands.
    """
    rate = validate_sample_rate(sample_rate_hz)
    audio = validate_stereo(audio)
    spec, freqs = _stft(audio, rate)
    estimate = _band_snr(spec, freqs)
    if estimate is None:
        return np.ascontiguousarray(audio[:, fallback], dtype=np.float32), None
    snr_db, bands = estimate
    other = 1 - fallback
    ears = np.where(snr_db[:, other] > snr_db[:, fallback], other, fallback)
    picked = spec[ears[bands], np.arange(bands.size), :]   # (bins, frames)
    nperseg = _nperseg(rate)
    _, out = scipy.signal.istft(picked, fs=rate, nperseg=nperseg, noverlap=nperseg * 3 // 4)
    n = audio.shape[0]
    out = out[:n]
    return np.pad(out, (0, n - out.size)).astype(np.float32), ears
