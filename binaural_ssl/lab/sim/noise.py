"""
Ego noise: the cooling fan inside a robot head (the iCub's ~60 dB SPL, Sec. III-A).

The model is a broadband part (white noise low-passed to the fan's ~2 kHz roll-off and
high-passed at 60 Hz) plus the blade-pass tone and its harmonics, whose frequency wanders
slowly (about 0.5 %). The fan sits inside the head, so both ears hear it from about straight
ahead with no ITD: the ears share a common broadband component (coherence ``coherence``) and
the same tones with a small level and phase offset at the right ear.

Levels follow ``binaural_ssl.lab.sim.levels`` (RMS 1.0 = 100 dB SPL): ``level_db_spl`` is the
expected level averaged over both ears, set analytically, so that a long stream generated
block by block (``FanNoise``) keeps one level without per-block normalisation.
"""

from dataclasses import dataclass

from binaural_ssl.audio import validate_sample_rate
from binaural_ssl.errors import ParameterError
from binaural_ssl.lab.sim.levels import db_spl_to_rms
import numpy as np
import numpy.typing as npt
import scipy.signal


@dataclass(frozen=True)
class FanConfig:
    """
    Parameters of the fan model.

    Attributes
    ----------
    blade_pass_hz : float
        Blade-pass frequency (rotation rate times blade count; 4000 rpm x 7 blades = 467 Hz).
    n_harmonics : int
        Number of tones (the blade-pass frequency and its harmonics below Nyquist).
    tonal_fraction : float
        Share of the tones in the total power (0..0.9).
    coherence : float
        Correlation of the broadband noise between the ears (0..1).
    rolloff_hz : float
        Corner of the broadband noise's low-pass.

    """

    blade_pass_hz: float = 467.0
    n_harmonics: int = 6
    tonal_fraction: float = 0.3
    coherence: float = 0.6
    rolloff_hz: float = 2000.0

    def __post_init__(self) -> None:
        """Validate every field."""
        if not 20.0 <= self.blade_pass_hz <= 4000.0:
            raise ParameterError(
                f'blade_pass_hz must be between 20 and 4000 Hz, got {self.blade_pass_hz}')
        if not 0 <= self.n_harmonics <= 40:
            raise ParameterError(f'n_harmonics must be between 0 and 40, got {self.n_harmonics}')
        if not 0.0 <= self.tonal_fraction <= 0.9:
            raise ParameterError(
                f'tonal_fraction must be between 0 and 0.9, got {self.tonal_fraction}')
        if not 0.0 <= self.coherence <= 1.0:
            raise ParameterError(f'coherence must be between 0 and 1, got {self.coherence}')
        if not 100.0 <= self.rolloff_hz <= 20000.0:
            raise ParameterError(
                f'rolloff_hz must be between 100 and 20000 Hz, got {self.rolloff_hz}')


_RIGHT_TONE_GAIN = 0.9
_RIGHT_TONE_PHASE_RAD = 0.3
_WANDER = 0.005


class FanNoise:
    """
    A stateful fan-noise generator: consecutive ``generate`` calls form one continuous stream.

    Parameters
    ----------
    sample_rate_hz : int
        Output rate.
    level_db_spl : float
        Expected level averaged over both ears (0..110 dB SPL).
    rng : numpy.random.Generator
        Source of randomness (seeded by the caller for repeatable output).
    config : FanConfig
        The fan model.

    """

    def __init__(self, *, sample_rate_hz: int, level_db_spl: float = 60.0,
                 rng: np.random.Generator, config: FanConfig = FanConfig()) -> None:
        self.sample_rate_hz = validate_sample_rate(sample_rate_hz)
        if not isinstance(rng, np.random.Generator):
            raise ParameterError(f'rng must be a numpy Generator, got {type(rng).__name__}')
        level = float(level_db_spl)
        if not 0.0 <= level <= 110.0:
            raise ParameterError(f'ego noise level must be between 0 and 110 dB SPL, '
                                 f'got {level_db_spl}')
        self.level_db_spl = level
        self.config = config
        self._rng = rng
        nyquist = self.sample_rate_hz / 2.0
        rolloff = min(config.rolloff_hz, 0.45 * self.sample_rate_hz)
        low = scipy.signal.butter(2, rolloff, fs=self.sample_rate_hz, output='sos')
        high = scipy.signal.butter(1, 60.0, btype='highpass', fs=self.sample_rate_hz,
                                   output='sos')
        self._sos = np.concatenate([low, high])
        impulse = np.zeros(8 * self.sample_rate_hz // 10)
        impulse[0] = 1.0
        filter_power = float(np.sum(scipy.signal.sosfilt(self._sos, impulse) ** 2))
        sections = self._sos.shape[0]
        self._zi = np.zeros((sections, 3, 2))        # (sections, streams, 2) for axis=1
        harmonics = np.arange(1, config.n_harmonics + 1)
        self._harmonics = harmonics[harmonics * config.blade_pass_hz * (1 + 3 * _WANDER)
                                    < nyquist]
        # Tone amplitudes fall by 6 dB per harmonic.
        amplitudes = 1.0 / self._harmonics.astype(float)
        self._phases = rng.uniform(0.0, 2.0 * np.pi, self._harmonics.size)
        self._wander_sos = scipy.signal.butter(1, 0.5, fs=self.sample_rate_hz, output='sos')
        self._wander_zi = np.zeros(scipy.signal.sosfilt_zi(self._wander_sos).shape)
        # A one-pole low-pass at fc passes a variance of pi * fc / fs of unit white noise.
        self._wander_gain = _WANDER / np.sqrt(np.pi * 0.5 / self.sample_rate_hz)
        total = db_spl_to_rms(level) ** 2
        tonal = config.tonal_fraction if self._harmonics.size else 0.0
        tone_power = np.sum(amplitudes ** 2 / 2.0) * (1.0 + _RIGHT_TONE_GAIN ** 2) / 2.0
        self._tone_amplitudes = (amplitudes * np.sqrt(tonal * total / tone_power)
                                 if self._harmonics.size else amplitudes)
        self._noise_gain = float(np.sqrt((1.0 - tonal) * total / filter_power))

    def generate(self, n_frames: int) -> npt.NDArray[np.float32]:
        """Return the next ``(n_frames, 2)`` float32 block of the stream."""
        if int(n_frames) != n_frames or n_frames < 0:
            raise ParameterError(f'n_frames must be a whole number >= 0, got {n_frames}')
        n = int(n_frames)
        out = np.zeros((n, 2))
        if n == 0:
            return out.astype(np.float32)
        white = self._rng.standard_normal((3, n))
        shaped, self._zi = scipy.signal.sosfilt(self._sos, white, axis=1, zi=self._zi)
        rho = self.config.coherence
        common = np.sqrt(rho) * shaped[0]
        out[:, 0] = self._noise_gain * (common + np.sqrt(1.0 - rho) * shaped[1])
        out[:, 1] = self._noise_gain * (common + np.sqrt(1.0 - rho) * shaped[2])
        if self._harmonics.size:
            drift, self._wander_zi = scipy.signal.sosfilt(
                self._wander_sos, self._rng.standard_normal(n), zi=self._wander_zi)
            drift = np.clip(drift * self._wander_gain, -3 * _WANDER, 3 * _WANDER)
            inst_hz = self.config.blade_pass_hz * (1.0 + drift)
            base_phase = 2.0 * np.pi * np.cumsum(inst_hz) / self.sample_rate_hz
            for i, (k, amp) in enumerate(zip(self._harmonics, self._tone_amplitudes)):
                phase = self._phases[i] + k * base_phase
                out[:, 0] += amp * np.sin(phase)
                out[:, 1] += _RIGHT_TONE_GAIN * amp * np.sin(phase + _RIGHT_TONE_PHASE_RAD)
                self._phases[i] = float(np.mod(phase[-1], 2.0 * np.pi))
        return out.astype(np.float32)


def fan_noise(n_frames: int, *, sample_rate_hz: int, level_db_spl: float = 60.0,
              rng: np.random.Generator, config: FanConfig = FanConfig()
              ) -> npt.NDArray[np.float32]:
    """
    Return ``(n_frames, 2)`` float32 fan ego noise at ``level_db_spl`` (mean of both ears).

    Broadband noise plus blade-pass harmonics, partly correlated between the ears (see the
    module docstring).
    """
    return FanNoise(sample_rate_hz=sample_rate_hz, level_db_spl=level_db_spl, rng=rng,
                    config=config).generate(n_frames)


def speech_shaped_noise(n_frames: int, *, reference: npt.ArrayLike, sample_rate_hz: int,
                        rng: np.random.Generator) -> npt.NDArray[np.float32]:
    """
    Return ``(n_frames,)`` float32 steady noise with the long-term spectrum of ``reference``.

    White noise is shaped in one FFT by the square root of the reference's Welch power
    spectrum (random phase, so the noise is stationary and wraps around seamlessly); its RMS
    is 0.1 (80 dB SPL), as ``render.white_noise_burst``'s. ``reference`` is mono speech
    ``(frames,)`` at ``sample_rate_hz``, at least 1024 frames.
    """
    rate = validate_sample_rate(sample_rate_hz)
    reference = np.asarray(reference, dtype=np.float64)
    if reference.ndim != 1 or reference.size < 1024 or not np.any(reference):
        raise ParameterError(f'reference must be mono speech of at least 1024 frames, got '
                             f'shape {reference.shape}')
    if int(n_frames) != n_frames or n_frames < 2:
        raise ParameterError(f'n_frames must be a whole number >= 2, got {n_frames}')
    freqs, psd = scipy.signal.welch(reference, fs=rate, nperseg=1024)
    spectrum = np.fft.rfft(rng.standard_normal(int(n_frames)))
    gain = np.sqrt(np.interp(np.fft.rfftfreq(int(n_frames), 1.0 / rate), freqs, psd))
    shaped = np.fft.irfft(spectrum * gain, n=int(n_frames))
    return (0.1 * shaped / np.sqrt(np.mean(shaped ** 2))).astype(np.float32)
