"""
Two-ear MVDR beamformer for one utterance: the fan's spatial coherence, learned in the pauses.

The fan sits inside the head and is stationary, so its 2 x 2 cross-spectral matrix per
frequency ``Phi_n(f)`` is estimated from the utterance's quietest STFT frames (the detector's
pre-roll and trailing silence). The talker's relative transfer function between the ears
``h(f)`` (direct sound and early reflections of the real head) is estimated from the same
utterance by covariance whitening: ``h = Phi_n v``, ``v`` the principal generalized
eigenvector of ``(Phi_x, Phi_n)`` (Markovich-Golan and Gannot 2015), normalised to the
reference ear. The MVDR weights ``w = Phi_n^-1 h / (h^H Phi_n^-1 h)`` (Capon 1969) pass the
talker as the reference ear hears it and minimise the fan's power. No head-related transfer
function is needed, so a lab's own head works unmeasured. Not part of the paper; measured in
``binaural-ssl benchmark asr --condition fan``.
"""

from dataclasses import dataclass

from binaural_ssl.audio import validate_sample_rate, validate_stereo
from binaural_ssl.errors import ParameterError
from binaural_ssl.ranges import check_ranges, Range
import numpy as np
import numpy.typing as npt
import scipy.linalg
import scipy.signal

# BeamConfig's bounds (``binaural_ssl.ranges``).
RANGES = {
    'noise_quantile': Range(0.05, 0.5, '', 'fraction of the quietest frames that is noise'),
    'loading': Range(0.0, 1.0, '', 'diagonal loading of the noise matrix, share of its mean '
                                   'power'),
}
MIN_NOISE_FRAMES = 8


@dataclass(frozen=True)
class BeamConfig:
    """
    MVDR settings.

    Parameters
    ----------
    noise_quantile
        Fraction of the utterance's quietest STFT frames whose cross-spectra are the noise.
    loading
        Diagonal loading of ``Phi_n`` as a share of its mean power per ear (robustness against
        a mis-estimated ``h``).

    """

    noise_quantile: float = 0.15
    loading: float = 0.01

    def __post_init__(self) -> None:
        """Validate the ranges."""
        check_ranges(self, RANGES)


def _nperseg(rate: int) -> int:
    return 512 if rate <= 24000 else 1024


def _stft(audio: npt.NDArray, rate: int) -> npt.NDArray[np.complex128]:
    """Return the STFT ``(2, bins, frames)`` of ``(n, 2)`` audio."""
    nperseg = _nperseg(rate)
    _, _, spec = scipy.signal.stft(audio.T.astype(np.float64), fs=rate, nperseg=nperseg,
                                   noverlap=nperseg * 3 // 4)
    return spec


def _istft(spec: npt.NDArray[np.complex128], rate: int, n: int) -> npt.NDArray[np.float32]:
    nperseg = _nperseg(rate)
    _, out = scipy.signal.istft(spec, fs=rate, nperseg=nperseg, noverlap=nperseg * 3 // 4)
    out = out[:n]
    return np.pad(out, (0, n - out.size)).astype(np.float32)


def mvdr_weights(audio: npt.NDArray, *, sample_rate_hz: int, reference: int,
                 config: BeamConfig | None = None) -> npt.NDArray[np.complex128] | None:
    """
    Return the MVDR weights ``(bins, 2)`` for ``(n, 2)`` audio, or None when too short.

    ``reference`` (0 left, 1 right) is the ear whose view of the talker is kept.
    """
    config = config if config is not None else BeamConfig()
    rate = validate_sample_rate(sample_rate_hz)
    if reference not in (0, 1):
        raise ParameterError(f'reference ear must be 0 (left) or 1 (right), got {reference}')
    audio = validate_stereo(audio)
    if audio.shape[0] < 4 * _nperseg(rate):
        return None
    spec = _stft(audio, rate)
    energy = np.sum(np.abs(spec) ** 2, axis=(0, 1))
    count = int(round(config.noise_quantile * energy.size))
    if count < MIN_NOISE_FRAMES:
        return None
    quiet = np.argsort(energy)[:count]
    # Cross-spectral matrices per bin, (bins, 2, 2).
    phi_x = np.einsum('ift,jft->fij', spec, spec.conj()) / spec.shape[2]
    noise = spec[:, :, quiet]
    phi_n = np.einsum('ift,jft->fij', noise, noise.conj()) / count
    load = config.loading * np.real(np.trace(phi_n, axis1=1, axis2=2)) / 2.0
    phi_n = phi_n + (load + 1e-12)[:, None, None] * np.eye(2)
    weights = np.empty((spec.shape[1], 2), dtype=np.complex128)
    for f in range(spec.shape[1]):
        # Principal generalized eigenvector of (Phi_x, Phi_n); eigh sorts ascending.
        _, vectors = scipy.linalg.eigh(phi_x[f], phi_n[f])
        h = phi_n[f] @ vectors[:, -1]
        if abs(h[reference]) < 1e-12:
            h = np.eye(2)[reference].astype(np.complex128)
        h = h / h[reference]
        inv_h = np.linalg.solve(phi_n[f], h)
        weights[f] = inv_h / np.real(h.conj() @ inv_h)
    return weights


def apply_weights(audio: npt.NDArray, weights: npt.NDArray[np.complex128], *,
                  sample_rate_hz: int) -> npt.NDArray[np.float32]:
    """Return ``(n,)`` float32: ``w(f)^H x(f, t)`` of ``(n, 2)`` audio, back in time."""
    rate = validate_sample_rate(sample_rate_hz)
    spec = _stft(np.asarray(audio), rate)
    out = np.einsum('fi,ift->ft', weights.conj(), spec)
    return _istft(out, rate, np.asarray(audio).shape[0])


def mvdr(audio: npt.NDArray, *, sample_rate_hz: int, reference: int,
         config: BeamConfig | None = None) -> npt.NDArray[np.float32]:
    """
    Return the beamformed utterance ``(n,)`` float32 (the reference ear when too short).

    ``audio`` is ``(n, 2)``; see the module docstring for the method.
    """
    audio = validate_stereo(audio)
    weights = mvdr_weights(audio, sample_rate_hz=sample_rate_hz, reference=reference,
                           config=config)
    if weights is None:
        return np.ascontiguousarray(audio[:, reference], dtype=np.float32)
    return apply_weights(audio, weights, sample_rate_hz=sample_rate_hz)
