"""
What every recognizer engine shares (the domain-independent part of DOCKS, Sec. III-C).

The N-best entry, the scored path, the audio check, and the base class that validates audio
before an engine decodes it.
"""

from dataclasses import dataclass
from typing import Self

from binaural_ssl.errors import AudioFormatError
import numpy as np
import numpy.typing as npt

ENGINE_SAMPLE_RATE_HZ = 16000


@dataclass(frozen=True)
class Hypothesis:
    """One entry of an N-best list: the words and the engine's log score (natural log)."""

    text: str
    score: float


@dataclass(frozen=True)
class PathScore:
    """
    The best of some word sequences for an utterance (``PocketSphinxEngine.best_path``).

    ``text`` is that sequence, ``score`` the acoustic score of its path (natural log, summed
    over its words, silences and fillers), ``frames`` the utterance's 10 ms frames.
    """

    text: str
    score: float
    frames: int

    @classmethod
    def of_decode(cls, frames: int, text: str, segments: list) -> Self | None:
        """Return the path of ``decode_segments``' output; None when it found no path."""
        if not text:
            return None
        return cls(text, float(sum(score for *_, score in segments)), frames)


def engine_pcm(audio: npt.NDArray) -> npt.NDArray[np.int16]:
    """
    Return an engine's input as int16 samples, or raise ``AudioFormatError`` on bad input.

    ``audio`` must be mono ``(n,)``, non-empty, float in [-1, 1] (finite) or int16.
    """
    audio = np.asarray(audio)
    if audio.ndim != 1:
        raise AudioFormatError(f'engine input must be mono (n,), got shape {audio.shape}')
    if audio.size == 0:
        raise AudioFormatError('engine input is empty')
    if audio.dtype != np.int16:
        if not np.issubdtype(audio.dtype, np.floating):
            raise AudioFormatError(f'engine input must be float or int16, got {audio.dtype}')
        if not np.all(np.isfinite(audio)):
            raise AudioFormatError('engine input holds NaN or infinite samples')
    return to_pcm16(audio)


def to_pcm16(audio: npt.NDArray) -> npt.NDArray[np.int16]:
    """Return mono float audio in [-1, 1] (or int16) as int16 samples."""
    audio = np.asarray(audio)
    if audio.dtype == np.int16:
        return audio
    return np.clip(np.round(audio * 32768.0), -32768, 32767).astype(np.int16)


class RecognizerEngine:
    """
    Base class of offline recognizers: validate audio, then ``_decode``.

    Subclasses set ``name`` and implement ``_decode(pcm int16 (n,)) -> list[Hypothesis]``;
    one that decodes in stages reports their seconds in ``last_stages_s`` (Whisper: encode,
    beam), which ``decode`` empties first.
    """

    name = 'base'
    sample_rate_hz = ENGINE_SAMPLE_RATE_HZ
    # Whether ``best_path`` scores word sequences (pocketsphinx's N-best margin needs it).
    scores_paths = False
    # Whether ``reading_score`` scores a given text (Whisper's N-best margin needs it).
    scores_readings = False
    # The engine's record of ``binaural_ssl.speech.calibration.CALIBRATION`` (its calibrated
    # decision mode and thresholds); None: not calibrated, every threshold must be given.
    calibration: str | None = None
    last_stages_s: dict[str, float] = {}

    @classmethod
    def general(cls, *, nbest: int) -> 'RecognizerEngine':
        """Return the engine as DOCKS's domain-independent recognizer with ``nbest`` kept."""
        raise NotImplementedError

    def decode(self, audio: npt.NDArray) -> list[Hypothesis]:
        """
        Return the N-best list (best first) for one utterance.

        ``audio`` is mono ``(n,)`` at ``sample_rate_hz``, float in [-1, 1] or int16.
        """
        self.last_stages_s = {}
        return self._decode(engine_pcm(audio))

    def best_path(self, audio: npt.NDArray, sentences: list[str]) -> PathScore | None:
        """Return the best of ``sentences`` for an utterance with its score; None: cannot."""
        return None

    def reading_score(self, audio: npt.NDArray, text: str) -> float | None:
        """Return how well ``text`` fits an utterance (log score per token); None: cannot."""
        return None

    def reading_word_scores(self, audio: npt.NDArray,
                            text: str) -> list[tuple[str, float]] | None:
        """
        Return ``(word, log score)`` per word of ``text`` forced on an utterance; None: cannot.

        The evidence for the words in which a domain sentence differs from the recognizer's
        own reading (``binaural_ssl.speech.rescore.span_margin``).
        """
        return None

    def _decode(self, pcm: npt.NDArray[np.int16]) -> list[Hypothesis]:
        raise NotImplementedError
