"""
Sound pressure levels of digital signals: one documented reference for the whole simulator.

Reference: a digital RMS of 1.0 (full scale) is ``SPL_REFERENCE_DB`` = 100 dB SPL, so
60 dB SPL is an RMS of 0.01 (-40 dBFS) and 80 dB SPL an RMS of 0.1 (-20 dBFS). The paper's
levels (speech at ~60 or ~80 dB, iCub fan ego noise at ~60 dB, Sec. III-A/B) then fit in
16-bit audio with head room. Speech levels are *active* levels: the RMS over the frames that
hold speech (within 40 dB of the loudest 20 ms frame), so leading and trailing silence of a
TTS file does not change them.
"""

from binaural_ssl.errors import AudioFormatError, ParameterError
import numpy as np
import numpy.typing as npt

SPL_REFERENCE_DB = 100.0
"""dB SPL of a digital RMS of 1.0 (full scale)."""

ACTIVE_FRAME_S = 0.02
ACTIVE_RANGE_DB = 40.0


def _check_db(db: float, name: str = 'level') -> float:
    try:
        value = float(db)
    except (TypeError, ValueError):
        raise ParameterError(f'{name} must be a number of dB SPL, got {db!r}') from None
    if not -50.0 <= value <= 130.0:
        raise ParameterError(f'{name} must be between -50 and 130 dB SPL, got {db}')
    return value


def db_spl_to_rms(db: float) -> float:
    """Return the digital RMS of a level in dB SPL: ``10 ** ((db - 100) / 20)``."""
    return float(10.0 ** ((_check_db(db) - SPL_REFERENCE_DB) / 20.0))


def rms_to_db_spl(rms: float) -> float:
    """Return the level in dB SPL of a digital RMS (``-inf`` for 0)."""
    rms = float(rms)
    if not np.isfinite(rms) or rms < 0:
        raise ParameterError(f'rms must be finite and >= 0, got {rms}')
    return float(SPL_REFERENCE_DB + 20.0 * np.log10(rms)) if rms > 0 else float('-inf')


def rms(x: npt.ArrayLike) -> float:
    """Return the RMS over all samples (and channels) of a signal."""
    x = np.asarray(x, dtype=np.float64)
    return float(np.sqrt(np.mean(x ** 2))) if x.size else 0.0


def level_db_spl(x: npt.ArrayLike) -> float:
    """Return the level in dB SPL of a signal (RMS over all samples and channels)."""
    return rms_to_db_spl(rms(x))


def active_rms(x: npt.ArrayLike, *, sample_rate_hz: int) -> float:
    """
    Return the RMS over the active frames of a signal, ``(frames,)`` or ``(frames, channels)``.

    Frames of ``ACTIVE_FRAME_S`` whose energy is within ``ACTIVE_RANGE_DB`` of the loudest
    frame count as active (a simple form of ITU-T P.56's active speech level).
    """
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    frame = max(1, int(round(ACTIVE_FRAME_S * sample_rate_hz)))
    n = x.shape[0] // frame
    if n == 0:
        return rms(x)
    energy = np.mean(x[:n * frame].reshape(n, frame, x.shape[1]) ** 2, axis=(1, 2))
    peak = energy.max()
    if peak == 0:
        return 0.0
    active = energy >= peak * 10.0 ** (-ACTIVE_RANGE_DB / 10.0)
    return float(np.sqrt(np.mean(energy[active])))


def scale_to_db_spl(x: npt.ArrayLike, db: float, *, sample_rate_hz: int | None = None
                    ) -> npt.NDArray[np.float32]:
    """
    Scale a signal so that its level is ``db`` dB SPL.

    With ``sample_rate_hz`` the *active* level (``active_rms``) is matched, else the plain
    RMS over all samples. Raises ``AudioFormatError`` for silence or NaN.
    """
    target = db_spl_to_rms(db)
    x = np.asarray(x, dtype=np.float64)
    if not np.all(np.isfinite(x)):
        raise AudioFormatError('cannot scale a signal holding NaN or infinite samples')
    current = active_rms(x, sample_rate_hz=sample_rate_hz) if sample_rate_hz else rms(x)
    if current <= 0.0:
        raise AudioFormatError('cannot scale a silent signal (all zeros) to a level')
    return (x * (target / current)).astype(np.float32)
