"""
One-shot rendering of a mono source at one head-relative azimuth (the paper's static trials).

``render_source`` resamples the source, sets its level, convolves it with the head's HRIR
(free field) or with a binaural room impulse response (``binaural_ssl.lab.sim.room``) and adds
the head's fan ego noise. Levels (``binaural_ssl.lab.sim.levels``): ``speech_db_spl`` is the
active level of the source at the centre of the head with the head absent (free field; in a
room the direct plus reverberant sound an omnidirectional microphone there would measure),
``ego_noise_db_spl`` the fan's level at the ears.
"""

from binaural_ssl.audio import resample, validate_sample_rate
from binaural_ssl.errors import AudioFormatError, ParameterError
from binaural_ssl.lab.sim.head import HeadModel, load_head, SPEED_OF_SOUND_M_S, validate_distance
from binaural_ssl.lab.sim.levels import scale_to_db_spl
from binaural_ssl.lab.sim.noise import fan_noise
from binaural_ssl.lab.sim.room import binaural_room_ir, RoomConfig
import numpy as np
import numpy.typing as npt
import scipy.signal


def validate_mono(mono: npt.ArrayLike, *, name: str = 'source') -> npt.NDArray[np.float64]:
    """Check a mono ``(frames,)`` (or ``(frames, 1)``) signal and return it as float64."""
    if not isinstance(mono, np.ndarray):
        raise AudioFormatError(f'{name} must be a numpy array, got {type(mono).__name__}')
    if mono.ndim == 2 and mono.shape[1] == 1:
        mono = mono[:, 0]
    if mono.ndim != 1:
        raise AudioFormatError(f'{name} must be mono, shape (frames,), got shape {mono.shape}')
    if mono.size == 0:
        raise AudioFormatError(f'{name} is empty (0 frames)')
    if mono.dtype == np.int16:
        mono = mono.astype(np.float64) / 32768.0
    elif not np.issubdtype(mono.dtype, np.floating):
        raise AudioFormatError(f'{name} must be int16 or float, got dtype {mono.dtype}')
    mono = np.asarray(mono, dtype=np.float64)
    if not np.all(np.isfinite(mono)):
        raise AudioFormatError(f'{name} holds NaN or infinite samples')
    if not np.any(mono):
        raise AudioFormatError(f'{name} is silent (all zeros)')
    return mono


def validate_speech_level(speech_db_spl: float) -> float:
    """Return the speech level, or raise ``ParameterError`` (20..100 dB SPL)."""
    value = float(speech_db_spl)
    if not 20.0 <= value <= 100.0:
        raise ParameterError(f'speech_db_spl must be between 20 and 100 dB SPL, '
                             f'got {speech_db_spl}')
    return value


def free_field_ir(head: HeadModel, *, azimuth_deg: float, distance_m: float,
                  sample_rate_hz: int) -> npt.NDArray[np.float32]:
    """
    Return the free-field binaural impulse response ``(taps, 2)``: the HRIR, delayed.

    The delay is the travel time ``distance_m / 343 m/s`` (whole samples).
    """
    hrir = head.hrir(azimuth_deg, sample_rate_hz=sample_rate_hz)
    delay = int(round(validate_distance(distance_m) / SPEED_OF_SOUND_M_S * sample_rate_hz))
    ir = np.zeros((delay + hrir.shape[0], 2), dtype=np.float32)
    ir[delay:] = hrir
    return ir


def render_source(mono: npt.ArrayLike, *, source_rate_hz: int, azimuth_deg: float,
                  sample_rate_hz: int = 16000, head: HeadModel | None = None,
                  room: RoomConfig | None = None, distance_m: float = 1.6,
                  speech_db_spl: float = 60.0, ego_noise_db_spl: float | None = None,
                  rng: np.random.Generator, head_yaw_deg: float = 0.0
                  ) -> npt.NDArray[np.float32]:
    """
    Render a mono source at a head-relative azimuth as the two ear signals.

    Parameters
    ----------
    mono : numpy.ndarray
        ``(frames,)`` source signal (float or int16), at ``source_rate_hz``.
    source_rate_hz : int
        Rate of ``mono``.
    azimuth_deg : float
        Head-relative REP 103 azimuth (deg, +90 = left ear).
    sample_rate_hz : int
        Output rate.
    head : HeadModel or None
        The head; None = the KEMAR.
    room : RoomConfig or None
        None renders in the free field (anechoic).
    distance_m : float
        Source distance (1.6 m as the paper's loudspeakers).
    speech_db_spl : float
        Active level of the source at the head position (see module docstring).
    ego_noise_db_spl : float or None
        Level of the fan ego noise at the ears; None = no ego noise.
    rng : numpy.random.Generator
        Randomness (room tail, noise).
    head_yaw_deg : float
        Where the head faces in the room: the source stands at world azimuth
        ``azimuth_deg + head_yaw_deg``, which places its reflections (no effect in the free
        field).

    Returns
    -------
    numpy.ndarray
        ``(frames, 2)`` float32; ``frames = len(resampled source) + len(ir) - 1``. Not
        clipped: check the peak before writing 16-bit audio.

    """
    mono = validate_mono(mono)
    source_rate = validate_sample_rate(source_rate_hz)
    rate = validate_sample_rate(sample_rate_hz)
    level = validate_speech_level(speech_db_spl)
    head = load_head('kemar') if head is None else head
    if not isinstance(head, HeadModel):
        raise ParameterError(f'head must be a HeadModel, got {type(head).__name__}')
    signal = resample(mono, from_rate_hz=source_rate, to_rate_hz=rate).astype(np.float64)
    signal = scale_to_db_spl(signal, level, sample_rate_hz=rate).astype(np.float64)
    if room is None:
        ir = free_field_ir(head, azimuth_deg=azimuth_deg, distance_m=distance_m,
                           sample_rate_hz=rate)
    else:
        ir = binaural_room_ir(head, azimuth_deg=azimuth_deg, distance_m=distance_m,
                              room=room, sample_rate_hz=rate, rng=rng,
                              head_yaw_deg=head_yaw_deg)
    out = scipy.signal.fftconvolve(signal[:, None], ir.astype(np.float64), axes=0)
    if ego_noise_db_spl is not None:
        out += fan_noise(out.shape[0], sample_rate_hz=rate, level_db_spl=ego_noise_db_spl,
                         rng=rng)
    return out.astype(np.float32)


def white_noise_burst(duration_s: float, *, sample_rate_hz: int,
                      rng: np.random.Generator) -> npt.NDArray[np.float32]:
    """
    Return a ``(frames,)`` float32 white-noise burst with 5 ms raised-cosine ramps.

    Its RMS is 0.1 (80 dB SPL); ``render_source`` sets the level it is played at anyway.
    """
    rate = validate_sample_rate(sample_rate_hz)
    duration = float(duration_s)
    if not 0.01 <= duration <= 600.0:
        raise ParameterError(f'duration_s must be between 0.01 and 600 s, got {duration_s}')
    n = int(round(duration * rate))
    burst = rng.standard_normal(n)
    ramp = min(int(0.005 * rate), n // 2)
    if ramp > 0:
        window = 0.5 - 0.5 * np.cos(np.pi * np.arange(ramp) / ramp)
        burst[:ramp] *= window
        burst[n - ramp:] *= window[::-1]
    return (0.1 * burst / np.sqrt(np.mean(burst ** 2))).astype(np.float32)
