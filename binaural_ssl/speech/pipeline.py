"""
The speech chain: utterance audio -> ear selection -> recognizer N-best -> DOCKS sentence.

``SpeechPipeline`` recognizes one detected utterance; ``recognize_file`` runs the utterance
detector over a stereo file and recognizes every utterance it finds.
"""

from dataclasses import dataclass, field
import math
from pathlib import Path
import time

from binaural_ssl.audio import read_stereo_wav, resample, validate_sample_rate, validate_stereo
from binaural_ssl.domain import load_domain
from binaural_ssl.errors import AudioFormatError, ParameterError
from binaural_ssl.speech.channels import POLICIES, select_channel
from binaural_ssl.speech.detector import DetectorConfig, UtteranceDetector
from binaural_ssl.speech.docks import DEFAULT_REJECT_THRESHOLD, DocksConfig, DocksMatcher
from binaural_ssl.speech.engine import (ENGINE_SAMPLE_RATE_HZ, Hypothesis, make_engine,
                                        PocketSphinxConfig, RecognizerEngine)
from binaural_ssl.speech.enhance import DenoiseConfig, spectral_subtraction
from binaural_ssl.speech.verify import DEFAULT_MIN_GAP, GrammarVerifier
import numpy as np
import numpy.typing as npt

# Peak level below which a whole file counts as digital silence (about -90 dBFS).
SILENCE_PEAK = 3e-5


@dataclass
class RecognitionResult:
    """
    The outcome for one utterance (``to_dict`` gives the /asr/result JSON object).

    ``sentence`` is the matched domain sentence or ``None`` when rejected; ``candidate`` is
    the closest sentence even when rejected; ``distance`` the phoneme Levenshtein distance;
    ``confidence`` 0..1; ``reason`` why it was rejected; ``gap`` the verification score gap
    (``binaural_ssl.speech.verify``, None when not computed); ``decode_s`` the processing time.
    """

    start_s: float
    end_s: float
    sentence: str | None
    channel: str
    hypotheses: list[Hypothesis] = field(default_factory=list)
    distance: int | None = None
    normalized_distance: float | None = None
    confidence: float = 0.0
    reason: str | None = None
    candidate: str | None = None
    gap: float | None = None
    decode_s: float = 0.0

    @property
    def accepted(self) -> bool:
        """Return True when a domain sentence was recognized."""
        return self.sentence is not None

    def to_dict(self) -> dict:
        """Return a JSON-ready dict (keys of INTERFACES.md plus extras)."""
        return {
            'start_s': round(float(self.start_s), 3),
            'end_s': round(float(self.end_s), 3),
            'sentence': self.sentence,
            'channel': self.channel,
            'hypotheses': [h.text for h in self.hypotheses],
            'scores': [round(h.score, 4) if np.isfinite(h.score) else None
                       for h in self.hypotheses],
            'distance': self.distance,
            'normalized_distance': (None if self.normalized_distance is None
                                    else round(self.normalized_distance, 4)),
            'confidence': round(float(self.confidence), 4),
            'accepted': self.accepted,
            'candidate': self.candidate,
            'verification_gap': (None if self.gap is None or not math.isfinite(self.gap)
                                 else round(self.gap, 3)),
            'reason': self.reason,
        }


class SpeechPipeline:
    """
    Recognize domain sentences in binaural utterances (ear selection + recognizer + DOCKS).

    Parameters
    ----------
    domain
        Domain sentences (``binaural_ssl.domain.load_domain``).
    sample_rate_hz
        Rate of the utterance audio given to ``recognize`` (resampled to 16 kHz inside).
    channel
        Channel policy (``binaural_ssl.speech.channels.POLICIES``).
    nbest
        Hypotheses used by DOCKS (the paper: 10).
    reject_threshold
        DOCKS rejection threshold (normalised phoneme distance).
    engine
        A ``RecognizerEngine``; default pocketsphinx with its general en-US language model.
    denoise
        Spectral subtraction of the steady ego noise on the chosen ear before decoding
        (``binaural_ssl.speech.enhance``); ``None`` or ``False`` switches it off.
    min_gap
        Utterance verification (``binaural_ssl.speech.verify``): reject when the per-frame
        score gap between the domain grammar and a free phone loop is below this; ``None``
        switches verification off (rejection then uses the phoneme distance only).

    """

    def __init__(self, domain: list[str], *, sample_rate_hz: int = 16000,
                 channel: str = 'louder', nbest: int = 10,
                 reject_threshold: float = DEFAULT_REJECT_THRESHOLD,
                 engine: RecognizerEngine | None = None,
                 denoise: DenoiseConfig | bool | None = True,
                 min_gap: float | None = DEFAULT_MIN_GAP) -> None:
        if channel not in POLICIES:
            raise ParameterError(
                f'channel policy must be one of {", ".join(POLICIES)}, got {channel!r}')
        self.sample_rate_hz = validate_sample_rate(sample_rate_hz)
        self.channel = channel
        self.matcher = DocksMatcher(domain, config=DocksConfig(
            reject_threshold=reject_threshold, nbest=nbest))
        self.engine = engine if engine is not None else make_engine(
            'pocketsphinx', config=PocketSphinxConfig(mode='lm', nbest=nbest))
        if denoise is True:
            denoise = DenoiseConfig()
        self.denoise: DenoiseConfig | None = denoise or None
        if min_gap is not None and not math.isfinite(min_gap):
            raise ParameterError(f'min_gap must be a finite number or None, got {min_gap}')
        self.min_gap = min_gap
        self.verifier = (GrammarVerifier(self.matcher.sentences) if min_gap is not None
                         else None)

    @property
    def domain(self) -> list[str]:
        """Return the (normalised) domain sentences."""
        return self.matcher.sentences

    def prepare(self, mono: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
        """Return the chosen ear ``(n,)`` as the engine hears it (16 kHz, denoised)."""
        mono = resample(mono, from_rate_hz=self.sample_rate_hz,
                        to_rate_hz=ENGINE_SAMPLE_RATE_HZ)
        if self.denoise is not None:
            mono = spectral_subtraction(mono, sample_rate_hz=ENGINE_SAMPLE_RATE_HZ,
                                        config=self.denoise)
        return mono

    def recognize(self, utterance_audio: npt.NDArray, *, start_s: float = 0.0,
                  end_s: float | None = None, azimuth_deg: float | None = None,
                  noise_floor: npt.ArrayLike | None = None) -> RecognitionResult:
        """
        Recognize one utterance ``(n, 2)`` at ``sample_rate_hz``.

        ``azimuth_deg`` (head-relative) is used by the ``ssl`` policy; ``noise_floor`` (per-ear
        speech-band noise power, from the detector) by ``louder``.
        """
        t0 = time.perf_counter()
        audio = validate_stereo(utterance_audio, name='utterance audio')
        if end_s is None:
            end_s = start_s + audio.shape[0] / self.sample_rate_hz
        mono, used = select_channel(audio, self.channel, azimuth_deg=azimuth_deg,
                                    noise_floor=noise_floor, sample_rate_hz=self.sample_rate_hz)
        mono = self.prepare(mono)
        hypotheses = self.engine.decode(mono)
        match = self.matcher.match([h.text for h in hypotheses])
        accepted, reason, gap = match.accepted, match.reason, None
        if accepted and self.verifier is not None:
            gap = self.verifier.verify(mono).gap
            if gap < self.min_gap:
                accepted = False
                reason = (f'out of domain: grammar score gap {gap:.1f} per frame < '
                          f'{self.min_gap:.1f}')
        return RecognitionResult(
            start_s=float(start_s), end_s=float(end_s),
            sentence=match.sentence if accepted else None, channel=used,
            hypotheses=hypotheses, distance=match.distance,
            normalized_distance=match.normalized_distance, confidence=match.confidence,
            reason=reason, candidate=match.sentence, gap=gap,
            decode_s=time.perf_counter() - t0)


def recognize_audio(audio: npt.NDArray, *, sample_rate_hz: int, pipeline: SpeechPipeline,
                    detector_config: DetectorConfig | None = None) -> list[RecognitionResult]:
    """Detect the utterances of a whole ``(n, 2)`` signal and recognize each."""
    audio = validate_stereo(audio)
    if float(np.max(np.abs(audio))) < SILENCE_PEAK:
        raise AudioFormatError('the audio holds only silence (peak below -90 dBFS)')
    if pipeline.sample_rate_hz != sample_rate_hz:
        raise ParameterError(f'pipeline expects {pipeline.sample_rate_hz} Hz audio, '
                             f'got {sample_rate_hz} Hz')
    detector = UtteranceDetector(sample_rate_hz=sample_rate_hz, config=detector_config)
    utterances = detector.push(audio) + detector.flush()
    return [pipeline.recognize(u.audio, start_s=u.start_s, end_s=u.end_s,
                               noise_floor=u.noise_floor) for u in utterances]


def recognize_file(path: str | Path, *, domain: list[str] | None = None,
                   channel: str = 'louder', nbest: int = 10,
                   reject_threshold: float = DEFAULT_REJECT_THRESHOLD,
                   min_gap: float | None = DEFAULT_MIN_GAP) -> list[RecognitionResult]:
    """
    Recognize every utterance of a 2-channel audio file (any common rate).

    ``domain`` defaults to the package domain. Raises ``AudioFormatError`` for a file that is
    not stereo or holds only digital silence; returns ``[]`` when no utterance is detected.
    """
    audio, rate = read_stereo_wav(path)
    if float(np.max(np.abs(audio))) < SILENCE_PEAK:
        raise AudioFormatError(f'{path}: the file holds only silence (peak below -90 dBFS)')
    if rate != ENGINE_SAMPLE_RATE_HZ:
        audio = resample(audio, from_rate_hz=rate, to_rate_hz=ENGINE_SAMPLE_RATE_HZ)
        rate = ENGINE_SAMPLE_RATE_HZ
    pipeline = SpeechPipeline(domain if domain is not None else load_domain(),
                              sample_rate_hz=rate, channel=channel, nbest=nbest,
                              reject_threshold=reject_threshold, min_gap=min_gap)
    return recognize_audio(audio, sample_rate_hz=rate, pipeline=pipeline)
