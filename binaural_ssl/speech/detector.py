"""
Utterance detection on the binaural stream under steady ego noise (fan, motors).

The stream is cut into 20 ms frames. For each frame and ear the power in ``n_bands``
log-spaced bands (200 Hz .. 5 kHz) is compared with a per-band noise floor that is tracked in
the log domain, quickly downward and slowly upward (a minimum-statistics-like tracker, frozen
during speech), so steady fan noise and its blade-pass harmonics become the floor. The frame's
speech score is the mean over the best ``score_fraction`` of the bands of the positive band SNR
in dB (taking the better ear per band): speech is sparse in frequency, so in strong fan noise
only its formant bands rise above the floor, and the mean over all bands would drown them.
An utterance starts after ``min_speech_s`` of frames above ``on_db`` and ends after
``end_silence_s`` below ``off_db``; it is padded by ``pre_roll_s`` / ``post_roll_s``.

A floor frozen during speech cannot follow a noise that grows while an utterance is open (a
head turning an ear toward a steady noise source, a fan speeding up), and would hold the
utterance open until ``max_utterance_s``. So the floor is also held, at every frame, at least at
the minimum of the last ``floor_window_s`` of power plus the noise's own spread between its
mean and that minimum (learned outside speech; minimum statistics, Martin 2001): speech leaves
dips in every band within a second or two, a grown noise does not.

``push`` accepts chunks of any size and gives the same utterances as one call on the whole
signal (the processing is frame-synchronous).
"""

from collections import deque
from dataclasses import dataclass, field
import math

from binaural_ssl.audio import validate_sample_rate, validate_stereo
from binaural_ssl.errors import ParameterError
from binaural_ssl.ranges import check_ranges, Range
from binaural_ssl.speech.channels import speech_band_sos
import numpy as np
import numpy.typing as npt
import scipy.signal

_EPS = 1e-12
_MIN_BINS = 6
_GAP_FRAMES = 5
_WARMUP_FRAMES = 5
# Band powers are smoothed over frames (first-order, this coefficient per frame) before the
# comparison with the floor: a 20 ms frame alone fluctuates by several dB in steady noise.
_SMOOTH = 0.5


def _mel(hz: float) -> float:
    return 2595.0 * math.log10(1.0 + hz / 700.0)


# DetectorConfig's bounds (``binaural_ssl.ranges``); off_db, min_speech_s and post_roll_s are
# also bounded by on_db, frame_s and end_silence_s.
RANGES = {
    'frame_s': Range(0.005, 0.05, 's', 'analysis frame and hop'),
    'n_bands': Range(1, 64, '', 'log-spaced bands of the speech score'),
    'score_fraction': Range(0.05, 1.0, '', 'share of the bands (those of highest SNR) '
                            'the speech score averages'),
    'on_db': Range(0.5, 30.0, 'dB', 'band SNR above which a frame is speech'),
    'off_db': Range(0.0, 30.0, 'dB', 'band SNR below which a frame is a pause'),
    'min_speech_s': Range(0.005, 2.0, 's', 'speech that opens an utterance'),
    'end_silence_s': Range(0.1, 5.0, 's', 'time without speech that closes an utterance'),
    'pre_roll_s': Range(0.0, 2.0, 's', 'padding kept before the first speech frame'),
    'post_roll_s': Range(0.0, 5.0, 's', 'padding kept after the last speech frame'),
    'max_utterance_s': Range(1.0, 120.0, 's', 'longest utterance'),
    'noise_down_tau_s': Range(0.01, 10.0, 's', 'noise floor time constant going down'),
    'noise_up_tau_s': Range(0.1, 100.0, 's', 'noise floor time constant going up'),
    'min_level_dbfs': Range(-140.0, 0.0, 'dB', 'frames quieter than this are never speech'),
    'floor_window_s': Range(0.0, 10.0, 's', 'the noise floor is held at least at the minimum '
                            'power of this much history (0 = off)'),
}
DEFAULT_SPREAD_DB = 3.0
"""The noise's mean minus its minimum over ``floor_window_s`` before the detector has measured
it: 2-4 dB for the smoothed bands of steady noise over 1-2 s."""


@dataclass(frozen=True)
class DetectorConfig:
    """
    Utterance detector configuration (times in seconds, levels in dB).

    Parameters
    ----------
    frame_s
        Analysis frame (and hop) length.
    n_bands
        Number of log-spaced bands between 200 Hz and min(5 kHz, 0.45 fs).
    score_fraction
        The speech score is the mean band SNR over this share of the bands, those of highest
        SNR (1.0: all bands).
    on_db, off_db
        Mean positive band SNR above which a frame is speech (``on_db``); frames between
        ``off_db`` and ``on_db`` keep an onset alive, frames below ``off_db`` are pauses.
    min_speech_s
        Speech needed to open an utterance (rejects clicks).
    end_silence_s
        Time without a speech frame that closes an utterance (shorter pauses stay inside).
    pre_roll_s, post_roll_s
        Padding kept before the first and after the last speech frame.
    max_utterance_s
        Longer speech is cut into utterances of at most this length.
    noise_down_tau_s, noise_up_tau_s
        Time constants of the noise floor tracker going down / up (outside speech).
    min_level_dbfs
        Frames whose speech-band power is below this level (dB re full-scale mean square)
        are never speech (digital silence, dither).
    floor_window_s
        The floor is held at least at the minimum power of this much history plus the noise's
        spread (see the module docstring), inside speech too; 0 turns it off. Longer than
        any stretch of speech without a dip in a band, shorter than the utterances it must
        end.

    """

    frame_s: float = 0.02
    n_bands: int = 12
    score_fraction: float = 0.5
    on_db: float = 3.5
    off_db: float = 2.0
    min_speech_s: float = 0.15
    end_silence_s: float = 0.5
    pre_roll_s: float = 0.3
    post_roll_s: float = 0.3
    max_utterance_s: float = 15.0
    noise_down_tau_s: float = 0.15
    noise_up_tau_s: float = 1.0
    min_level_dbfs: float = -75.0
    floor_window_s: float = 1.5

    def __post_init__(self) -> None:
        """Validate the ranges."""
        check_ranges(self, RANGES)
        RANGES['off_db'].check('off_db', self.off_db, high=self.on_db)
        RANGES['min_speech_s'].check('min_speech_s', self.min_speech_s, low=self.frame_s)
        RANGES['post_roll_s'].check('post_roll_s', self.post_roll_s, high=self.end_silence_s)


@dataclass
class Utterance:
    """
    One detected utterance.

    ``audio`` is ``(n, 2)`` float32 including the padding; ``start_s`` / ``end_s`` are the
    times of its first and one-past-last sample since the first sample pushed; ``noise_floor``
    is the per-ear speech-band noise power ``(2,)`` at its start (see
    ``binaural_ssl.speech.channels.speech_energy``).
    """

    start_s: float
    end_s: float
    audio: npt.NDArray[np.float32]
    noise_floor: npt.NDArray[np.float64] = field(default_factory=lambda: np.zeros(2))
    sample_rate_hz: int = 16000


class UtteranceDetector:
    """
    Streaming utterance detector (see the module docstring).

    Parameters
    ----------
    sample_rate_hz
        Rate of the pushed audio.
    config
        ``DetectorConfig``; keyword overrides of its fields are accepted too.

    """

    def __init__(self, *, sample_rate_hz: int, config: DetectorConfig | None = None,
                 **overrides) -> None:
        base = config if config is not None else DetectorConfig()
        if overrides:
            unknown = set(overrides) - set(DetectorConfig.__dataclass_fields__)
            if unknown:
                raise ParameterError(f'unknown detector parameter(s): {sorted(unknown)}')
            base = DetectorConfig(**{**base.__dict__, **overrides})
        self.config = base
        self.sample_rate_hz = validate_sample_rate(sample_rate_hz)
        cfg = self.config
        self.hop = max(1, int(round(cfg.frame_s * self.sample_rate_hz)))
        self.n_fft = 1 << (self.hop - 1).bit_length()
        self._window = np.hanning(self.hop).astype(np.float64)
        freqs = np.fft.rfftfreq(self.n_fft, 1.0 / self.sample_rate_hz)
        high = min(5000.0, 0.45 * self.sample_rate_hz)
        # Mel-spaced bands, each at least MIN_BINS wide (fewer bins fluctuate too much).
        mel = np.linspace(_mel(200.0), _mel(high), cfg.n_bands + 1)
        edges = 700.0 * (10.0 ** (mel / 2595.0) - 1.0)
        min_width = _MIN_BINS * self.sample_rate_hz / self.n_fft
        for k in range(1, edges.size):
            edges[k] = max(edges[k], edges[k - 1] + min_width)
        edges = edges[edges <= high + min_width]
        band_of_bin = np.searchsorted(edges, freqs, side='right') - 1
        valid = (band_of_bin >= 0) & (band_of_bin < cfg.n_bands)
        self._band_matrix = np.zeros((freqs.size, cfg.n_bands))
        self._band_matrix[np.nonzero(valid)[0], band_of_bin[valid]] = 1.0
        self._band_matrix = self._band_matrix[:, self._band_matrix.sum(axis=0) > 0]
        self._score_bands = max(1, int(round(cfg.score_fraction * self._band_matrix.shape[1])))
        self._sos = speech_band_sos(self.sample_rate_hz)
        frame_tau = lambda tau: 1.0 - math.exp(-cfg.frame_s / tau)  # noqa: E731
        self._a_down = frame_tau(cfg.noise_down_tau_s)
        self._a_up = frame_tau(cfg.noise_up_tau_s)
        self._a_up_speech = frame_tau(cfg.noise_up_tau_s * 20.0)
        self._frames_min = max(1, int(round(cfg.min_speech_s / cfg.frame_s)))
        self._frames_end = max(1, int(round(cfg.end_silence_s / cfg.frame_s)))
        self._frames_pre = int(round(cfg.pre_roll_s / cfg.frame_s))
        self._frames_post = int(round(cfg.post_roll_s / cfg.frame_s))
        self._frames_max = max(self._frames_min + 1, int(round(cfg.max_utterance_s / cfg.frame_s)))
        self._frames_window = int(round(cfg.floor_window_s / cfg.frame_s))
        self.reset()

    def reset(self) -> None:
        """Forget the stream (noise floor, buffered audio, time origin)."""
        self._pending = np.zeros((0, 2), dtype=np.float32)
        self._zi = np.zeros((self._sos.shape[0], 2, 2))
        self._smooth_bands: np.ndarray | None = None
        self._frames: deque = deque()  # (frame index, (hop, 2) float32)
        self._next_frame = 0
        self._band_floor_db: np.ndarray | None = None
        self._floor_db: np.ndarray | None = None
        self._in_speech = False
        self._candidate: int | None = None
        self._candidate_active = 0
        self._candidate_gap = 0
        self._start_frame = 0
        self._last_active = 0
        self._utterance_floor = np.zeros(2)
        self._recent: deque = deque(maxlen=max(1, self._frames_window))  # (band_db, level_db)
        self._spread = (DEFAULT_SPREAD_DB, DEFAULT_SPREAD_DB)

    @property
    def noise_floor(self) -> np.ndarray:
        """Return the current per-ear speech-band noise power ``(2,)``."""
        if self._floor_db is None:
            return np.zeros(2)
        return 10.0 ** (self._floor_db / 10.0)

    def push(self, chunk: npt.NDArray) -> list[Utterance]:
        """Feed ``(n, 2)`` audio (float or int16); return the utterances completed by it."""
        chunk = validate_stereo(chunk, name='chunk', allow_empty=True)
        data = np.concatenate([self._pending, chunk]) if self._pending.size else chunk
        n_frames = data.shape[0] // self.hop
        self._pending = data[n_frames * self.hop:].copy()
        out: list[Utterance] = []
        if n_frames == 0:
            return out
        frames = data[:n_frames * self.hop].reshape(n_frames, self.hop, 2)
        band_db, level_db = self._analyse(frames)
        for k in range(n_frames):
            utterance = self._step(frames[k], band_db[k], level_db[k])
            if utterance is not None:
                out.append(utterance)
        return out

    def flush(self) -> list[Utterance]:
        """End the stream: return the open utterance (if long enough), then reset."""
        out: list[Utterance] = []
        if self._in_speech:
            end = min(self._last_active + 1 + self._frames_post, self._next_frame)
            out.append(self._emit(end, tail=self._pending))
        self.reset()
        return out

    def _analyse(self, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        spectrum = np.fft.rfft(frames * self._window[None, :, None], n=self.n_fft, axis=1)
        power = (spectrum.real ** 2 + spectrum.imag ** 2) / (self.hop * self.n_fft)
        bands = np.einsum('nfc,fb->nbc', power, self._band_matrix)
        smooth = np.empty_like(bands)
        previous = self._smooth_bands
        for k in range(bands.shape[0]):
            previous = bands[k] if previous is None else previous + _SMOOTH * (bands[k] - previous)
            smooth[k] = previous
        self._smooth_bands = previous
        band_db = 10.0 * np.log10(smooth + _EPS)
        flat = frames.reshape(-1, 2).astype(np.float64)
        filtered, self._zi = scipy.signal.sosfilt(self._sos, flat, axis=0, zi=self._zi)
        level = np.mean(filtered.reshape(frames.shape) ** 2, axis=1)
        return band_db, 10.0 * np.log10(level + _EPS)

    def _track(self, floor: np.ndarray | None, value: np.ndarray, speech: bool,
               index: int) -> np.ndarray:
        if floor is None:
            return value.copy()
        # The floor is the running mean of the log power outside speech (symmetric, tau
        # noise_up_tau_s; a plain average over the first frames); it drops quickly when the
        # power falls 3 dB below it.
        up = self._a_up_speech if speech else max(self._a_up, 1.0 / (index + 1))
        rate = np.where(value < floor - 3.0, max(self._a_down, up), up)
        return floor + rate * (value - floor)

    def _hold_at_recent_minimum(self, band_db: np.ndarray, level_db: np.ndarray,
                                busy: bool) -> None:
        """Raise the floors to the recent minimum plus the noise's spread (minimum statistics)."""
        self._recent.append((band_db, level_db))
        if len(self._recent) < self._frames_window:
            return
        lows = (np.min([b for b, _ in self._recent], axis=0),
                np.min([v for _, v in self._recent], axis=0))
        floors = (self._band_floor_db, self._floor_db)
        if not busy:      # the noise alone: learn how far its minimum lies below its mean
            self._spread = tuple(spread + self._a_up * ((floor - low) - spread)
                                 for spread, floor, low in zip(self._spread, floors, lows))
        self._band_floor_db, self._floor_db = (
            np.maximum(floor, low + spread)
            for floor, low, spread in zip(floors, lows, self._spread))

    def _step(self, frame: np.ndarray, band_db: np.ndarray, level_db: np.ndarray):
        index = self._next_frame
        self._next_frame += 1
        self._frames.append((index, frame))
        if self._band_floor_db is None:
            self._band_floor_db = band_db.copy()
            self._floor_db = level_db.copy()
        snr = np.maximum(band_db - self._band_floor_db, 0.0).max(axis=1)
        score = float(np.mean(np.partition(snr, snr.size - self._score_bands)
                              [snr.size - self._score_bands:]))
        loud_enough = float(np.max(level_db)) > self.config.min_level_dbfs
        active = loud_enough and score > self.config.on_db and index >= _WARMUP_FRAMES
        pause = (not loud_enough) or score < self.config.off_db
        # The floor follows the noise outside speech and (20x slower) inside it.
        busy = self._in_speech or self._candidate is not None or active
        self._band_floor_db = self._track(self._band_floor_db, band_db, busy, index)
        self._floor_db = self._track(self._floor_db, level_db, busy, index)
        if self._frames_window:
            self._hold_at_recent_minimum(band_db, level_db, busy)
        utterance = None
        if not self._in_speech:
            if active:
                if self._candidate is None:
                    self._candidate = index
                    self._candidate_active = 0
                    self._candidate_floor = self.noise_floor
                self._candidate_active += 1
                self._candidate_gap = 0
                if self._candidate_active >= self._frames_min:
                    self._in_speech = True
                    self._start_frame = max(self._candidate - self._frames_pre,
                                            self._frames[0][0])
                    self._last_active = index
                    self._utterance_floor = self._candidate_floor
            elif self._candidate is not None:
                # Frames between off_db and on_db sustain a candidate onset; a gap of
                # _GAP_FRAMES pause frames cancels it.
                self._candidate_gap = self._candidate_gap + 1 if pause else 0
                if self._candidate_gap > _GAP_FRAMES:
                    self._candidate = None
            if not self._in_speech:
                keep = self._frames_pre + (index - self._candidate + 1
                                           if self._candidate is not None else 1)
                while len(self._frames) > keep:
                    self._frames.popleft()
        else:
            if active:
                self._last_active = index
            if index - self._last_active >= self._frames_end:
                utterance = self._emit(self._last_active + 1 + self._frames_post)
            elif index + 1 - self._start_frame >= self._frames_max:
                utterance = self._emit(index + 1)
        return utterance

    def _emit(self, end_frame: int, *, tail: np.ndarray | None = None) -> Utterance:
        parts = [f for i, f in self._frames if self._start_frame <= i < end_frame]
        if tail is not None and tail.size and end_frame >= self._next_frame:
            parts.append(tail)
        audio = np.concatenate(parts).astype(np.float32, copy=False)
        start_s = self._start_frame * self.hop / self.sample_rate_hz
        utterance = Utterance(start_s=start_s,
                              end_s=start_s + audio.shape[0] / self.sample_rate_hz,
                              audio=audio, noise_floor=np.asarray(self._utterance_floor),
                              sample_rate_hz=self.sample_rate_hz)
        while self._frames and self._frames[0][0] < end_frame - self._frames_pre:
            self._frames.popleft()
        self._in_speech = False
        self._candidate = None
        return utterance


def detect_utterances(audio: npt.NDArray, *, sample_rate_hz: int,
                      config: DetectorConfig | None = None) -> list[Utterance]:
    """Return the utterances of a whole ``(n, 2)`` signal (push + flush)."""
    detector = UtteranceDetector(sample_rate_hz=sample_rate_hz, config=config)
    return detector.push(audio) + detector.flush()
