"""
Channel policies: reduce a binaural utterance to the one channel the recognizer hears.

The paper (Sec. IV-A) compares the left channel (LCh), the right channel (RCh) and their
average (LRCh); away from the median plane the ear nearer to the talker has the higher SNR, so
averaging loses SNR. Policies:

- ``louder`` (default): the ear with more speech energy over the utterance, noise floor
  compensated (in-band energy minus the ear's noise floor);
- ``left`` / ``right``: that ear (LCh / RCh);
- ``mix``: the average of both ears (LRCh);
- ``ssl``: the ear on the side of a given azimuth (REP 103: azimuth > 0 = left); an azimuth
  within ``SSL_CENTRE_DEG`` of the median plane falls back to ``louder``;
- ``beam``: both ears through an MVDR beamformer that keeps the talker as the louder ear (or,
  given an azimuth, the ear on its side) hears it (``binaural_ssl.speech.beam``);
- ``bands``: each third-octave band from the ear with the higher estimated SNR in it, ties
  and too short utterances to the louder ear (or, given an azimuth, the ear on its side)
  (``binaural_ssl.speech.bands``).
"""

from binaural_ssl.audio import validate_sample_rate, validate_stereo
from binaural_ssl.errors import ParameterError
from binaural_ssl.speech import POLICIES
from binaural_ssl.speech.bands import better_ear_bands
from binaural_ssl.speech.beam import mvdr
import numpy as np
import numpy.typing as npt
import scipy.signal

SPEECH_BAND_HZ = (200.0, 4000.0)
SSL_CENTRE_DEG = 2.0
FRAME_S = 0.02


def speech_band_sos(sample_rate_hz: int) -> np.ndarray:
    """Return the 4th-order Butterworth band-pass (SOS) of the speech band 200-4000 Hz."""
    high = min(SPEECH_BAND_HZ[1], 0.45 * sample_rate_hz)
    return scipy.signal.butter(4, [SPEECH_BAND_HZ[0], high], btype='bandpass',
                               fs=sample_rate_hz, output='sos')


def frame_band_power(audio: npt.NDArray[np.float32], *,
                     sample_rate_hz: int) -> npt.NDArray[np.float64]:
    """
    Return the speech-band mean-square power of 20 ms frames.

    ``audio`` is ``(n, 2)``; the result is ``(n_frames, 2)`` (at least one frame).
    """
    filtered = scipy.signal.sosfilt(speech_band_sos(sample_rate_hz), audio, axis=0)
    hop = max(1, int(round(FRAME_S * sample_rate_hz)))
    n_frames = max(1, filtered.shape[0] // hop)
    usable = filtered[:n_frames * hop] if filtered.shape[0] >= hop else filtered
    frames = usable.reshape(n_frames, -1, 2)
    return np.mean(frames.astype(np.float64) ** 2, axis=1)


def _energy_and_floor(power: npt.NDArray[np.float64], noise_floor: npt.ArrayLike | None
                      ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Return ``(speech energy, noise floor)`` per ear from the 20 ms frame powers."""
    if noise_floor is None:
        floor = np.percentile(power, 10, axis=0)
    else:
        floor = np.asarray(noise_floor, dtype=np.float64).reshape(-1)
        if floor.shape != (2,) or not np.all(np.isfinite(floor)) or np.any(floor < 0):
            raise ParameterError(
                f'noise_floor must be two finite non-negative powers (left, right), got {floor}')
    return np.maximum(power.mean(axis=0) - floor, 0.0), floor


def speech_energy(audio: npt.NDArray[np.float32], *, sample_rate_hz: int,
                  noise_floor: npt.ArrayLike | None = None) -> npt.NDArray[np.float64]:
    """
    Return the per-ear speech energy ``(2,)``: mean band power minus the noise floor.

    ``noise_floor`` is the per-ear speech-band mean-square noise power ``(2,)`` (as
    ``UtteranceDetector`` reports it); ``None`` estimates it as the 10th percentile of the
    utterance's 20 ms frame powers (the utterance's pauses and padding hold noise only).
    """
    power = frame_band_power(audio, sample_rate_hz=sample_rate_hz)
    return _energy_and_floor(power, noise_floor)[0]


def speech_to_noise_db(audio: npt.NDArray[np.float32], *, sample_rate_hz: int,
                       noise_floor: npt.ArrayLike | None = None) -> float:
    """
    Return the utterance's estimated SNR in dB: speech energy over noise floor, better ear.

    ``speech_energy`` over the floor of the same ear (``noise_floor`` as there), clipped to
    -30..60 dB.
    """
    power = frame_band_power(audio, sample_rate_hz=sample_rate_hz)
    energy, floor = _energy_and_floor(power, noise_floor)
    ratio = energy / np.maximum(floor, 1e-20)
    return float(np.clip(10.0 * np.log10(max(float(ratio.max()), 1e-3)), -30.0, 60.0))


def select_channel(audio: npt.NDArray, policy: str = 'louder', *,
                   azimuth_deg: float | None = None, noise_floor: npt.ArrayLike | None = None,
                   sample_rate_hz: int = 16000) -> tuple[npt.NDArray[np.float32], str]:
    """
    Reduce ``(n, 2)`` binaural audio to mono ``(n,)`` float32 by a channel policy.

    Returns ``(mono, channel)`` with ``channel`` in {'left', 'right', 'mix', 'beam', 'bands'}.
    ``azimuth_deg`` (head-relative, REP 103) is required by ``policy='ssl'``; ``'beam'`` takes
    its reference ear from it when given, else from ``louder``, and ``'bands'`` its ear for
    ties and too short utterances likewise.
    """
    audio = validate_stereo(audio)
    sample_rate_hz = validate_sample_rate(sample_rate_hz)
    if policy not in POLICIES:
        raise ParameterError(
            f'channel policy must be one of {", ".join(POLICIES)}, got {policy!r}')
    beam, bands = policy == 'beam', policy == 'bands'
    if beam or bands:
        policy = 'louder' if azimuth_deg is None or not np.isfinite(azimuth_deg) else 'ssl'
    if policy == 'ssl':
        if azimuth_deg is None or not np.isfinite(azimuth_deg):
            raise ParameterError(f"channel policy 'ssl' needs a finite azimuth_deg, "
                                 f'got {azimuth_deg}')
        wrapped = (float(azimuth_deg) + 180.0) % 360.0 - 180.0
        if abs(wrapped) > SSL_CENTRE_DEG and abs(abs(wrapped) - 180.0) > SSL_CENTRE_DEG:
            policy = 'left' if wrapped > 0 else 'right'
        else:
            policy = 'louder'
    if policy == 'louder':
        energy = speech_energy(audio, sample_rate_hz=sample_rate_hz, noise_floor=noise_floor)
        policy = 'left' if energy[0] >= energy[1] else 'right'
    if bands:
        return better_ear_bands(audio, sample_rate_hz=sample_rate_hz,
                                fallback=0 if policy == 'left' else 1)[0], 'bands'
    if beam:
        return mvdr(audio, sample_rate_hz=sample_rate_hz,
                    reference=0 if policy == 'left' else 1), 'beam'
    if policy == 'left':
        return np.ascontiguousarray(audio[:, 0]), 'left'
    if policy == 'right':
        return np.ascontiguousarray(audio[:, 1]), 'right'
    return (0.5 * (audio[:, 0] + audio[:, 1])).astype(np.float32), 'mix'
