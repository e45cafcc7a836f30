"""
The base class and configuration shared by the classical SSL baselines.

A baseline sees one analysis window of ``(frames, 2)`` audio (left, right ear) at a time and
returns a head-relative azimuth in the frontal half-plane. ``localize`` cuts a whole signal
into the same windows as the biomimetic ``Localizer`` (length and hop in seconds).
"""

from dataclasses import dataclass

from binaural_ssl.audio import validate_sample_rate, validate_stereo
from binaural_ssl.errors import AudioFormatError, ParameterError
import numpy as np
import numpy.typing as npt

SPEED_OF_SOUND_M_S = 343.0
"""Speed of sound at about 20 degrees C, used by every free-field array model here."""


@dataclass(frozen=True)
class BaselineConfig:
    """
    Settings shared by the baselines (validated on construction).

    Attributes
    ----------
    sample_rate_hz : int
        Rate of the audio given to the baseline.
    window_s, hop_s : float
        Analysis window length and hop of ``localize`` (s).
    min_freq_hz, max_freq_hz : float
        Band used by the estimators; the default matches the biomimetic model's gammatone
        filterbank (200-4000 Hz), so every method sees the same part of the spectrum.
    nfft : int
        FFT length of the STFT frames of SRP-PHAT and NormMUSIC.
    activity_dbfs : float
        A window whose RMS is below this level (dB re full scale) is inactive: no azimuth.

    """

    sample_rate_hz: int = 16000
    window_s: float = 0.5
    hop_s: float = 0.25
    min_freq_hz: float = 200.0
    max_freq_hz: float = 4000.0
    nfft: int = 512
    activity_dbfs: float = -70.0

    def __post_init__(self) -> None:
        """Validate every field, naming the value and the bound."""
        validate_sample_rate(self.sample_rate_hz)
        if not 0.02 <= self.window_s <= 4.0:
            raise ParameterError(f'window_s must be between 0.02 and 4.0 s, got {self.window_s}')
        if not 0.0 < self.hop_s <= self.window_s:
            raise ParameterError(
                f'hop_s must be > 0 and <= window_s ({self.window_s} s), got {self.hop_s}')
        nyquist = self.sample_rate_hz / 2.0
        if not 0.0 <= self.min_freq_hz < self.max_freq_hz <= nyquist:
            raise ParameterError(
                f'the band must satisfy 0 <= min_freq_hz < max_freq_hz <= {nyquist:g} Hz '
                f'(Nyquist), got {self.min_freq_hz}-{self.max_freq_hz} Hz')
        if self.nfft < 32 or self.nfft & (self.nfft - 1):
            raise ParameterError(f'nfft must be a power of two >= 32, got {self.nfft}')
        if not -140.0 <= self.activity_dbfs <= 0.0:
            raise ParameterError(
                f'activity_dbfs must be between -140 and 0 dB, got {self.activity_dbfs}')

    @property
    def window_frames(self) -> int:
        """Return the window length in frames."""
        return int(round(self.window_s * self.sample_rate_hz))

    @property
    def hop_frames(self) -> int:
        """Return the hop in frames."""
        return max(1, int(round(self.hop_s * self.sample_rate_hz)))


@dataclass(frozen=True)
class BaselineEstimate:
    """
    One window's answer of a baseline.

    Attributes
    ----------
    t_end_s : float
        Time of the window's last sample (s from the start of the signal).
    azimuth_deg : float
        Head-relative azimuth in [-90, 90] (NaN when inactive).
    confidence : float
        Peak salience in 0..1 (0 when inactive).
    active : bool
        The window holds sound above ``activity_dbfs``.

    """

    t_end_s: float
    azimuth_deg: float
    confidence: float
    active: bool


class WindowBaseline:
    """
    Base class: validate a window, then call ``_estimate`` (as pyroomacoustics' ``DOA``).

    Subclasses implement ``_estimate(window (frames, 2) float32) -> (azimuth_deg,
    confidence)`` for a window that holds sound.
    """

    name = 'baseline'

    def __init__(self, *, head, config: BaselineConfig) -> None:
        self.config = config
        self.head = head
        self.sample_rate_hz = config.sample_rate_hz

    def estimate_window(self, window: npt.NDArray) -> BaselineEstimate:
        """
        Localize one window.

        Parameters
        ----------
        window : np.ndarray, shape (frames, 2)
            Left and right ear, float in [-1, 1] or int16; at least ``nfft`` frames.

        Returns
        -------
        BaselineEstimate
            ``t_end_s`` is the window's duration; inactive (NaN azimuth) for a window
            below the activity level.

        """
        audio = validate_stereo(window, name='window')
        if audio.shape[0] < self.config.nfft:
            raise AudioFormatError(
                f'window must hold at least nfft = {self.config.nfft} frames, '
                f'got {audio.shape[0]}')
        t_end_s = audio.shape[0] / self.sample_rate_hz
        rms = float(np.sqrt(np.mean(np.square(audio, dtype=np.float64))))
        if rms <= 0.0 or 20.0 * np.log10(rms) < self.config.activity_dbfs:
            return BaselineEstimate(t_end_s, float('nan'), 0.0, False)
        azimuth_deg, confidence = self._estimate(audio)
        return BaselineEstimate(t_end_s, float(np.clip(azimuth_deg, -90.0, 90.0)),
                                float(np.clip(confidence, 0.0, 1.0)), True)

    def localize(self, audio: npt.NDArray) -> list[BaselineEstimate]:
        """
        Cut ``audio`` into windows of ``window_s`` every ``hop_s`` and localize each.

        Parameters
        ----------
        audio : np.ndarray, shape (frames, 2)
            A whole signal at ``sample_rate_hz``.

        Returns
        -------
        list of BaselineEstimate
            One per complete window, ``t_end_s`` from the start of ``audio``.

        """
        audio = validate_stereo(audio)
        win, hop = self.config.window_frames, self.config.hop_frames
        out = []
        for start in range(0, audio.shape[0] - win + 1, hop):
            est = self.estimate_window(audio[start:start + win])
            out.append(BaselineEstimate((start + win) / self.sample_rate_hz, est.azimuth_deg,
                                        est.confidence, est.active))
        return out

    def _estimate(self, audio: npt.NDArray[np.float32]) -> tuple[float, float]:
        raise NotImplementedError
