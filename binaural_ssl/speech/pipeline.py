"""
The speech chain: utterance audio -> ear selection -> recognizer N-best -> DOCKS sentence.

``SpeechPipeline`` recognizes one detected utterance; ``iter_recognize_file`` runs the
utterance detector over a stereo file and recognizes every utterance it finds.

The domain-independent recognizer (``engine``) is Whisper tiny.en by default, or pocketsphinx
with its general language model. Two decision modes (``SpeechConfig.grammar_hypothesis``; each
engine has its calibrated default, ``binaural_ssl.speech.calibration``):

- ``True`` (pocketsphinx's default), the paper's Table I row "Go + Sp-HMM + FSG": the
  sentence of the grammar-constrained decode (which ``GrammarVerifier`` runs anyway for its
  score gap) joins the N-best as one more DOCKS hypothesis. Being a domain sentence it is at
  phoneme distance 0, so DOCKS returns it; the domain-independent N-best then serves as
  evidence for rejection: the phoneme distance of its closest hypothesis to that sentence (or
  of the phone loop's phones, when closer and ``phone_hypothesis`` is on) must not exceed
  ``reject_threshold``, the grammar's worst word must score at least ``min_gap`` (by
  default against the utterance's other words, ``gap_rule='relative'``) and the grammar's path
  must not fit the audio worse than the N-best's best reading outside the domain by more than
  ``min_margin`` allows (``nbest_margin``; both in ``binaural_ssl.speech.verify``).
- ``False`` (Whisper's default), pure DOCKS ("Go + SeLi"): the domain sentence closest in
  phoneme space to the domain-independent hypotheses, rejected above ``reject_threshold`` or
  (when verification is on) below ``min_gap`` (the worst word's gap per frame,
  ``gap_rule='per_frame'``) or, with an engine that scores a given text (Whisper), when the
  sentence fits the audio worse than the engine's first N-best reading outside the domain by
  more than ``min_margin`` allows (``reading_margin``). With ``phone_hypothesis`` (default)
  the phone loop's phones join the N-best as a second witness (``DocksMatcher.match``);
  without it this is the paper's DOCKS exactly.
"""

from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
import copy
from dataclasses import astuple, dataclass, field, replace
import itertools
import math
from pathlib import Path
import time
from typing import Self

from binaural_ssl.audio import (is_clipped, resample, stereo_blocks, validate_sample_rate,
                                validate_stereo)
from binaural_ssl.audio_stream import StreamingResampler
from binaural_ssl.domain import load_domain
from binaural_ssl.errors import AudioFormatError, DataFormatError, ParameterError
from binaural_ssl.ranges import Range
from binaural_ssl.speech.calibration import (CALIBRATED, Calibrated, calibrated, CALIBRATION,
                                             default_mode, GAP_RULE, span_confidence,
                                             Thresholds)
from binaural_ssl.speech.channels import POLICIES, select_channel, speech_to_noise_db
from binaural_ssl.speech.detector import DetectorConfig, UtteranceDetector
from binaural_ssl.speech.docks import DocksConfig, DocksMatcher, RANGES as DOCKS_RANGES
from binaural_ssl.speech.engines import (DEFAULT_ENGINE, ENGINE_SAMPLE_RATE_HZ, general_engine,
                                         Hypothesis, PathScore, RecognizerEngine)
from binaural_ssl.speech.engines.pocketsphinx import MAX_GRAMMAR_SENTENCES
from binaural_ssl.speech.enhance import DenoiseConfig, spectral_subtraction
from binaural_ssl.speech.rescore import rescore, Rescored, Span, span_margin
from binaural_ssl.speech.verify import GAP_RULES, GrammarVerifier, nbest_margin, worst_gap
import numpy as np
import numpy.typing as npt

# Peak level below which a whole file counts as digital silence (about -90 dBFS).
SILENCE_PEAK = 3e-5
RESCORE_SIZE = Range(1, 500, '', "sentences of DOCKS's shortlist scored by the recognizer")


@dataclass(frozen=True)
class SpeechConfig:
    """
    How ``SpeechPipeline`` decides; ``CALIBRATED`` = the engine's calibrated default.

    A setting left at ``CALIBRATED`` is looked up in ``binaural_ssl.speech.calibration``
    for the engine, the decision mode and the gap rule (``resolved``).

    Parameters
    ----------
    channel
        Channel policy (``binaural_ssl.speech.channels.POLICIES``).
    nbest
        Hypotheses used by DOCKS (the paper: 10).
    grammar_hypothesis
        Add the grammar decode's sentence to the DOCKS hypotheses ("Go + Sp-HMM + FSG" of
        the paper's Table I); ``False`` = pure DOCKS on the engine's N-best.
    phone_hypothesis
        Let DOCKS also match the phone loop's phones (``binaural_ssl.speech.verify``); the
        verification decode then always runs. ``False`` with ``grammar_hypothesis=False``
        is the paper's DOCKS.
    gap_rule
        How a word is scored (``binaural_ssl.speech.verify.GAP_RULES``): ``'relative'``
        (its gap minus the median gap of the other segments, x sqrt(frames)),
        ``'sqrt_frames'`` (gap x sqrt(frames)) or ``'per_frame'`` (the gap per frame).
    reject_threshold
        Largest accepted normalised phoneme distance (of the N-best to the chosen sentence).
    min_gap
        Utterance verification: reject when the worst word's score (grammar against a free
        phone loop, by ``gap_rule``) is below this; ``None`` switches the gap test off (with
        ``grammar_hypothesis=False`` the verification decode is then skipped).
    min_margin
        Reject when the chosen sentence fits the audio worse than the recognizer's best
        reading outside the domain by more than this allows. pocketsphinx: the grammar
        decode's path against the best general-LM reading (``nbest_margin`` of
        ``binaural_ssl.speech.verify``, one more small decode, run when the grammar decode
        runs); Whisper: the sentence's log probability per token against that of its first
        N-best reading outside the domain (``reading_margin``, two forced decodes, run only
        for a sentence nothing else rejects). ``None`` switches the test off.
    denoise
        Spectral subtraction of the steady ego noise on the chosen ear before decoding
        (``binaural_ssl.speech.enhance``); ``None`` switches it off.
    rescore_size
        Sentences of DOCKS's shortlist the recognizer scores itself when DOCKS alone does not
        accept an exact match (``binaural_ssl.speech.rescore``; engines that score readings:
        Whisper).
    rescore_min_margin
        Accept the rescored sentence when its score exceeds that of the recognizer's first
        reading outside the domain by at least this (nat per token); ``None`` switches the
        rescoring off.
    span_min_margin
        Act on a sentence that is not what the recognizer read (DOCKS's inexact match or the
        rescoring's choice) only when the words in which it differs from the recognizer's
        first reading outside the domain fit the audio at least this well against that
        reading's words (``binaural_ssl.speech.rescore.span_margin``, nat); below, the
        outcome is ``confirm`` (the sentence is offered, not published). ``None`` switches
        the test off.
    decode_grammar
        Run the grammar decode even when the decision does not use it (pure DOCKS without a
        gap test or pocketsphinx's margin only needs the phone loop): the benchmark's
        records, re-decided later in other modes, need it. Off, a large domain's grammar is
        never built.

    """

    channel: str = 'louder'
    nbest: int = 10
    grammar_hypothesis: bool | Calibrated = CALIBRATED
    phone_hypothesis: bool = True
    gap_rule: str | Calibrated = CALIBRATED
    reject_threshold: float | Calibrated = CALIBRATED
    min_gap: float | None | Calibrated = CALIBRATED
    min_margin: float | None | Calibrated = CALIBRATED
    denoise: DenoiseConfig | None = DenoiseConfig()
    rescore_size: int = 10
    rescore_min_margin: float | None | Calibrated = CALIBRATED
    span_min_margin: float | None | Calibrated = CALIBRATED
    decode_grammar: bool = False

    def __post_init__(self) -> None:
        """Validate every setting that is given; raise ParameterError naming it."""
        if self.channel not in POLICIES:
            raise ParameterError(
                f'channel policy must be one of {", ".join(POLICIES)}, got {self.channel!r}')
        DOCKS_RANGES['nbest'].check('nbest', self.nbest)
        if self.gap_rule is not CALIBRATED and self.gap_rule not in GAP_RULES:
            raise ParameterError(f"gap_rule must be one of {', '.join(GAP_RULES)} or "
                                 f'CALIBRATED, got {self.gap_rule!r}')
        if self.reject_threshold is not CALIBRATED:
            DOCKS_RANGES['reject_threshold'].check('reject_threshold', self.reject_threshold)
        RESCORE_SIZE.check('rescore_size', self.rescore_size)
        for name in ('min_gap', 'min_margin', 'rescore_min_margin', 'span_min_margin'):
            value = getattr(self, name)
            if value is not CALIBRATED and value is not None and not (
                    _is_number(value) and math.isfinite(value)):
                raise ParameterError(f'{name} must be a finite number, None or CALIBRATED, '
                                     f'got {value!r}')
        if self.denoise is not None and not isinstance(self.denoise, DenoiseConfig):
            raise ParameterError(f'denoise must be a DenoiseConfig or None, got {self.denoise!r}')

    def resolved(self, calibration: str | None) -> Self:
        """
        Return this configuration with every ``CALIBRATED`` setting looked up.

        ``calibration`` is the engine's (``RecognizerEngine.calibration``); the decision mode
        comes first, then its gap rule, then the thresholds of the three
        (``binaural_ssl.speech.calibration.calibrated``). Raises ``ParameterError`` when a
        setting left to the calibration has none.
        """
        mode = self.grammar_hypothesis
        if mode is CALIBRATED:
            mode = default_mode(calibration)
        rule = GAP_RULE[bool(mode)] if self.gap_rule is CALIBRATED else self.gap_rule
        table = calibrated(calibration, bool(mode), rule)
        left = [name for name in ('reject_threshold', 'min_gap', 'min_margin')
                if getattr(self, name) is CALIBRATED]
        if left and table is None:
            raise ParameterError(
                f'no calibrated {" and ".join(left)} for {calibration or "this engine"} with '
                f'grammar_hypothesis={bool(mode)} and gap_rule {rule!r}: give a value')
        record = CALIBRATION.get(calibration)
        rescore = ((record.rescore_min_margin if record is not None else None)
                   if self.rescore_min_margin is CALIBRATED else self.rescore_min_margin)
        span = ((record.span_min_margin if record is not None else None)
                if self.span_min_margin is CALIBRATED else self.span_min_margin)
        return replace(self, grammar_hypothesis=bool(mode), gap_rule=rule,
                       rescore_min_margin=rescore, span_min_margin=span,
                       **{name: getattr(table, name) for name in left})

    @property
    def thresholds(self) -> Thresholds:
        """Return the three rejection tests of a resolved configuration."""
        return Thresholds(self.reject_threshold, self.min_gap, self.min_margin)


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


@dataclass(frozen=True)
class Decision:
    """
    The sentence chosen for an utterance and whether it is accepted (``SpeechPipeline.decide``).

    ``candidate`` is the chosen domain sentence (also when rejected), ``distance`` and
    ``normalized_distance`` the general-LM N-best's phoneme distance to it (in the
    grammar-hypothesis mode with phones, that of the phone loop's phones when closer:
    ``DocksMatcher.distance_to``), ``docks_candidate`` the pure-DOCKS choice from the N-best
    alone, ``reason`` why it was rejected (or why it is only offered for confirmation);
    ``confirm``: accepted by every test but the span test (``SpeechConfig.span_min_margin``).
    """

    candidate: str | None
    accepted: bool
    distance: int | None
    normalized_distance: float | None
    confidence: float
    reason: str | None
    docks_candidate: str | None
    confirm: bool = False

    @property
    def status(self) -> str:
        """Return ``accepted``, ``confirm`` or ``rejected`` (``STATUSES``)."""
        return 'confirm' if self.confirm else 'accepted' if self.accepted else 'rejected'


STATUSES = ('accepted', 'confirm', 'rejected')
"""The outcomes of a recognition: acted on, offered for confirmation, or nothing said."""


@dataclass
class RecognitionResult:
    """
    The outcome for one utterance: the /asr/result JSON object (``to_dict``), field by key.

    ``sentence`` is the matched domain sentence or ``None`` when rejected; ``hypotheses`` the
    recognizer's N-best (JSON: their texts, and their ``scores``); ``distance`` the phoneme
    Levenshtein distance (``Decision``); ``confidence`` 0..1; ``candidate`` the closest
    sentence even when rejected; ``verification_gap`` the worst word's verification score
    under the pipeline's ``gap_rule`` (``binaural_ssl.speech.verify.worst_gap``, None when not
    computed); ``reason`` why it was rejected; ``grammar_sentence`` the sentence of the
    grammar-constrained decode (None when not run); ``phones`` the phone loop's phones (empty
    when not run); ``segment_gaps`` the ``(gap, frames)`` of each grammar segment
    (``binaural_ssl.speech.verify``); ``docks_candidate`` the pure-DOCKS choice;
    ``nbest_margin`` the chosen sentence's fit against ``nbest_alternative``, the
    recognizer's best reading outside the domain (pocketsphinx:
    ``binaural_ssl.speech.verify.nbest_margin`` of the grammar path; Whisper:
    ``SpeechPipeline.reading_margin``; None when not computed, +inf when no reading competes);
    ``snr_db`` the utterance's estimated SNR
    (``binaural_ssl.speech.channels.speech_to_noise_db``); ``rescored`` the forced rescoring of
    DOCKS's shortlist when it ran (``binaural_ssl.speech.rescore``) and ``docks_accepted``
    (JSON: inside ``rescored``) whether DOCKS had accepted before it; ``status`` one of
    ``STATUSES`` (``sentence`` is set only when ``accepted``; a ``confirm`` names its sentence
    in ``candidate``); ``span`` the evidence for the words in which the candidate differs
    from the recognizer's reading when it was weighed (``binaural_ssl.speech.rescore.Span``,
    ``SpeechConfig.span_min_margin``); ``decode_s`` the
    processing time; ``stages_s`` the seconds of each stage that ran (``front_end``, Whisper's
    ``encode`` and ``beam`` or another engine's ``decode``, ``phone_loop`` or
    ``verification``, ``margin``, ``docks``, ``rescore``).
    """

    start_s: float
    end_s: float
    sentence: str | None
    channel: str
    hypotheses: list[Hypothesis] = field(default_factory=list)
    distance: int | None = None
    normalized_distance: float | None = None
    confidence: float = 0.0
    candidate: str | None = None
    verification_gap: float | None = None
    reason: str | None = None
    grammar_sentence: str | None = None
    phones: tuple[str, ...] = ()
    segment_gaps: tuple[tuple[float, int], ...] = ()
    docks_candidate: str | None = None
    nbest_margin: float | None = None
    nbest_alternative: str | None = None
    snr_db: float | None = None
    rescored: Rescored | None = None
    docks_accepted: bool | None = None
    status: str = ''
    span: Span | None = None
    decode_s: float = 0.0
    stages_s: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        """Set a missing ``status`` from ``sentence``: ``accepted`` when set, else ``rejected``."""
        if not self.status:
            self.status = 'accepted' if self.sentence is not None else 'rejected'

    @property
    def accepted(self) -> bool:
        """Return True when a domain sentence was recognized."""
        return self.sentence is not None

    def to_dict(self) -> dict:
        """Return a JSON-ready dict (keys of docs/interfaces.md plus extras), rounded."""
        gap, margin = self.verification_gap, self.nbest_margin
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
            'status': self.status,
            'candidate': self.candidate,
            'verification_gap': None if gap is None or not math.isfinite(gap) else round(gap, 3),
            'reason': self.reason,
            'grammar_sentence': self.grammar_sentence,
            'phones': ' '.join(self.phones),
            'segment_gaps': [[round(g, 3), n] for g, n in self.segment_gaps],
            'docks_candidate': self.docks_candidate,
            'nbest_margin': (None if margin is None or math.isnan(margin)
                             else round(finite_or_flag(margin), 3)),
            'nbest_alternative': self.nbest_alternative,
            'snr_db': None if self.snr_db is None else round(self.snr_db, 1),
            'rescored': None if self.rescored is None else {
                'sentence': self.rescored.sentence, 'size': self.rescored.size,
                'margin': round(finite_or_flag(self.rescored.margin), 3),
                'runner_up': round(finite_or_flag(self.rescored.runner_up), 3),
                'docks_accepted': self.docks_accepted},
            'span': None if self.span is None else {
                'words': ' '.join(self.span.words), 'read': ' '.join(self.span.read),
                'margin': round(finite_or_flag(self.span.margin), 3)},
            'decode_s': round(float(self.decode_s), 4),
            'stages_s': {k: round(float(v), 4) for k, v in self.stages_s.items()},
        }


class Stages:
    """Seconds spent per stage of one recognition, in the order the stages ran."""

    def __init__(self) -> None:
        self.times: dict[str, float] = {}
        self._started = self._last = time.perf_counter()

    def lap(self, name: str, *, split: dict[str, float] | None = None) -> None:
        """Book the time since the last lap to ``name`` (or to the stages of ``split``)."""
        now = time.perf_counter()
        for stage, seconds in (split or {name: now - self._last}).items():
            self.times[stage] = self.times.get(stage, 0.0) + seconds
        self._last = now

    def total_s(self) -> float:
        """Return the seconds since the first stage started."""
        return time.perf_counter() - self._started


def finite_or_flag(value: float) -> float:
    """Return ``value``, or +-1e6 for an infinite one (JSON has no infinity)."""
    return value if math.isfinite(value) else math.copysign(1e6, value)


def grammar_path_fails(grammar_hypothesis: bool, grammar_complete: bool) -> bool:
    """
    Return True when utterance verification fails whatever the gap.

    In the grammar-hypothesis mode a grammar decode that is not a whole domain sentence
    (``grammar_complete`` False: the search ended in a partial path such as "where is the",
    gave nothing or did not run) means that no domain sentence fits the audio: out of domain.
    Pure DOCKS tests the gap only, as its own choice from the N-best may still be right.
    ``SpeechPipeline.decide`` and the benchmark's threshold sweeps apply this one rule.
    """
    return bool(grammar_hypothesis) and not grammar_complete


def channel_azimuth(channel: str, azimuth_deg: float | None) -> float | None:
    """
    Return the azimuth to hand ``SpeechPipeline.recognize`` for an utterance.

    With the ``ssl`` policy an utterance without an SSL estimate (``None``) gets azimuth 0,
    the median plane, where ``select_channel`` uses the louder ear; otherwise ``azimuth_deg``
    as given (``select_channel`` still refuses a non-finite one).
    """
    return 0.0 if channel == 'ssl' and azimuth_deg is None else azimuth_deg


@dataclass(frozen=True)
class DecodePlan:
    """
    Which decodes ``SpeechPipeline.recognize`` runs: decided once per pipeline (``of``).

    Parameters
    ----------
    verify_beside
        The verification decode (the free phone loop, and the grammar search with
        ``grammar``) runs beside the recognizer for every utterance: the grammar-hypothesis
        mode and the phone witness use its output whatever DOCKS says.
    verify_if_matched
        Otherwise it runs after the recognizer, only for an N-best that DOCKS accepts: the
        paper's DOCKS with a gap test (the decode is saved where the distance rejects).
    grammar
        The verification decode also searches the domain grammar: the grammar-hypothesis
        mode, a gap test, pocketsphinx's N-best margin and ``decode_grammar`` need it; else
        the phone loop runs alone and a large domain's grammar is never built.
    path_margin
        pocketsphinx's N-best margin: the grammar path against the best N-best reading outside
        the domain (one more small decode, after the verification).
    reading_margin
        Whisper's margin: the chosen sentence forced through the recognizer against its first
        reading outside the domain (two forced decodes, for a sentence nothing else rejects).
    rescore
        DOCKS's shortlist is forced through the recognizer when DOCKS accepts no exact match
        (``binaural_ssl.speech.rescore``).
    span
        A sentence accepted that is not what the recognizer read is weighed on the words that
        differ (``SpeechConfig.span_min_margin``: two forced decodes).

    """

    verify_beside: bool
    verify_if_matched: bool
    grammar: bool
    path_margin: bool
    reading_margin: bool
    rescore: bool
    span: bool = False

    @classmethod
    def of(cls, config: SpeechConfig, engine: RecognizerEngine) -> Self:
        """Return the plan of a resolved configuration with ``engine``."""
        beside = config.grammar_hypothesis or config.phone_hypothesis
        margin = config.min_margin is not None
        return cls(verify_beside=beside,
                   verify_if_matched=not beside and config.min_gap is not None,
                   grammar=(config.grammar_hypothesis or config.min_gap is not None
                            or config.decode_grammar or (margin and engine.scores_paths)),
                   path_margin=margin and engine.scores_paths,
                   reading_margin=margin and engine.scores_readings,
                   rescore=config.rescore_min_margin is not None and engine.scores_readings,
                   span=config.span_min_margin is not None and engine.scores_readings)

    @property
    def verifies(self) -> bool:
        """Return whether the verification decode ever runs (a ``GrammarVerifier`` is needed)."""
        return self.verify_beside or self.verify_if_matched


@dataclass
class Decodes:
    """
    What the decodes of one utterance gave: the evidence ``SpeechPipeline.decide`` weighs.

    Named as ``RecognitionResult``'s fields: ``hypotheses`` (and their ``texts``); the
    verification decode's ``grammar_sentence``, ``phones``, ``segment_gaps`` and
    ``verification_gap`` (with the grammar search), empty where it did not run; the N-best
    margin ``nbest_margin`` and the reading it weighs, ``nbest_alternative``; ``rescored``, the
    forced rescoring, when it ran, and ``docks_accepted``, whether DOCKS had accepted before.
    """

    hypotheses: list[Hypothesis]
    texts: list[str]
    grammar_sentence: str | None = None
    phones: tuple[str, ...] = ()
    segment_gaps: tuple[tuple[float, int], ...] = ()
    verification_gap: float | None = None
    nbest_margin: float | None = None
    nbest_alternative: str | None = None
    rescored: Rescored | None = None
    docks_accepted: bool | None = None
    span: Span | None = None


class SpeechPipeline:
    """
    Recognize domain sentences in binaural utterances (ear selection + recognizer + DOCKS).

    Parameters
    ----------
    domain
        Domain sentences (``binaural_ssl.domain.load_domain``).
    config
        How it decides (``SpeechConfig``; default: every setting calibrated for ``engine``);
        ``self.config`` is the resolved one.
    engine
        The domain-independent recognizer: a ``RecognizerEngine`` or a name of
        ``binaural_ssl.speech.engines.ENGINES`` (``general_engine``): ``'whisper'`` (Whisper
        tiny.en, ``DEFAULT_ENGINE``) or ``'pocketsphinx'`` (its general en-US language
        model).
    sample_rate_hz
        Rate of the utterance audio given to ``recognize`` (resampled to 16 kHz inside).

    """

    def __init__(self, domain: list[str], config: SpeechConfig | None = None, *,
                 engine: RecognizerEngine | str | None = None,
                 sample_rate_hz: int = 16000) -> None:
        self.sample_rate_hz = validate_sample_rate(sample_rate_hz)
        config = SpeechConfig() if config is None else config
        if not isinstance(config, SpeechConfig):
            raise ParameterError(f'config must be a SpeechConfig, got {config!r}')
        if engine is None or isinstance(engine, str):
            engine = general_engine(engine or DEFAULT_ENGINE, nbest=config.nbest)
        self.engine = engine
        self.config = config = config.resolved(engine.calibration)
        if config.min_margin is not None and not (engine.scores_paths
                                                  or engine.scores_readings):
            raise ParameterError(f'min_margin needs an engine that scores word sequences '
                                 f'(pocketsphinx, whisper); {engine.name} does not: give '
                                 f'None')
        self.plan = DecodePlan.of(config, engine)
        self.matcher = self._matcher(domain)
        self.verifier = GrammarVerifier(self.matcher.sentences) if self.plan.verifies else None
        self._worker: ThreadPoolExecutor | None = None

    def _matcher(self, domain: list[str]) -> DocksMatcher:
        """Return the DOCKS matcher of ``domain``; raise when this decision cannot take it."""
        matcher = DocksMatcher(domain, config=DocksConfig(
            reject_threshold=self.config.reject_threshold, nbest=self.config.nbest))
        if self.plan.grammar and len(matcher.sentences) > MAX_GRAMMAR_SENTENCES:
            raise ParameterError(
                f'this decision searches the domain grammar, which takes at most '
                f'{MAX_GRAMMAR_SENTENCES} sentences; the domain has '
                f'{len(matcher.sentences)}: use engine whisper (pure DOCKS) for it')
        return matcher

    def with_domain(self, domain: list[str]) -> Self:
        """
        Return this pipeline for another domain, sharing the engine and the phone loop.

        A dialogue manager's domain swap (``asr_bridge_node``): no model is loaded again; the
        domain is checked first (``DataFormatError``, ``ParameterError``) and this pipeline is
        left as it was.
        """
        matcher = self._matcher(domain)
        swapped = copy.copy(self)
        swapped.matcher = matcher
        if self.verifier is not None:
            swapped.verifier = self.verifier.with_domain(matcher.sentences)
        return swapped

    @property
    def domain(self) -> list[str]:
        """Return the (normalised) domain sentences."""
        return self.matcher.sentences

    def _verify(self, mono: npt.NDArray[np.float32]):
        """Return the verification decode of the prepared ear and its seconds."""
        started = time.perf_counter()
        verification = (self.verifier.verify(mono) if self.plan.grammar
                        else self.verifier.phones(mono))
        return verification, time.perf_counter() - started

    def _beside(self) -> ThreadPoolExecutor:
        """Return the one worker thread that runs the verification beside the recognizer."""
        if self._worker is None:
            self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix='phone-loop')
        return self._worker

    def prepare(self, mono: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
        """Return the chosen ear ``(n,)`` as the engine hears it (16 kHz, denoised)."""
        mono = resample(mono, from_rate_hz=self.sample_rate_hz,
                        to_rate_hz=ENGINE_SAMPLE_RATE_HZ)
        if self.config.denoise is not None:
            mono = spectral_subtraction(mono, sample_rate_hz=ENGINE_SAMPLE_RATE_HZ,
                                        config=self.config.denoise)
        return mono

    def recognize(self, utterance_audio: npt.NDArray, *, start_s: float = 0.0,
                  end_s: float | None = None, azimuth_deg: float | None = None,
                  noise_floor: npt.ArrayLike | None = None) -> RecognitionResult:
        """
        Recognize one utterance ``(n, 2)`` at ``sample_rate_hz``.

        ``azimuth_deg`` (head-relative) is used by the ``ssl`` policy; ``noise_floor`` (per-ear
        speech-band noise power, from the detector) by ``louder``. The decodes run as
        ``self.plan`` says.
        """
        stages = Stages()
        audio = validate_stereo(utterance_audio, name='utterance audio')
        if end_s is None:
            end_s = start_s + audio.shape[0] / self.sample_rate_hz
        mono, used = select_channel(audio, self.config.channel, azimuth_deg=azimuth_deg,
                                    noise_floor=noise_floor, sample_rate_hz=self.sample_rate_hz)
        snr_db = speech_to_noise_db(audio, sample_rate_hz=self.sample_rate_hz,
                                    noise_floor=noise_floor)
        mono = self.prepare(mono)
        stages.lap('front_end')
        decodes = self._decode(mono, stages)
        decision = self._weigh(mono, decodes, stages)
        return RecognitionResult(
            start_s=float(start_s), end_s=float(end_s),
            sentence=decision.candidate if decision.status == 'accepted' else None, channel=used,
            hypotheses=decodes.hypotheses, distance=decision.distance,
            normalized_distance=decision.normalized_distance, confidence=decision.confidence,
            candidate=decision.candidate, verification_gap=decodes.verification_gap,
            reason=decision.reason, grammar_sentence=decodes.grammar_sentence,
            phones=decodes.phones, segment_gaps=decodes.segment_gaps,
            docks_candidate=decision.docks_candidate, nbest_margin=decodes.nbest_margin,
            nbest_alternative=decodes.nbest_alternative, snr_db=snr_db,
            rescored=decodes.rescored, docks_accepted=decodes.docks_accepted,
            status=decision.status, span=decodes.span, decode_s=stages.total_s(),
            stages_s=dict(stages.times))

    def _decode(self, mono: npt.NDArray[np.float32], stages: Stages) -> Decodes:
        """Run the recognizer on the prepared ear and, as planned, the verification decode."""
        plan = self.plan
        # The phone loop (and grammar decode) needs only the audio: it runs beside the
        # recognizer (pocketsphinx holds the GIL, Whisper's CTranslate2 releases it), so the
        # two cost their longer one rather than their sum on a machine with a free core.
        pending = self._beside().submit(self._verify, mono) if plan.verify_beside else None
        hypotheses = self.engine.decode(mono)
        stages.lap('decode', split=self.engine.last_stages_s)
        decodes = Decodes(hypotheses, [h.text for h in hypotheses])
        # The paper's DOCKS verifies only a match the phoneme distance accepts (saves two
        # decodes); the other modes need the verification decode's output anyway.
        if pending is None and not (plan.verify_if_matched
                                    and self.matcher.match(decodes.texts).accepted):
            return decodes
        verification, seconds = pending.result() if pending else self._verify(mono)
        # Booked at its own duration (beside the decode it overlapped, if any).
        stages.lap('', split={'verification' if plan.grammar else 'phone_loop': seconds})
        decodes.grammar_sentence = verification.grammar_sentence
        decodes.phones, decodes.segment_gaps = verification.phones, verification.segment_gaps
        if plan.grammar:
            decodes.verification_gap = worst_gap(verification.segment_gaps, self.config.gap_rule)
        if plan.path_margin:
            path, decodes.nbest_margin = self.nbest_alternative(mono, decodes.texts,
                                                                verification.grammar_path)
            decodes.nbest_alternative = path.text if path is not None else None
            stages.lap('margin')
        return decodes

    def _decide(self, decodes: Decodes, stages: Stages) -> Decision:
        """Return ``decide``'s decision on an utterance's decodes (booked as ``docks``)."""
        decision = self.decide(decodes.texts, grammar_sentence=decodes.grammar_sentence,
                               gap=decodes.verification_gap, margin=decodes.nbest_margin,
                               phones=decodes.phones if self.config.phone_hypothesis else None)
        stages.lap('docks')
        return decision

    def _weigh(self, mono: npt.NDArray[np.float32], decodes: Decodes,
               stages: Stages) -> Decision:
        """Return the decision on the decodes, after Whisper's margin and the rescoring."""
        decision = self._decide(decodes, stages)
        if self.plan.reading_margin and decision.accepted:
            # Whisper's margin needs the sentence chosen: scored only when nothing else
            # rejects it (two forced decodes).
            decodes.nbest_alternative, decodes.nbest_margin = self.reading_margin(
                mono, decision.candidate, decodes.texts)
            stages.lap('margin')
            decision = self._decide(decodes, stages)
        if self.plan.rescore and not (decision.accepted and decision.normalized_distance == 0):
            # DOCKS accepted no exact match: the recognizer weighs DOCKS's shortlist itself.
            decodes.docks_accepted = decision.accepted
            decodes.rescored = rescore(self.engine, self.matcher, mono, decodes.texts,
                                       decodes.phones or None, size=self.config.rescore_size,
                                       outside=self.outside_reading(mono, decodes.texts))
            stages.lap('rescore')
            decision = self._rescored_decision(decision, decodes.rescored, decodes.texts)
        if self.plan.span and decision.accepted and decision.normalized_distance != 0:
            # Not what the recognizer read: act only on evidence for the words that differ.
            decodes.span = self.span_evidence(mono, decision.candidate, decodes.texts)
            stages.lap('span')
            confidence = span_confidence(self.engine.calibration, decodes.span.margin)
            if confidence is not None:
                decision = replace(decision, confidence=confidence)
            if decodes.span.margin < self.config.span_min_margin:
                decision = replace(decision, confirm=True, reason=(
                    f'confirm: the words {" ".join(decodes.span.words) or "-"!r} fit the '
                    f"audio worse than the recognizer's {' '.join(decodes.span.read) or '-'!r} "
                    f'(span margin {decodes.span.margin:.2f} < '
                    f'{self.config.span_min_margin:.2f})'))
        return decision

    def span_evidence(self, mono: npt.NDArray, sentence: str, hypotheses: list[str]) -> Span:
        """
        Return the evidence for the words in which ``sentence`` differs from what was read.

        ``span_margin`` of ``sentence`` forced on the prepared ear ``mono`` against the
        engine's first N-best reading outside the domain; an empty span (margin +inf) when
        every reading is a domain sentence.
        """
        alternative = next((h for h in hypotheses if not self.is_domain_sentence(h)), None)
        if alternative is None:
            return Span((), (), math.inf)
        return span_margin(self.engine.reading_word_scores(mono, sentence),
                           self.engine.reading_word_scores(mono, alternative))

    def _rescored_decision(self, decision: Decision, rescored: Rescored | None,
                           hypotheses: list[str]) -> Decision:
        """
        Return the decision after a rescoring: its sentence when its margin passes.

        A sentence DOCKS accepted stays accepted (and is kept) when the rescored one does not
        pass; a rejection keeps DOCKS's candidate and reason and adds the rescoring margin.
        """
        minimum = self.config.rescore_min_margin
        if rescored is None or rescored.margin < minimum:
            if decision.accepted or rescored is None:
                return decision
            return replace(decision, reason=(
                f'{decision.reason}; rescored, the best of the {rescored.size} closest '
                f"sentences fits the audio worse than the recognizer's own reading (margin "
                f'{rescored.margin:.2f} < {minimum:.2f})'))
        distance, norm = self.matcher.distance_to(hypotheses, rescored.sentence)
        return replace(decision, candidate=rescored.sentence, accepted=True, reason=None,
                       distance=distance, normalized_distance=norm)

    def nbest_alternative(self, mono: npt.NDArray, hypotheses: list[str],
                          grammar_path: PathScore | None) -> tuple[PathScore | None, float]:
        """
        Return the best N-best reading outside the domain and the grammar path's margin to it.

        ``mono`` is the prepared ear (``prepare``), ``hypotheses`` the engine's N-best texts,
        ``grammar_path`` the verification's (``binaural_ssl.speech.verify.nbest_margin``; the
        margin is +inf when no reading competes or there is no grammar path to weigh).
        """
        alternatives = [h for h in hypotheses if not self.is_domain_sentence(h)]
        if grammar_path is None or not alternatives:
            return None, math.inf
        path = self.engine.best_path(mono, alternatives)
        return path, nbest_margin(grammar_path, path)

    def reading_margin(self, mono: npt.NDArray, sentence: str,
                       hypotheses: list[str]) -> tuple[str | None, float]:
        """
        Return the engine's first N-best reading outside the domain and ``sentence``'s margin.

        For engines that score a given text (``scores_readings``: Whisper): the mean log
        probability per token of ``sentence`` forced on the prepared ear ``mono`` minus that
        of the reading (``reading_score``, nat per token). +inf when no reading lies outside
        the domain (nothing competes), -inf when ``sentence`` cannot be scored.
        """
        alternative, other = self.outside_reading(mono, hypotheses)
        if other is None:
            return None, math.inf
        own = self.engine.reading_score(mono, sentence)
        return alternative, (-math.inf if own is None else own - other)

    def outside_reading(self, mono: npt.NDArray,
                        hypotheses: list[str]) -> tuple[str | None, float | None]:
        """
        Return the engine's first N-best reading outside the domain and its ``reading_score``.

        ``(None, None)`` when every reading is a domain sentence or the engine cannot score it.
        """
        alternative = next((h for h in hypotheses if not self.is_domain_sentence(h)), None)
        other = (self.engine.reading_score(mono, alternative) if alternative is not None
                 else None)
        return (None, None) if other is None else (alternative, other)

    def is_domain_sentence(self, sentence: str | None) -> bool:
        """Return True when ``sentence`` is a whole domain sentence (normalised first)."""
        try:
            self.matcher.index(sentence or '')
        except DataFormatError:
            return False
        return True

    def decide(self, hypotheses: list[str], *, grammar_sentence: str | None = None,
               gap: float | None = None, phones: Sequence[str] | None = None,
               margin: float | None = None, grammar_hypothesis: bool | None = None,
               thresholds: Thresholds | None = None) -> Decision:
        """
        Return the decision for an N-best list of texts plus the grammar decode's outcome.

        ``grammar_hypothesis`` and ``thresholds`` (``None``: this pipeline's) let the
        benchmark sweep the decision over decodes it already has. With a gap test, the
        grammar-hypothesis mode also rejects when ``grammar_sentence`` is not a whole domain
        sentence (``grammar_path_fails``); a gap test with ``gap=None``
        (verification not run) passes. ``grammar_sentence=None`` means the decode did not run.
        ``phones`` (the phone loop's) join the N-best as DOCKS evidence (``DocksMatcher.match``)
        and, in the grammar-hypothesis mode, as the second witness of the distance test
        (``DocksMatcher.distance_to``).
        ``gap`` is the worst word's score under the pipeline's ``gap_rule``
        (``binaural_ssl.speech.verify.worst_gap``); ``margin`` the N-best margin
        (``nbest_alternative``), tested against ``min_margin`` (``margin=None``: passes).
        """
        combine = (self.config.grammar_hypothesis if grammar_hypothesis is None
                   else grammar_hypothesis)
        threshold, min_gap, min_margin = astuple(self.config.thresholds if thresholds is None
                                                 else thresholds)
        match = self.matcher.match(hypotheses, phones)
        candidate, distance, norm = match.sentence, match.distance, match.normalized_distance
        confidence = match.confidence
        complete = self.is_domain_sentence(grammar_sentence)
        if combine and complete:
            # The grammar sentence is a DOCKS hypothesis at distance 0; the N-best's distance
            # to it is the evidence for rejection.
            candidate = self.matcher.sentences[self.matcher.index(grammar_sentence)]
            distance, norm = self.matcher.distance_to(hypotheses, candidate, phones)
            agree = 1.0 if candidate == match.sentence else 0.5
            confidence = float(np.clip((1.0 - norm) * agree, 0.0, 1.0))
        if candidate is None:
            return Decision(None, False, None, None, 0.0, match.reason, None)
        reason = None
        if norm is None or norm > threshold:
            reason = (f'out of domain: normalised phoneme distance '
                      f'{1.0 if norm is None else norm:.2f} > threshold {threshold:.2f}')
        elif min_gap is not None and grammar_path_fails(combine, complete):
            reason = (f'out of domain: the grammar decode ended in a partial sentence '
                      f'{grammar_sentence or ""!r}')
        elif min_gap is not None and gap is not None and gap < min_gap:
            reason = (f'out of domain: grammar score gap {gap:.1f} < {min_gap:.1f} '
                      f'({self.config.gap_rule} rule, worst word against the phone loop)')
        elif min_margin is not None and margin is not None and margin < min_margin:
            reason = (f'out of domain: a reading of the recognizer outside the domain fits '
                      f'the audio better (N-best margin {margin:.2f} < {min_margin:.2f})')
        return Decision(candidate, reason is None, distance, norm, confidence, reason,
                        match.sentence)


def utterance_azimuth(audio: npt.NDArray, *, sample_rate_hz: int,
                      model) -> float | None:
    """
    Return the talker's head-relative azimuth over one utterance, by the SSL core.

    The median azimuth of the active windows of ``binaural_ssl.localization`` with ``model``
    (an ``SSLModel``); ``None`` when no window is active (the ``ssl`` policy then falls back
    to ``louder``).
    """
    from binaural_ssl.localization.localizer import localize_array

    estimates = localize_array(audio, sample_rate_hz=sample_rate_hz, model=model)
    azimuths = [e.azimuth_deg for e in estimates if e.active and math.isfinite(e.azimuth_deg)]
    return float(np.median(azimuths)) if azimuths else None


def recognize_stream(blocks: Iterable[npt.NDArray[np.float32]], *, sample_rate_hz: int,
                     pipeline: SpeechPipeline, detector_config: DetectorConfig | None = None,
                     azimuth_deg: float | None = None,
                     ssl_model_path: str | Path | None = None) -> Iterator[RecognitionResult]:
    """
    Yield the recognition of each utterance of a ``(n, 2)`` stream as soon as it ends.

    With the ``ssl`` channel policy the ear follows ``azimuth_deg`` (head-relative, REP 103)
    or, when it is ``None``, each utterance's own azimuth from the SSL core
    (``utterance_azimuth``); an utterance without an SSL estimate uses ``louder``.
    """
    if pipeline.sample_rate_hz != sample_rate_hz:
        raise ParameterError(f'pipeline expects {pipeline.sample_rate_hz} Hz audio, '
                             f'got {sample_rate_hz} Hz')
    if azimuth_deg is not None and not math.isfinite(azimuth_deg):
        raise ParameterError(f'azimuth_deg must be finite, got {azimuth_deg}')
    detector = UtteranceDetector(sample_rate_hz=sample_rate_hz, config=detector_config)
    ssl_model = None
    for block in itertools.chain(blocks, [None]):    # None: the end, flush the detector
        utterances = detector.flush() if block is None else detector.push(block)
        if utterances and ssl_model is None and pipeline.config.channel == 'ssl' \
                and azimuth_deg is None:
            from binaural_ssl.localization.model import load_model

            ssl_model = load_model(ssl_model_path)  # once for all utterances
        for u in utterances:
            azimuth = azimuth_deg
            if ssl_model is not None:
                azimuth = utterance_azimuth(u.audio, sample_rate_hz=sample_rate_hz,
                                            model=ssl_model)
            yield pipeline.recognize(u.audio, start_s=u.start_s, end_s=u.end_s,
                                     azimuth_deg=channel_azimuth(pipeline.config.channel,
                                                                 azimuth),
                                     noise_floor=u.noise_floor)


def iter_recognize_file(path: str | Path, *, domain: list[str] | None = None,
                        config: SpeechConfig | None = None, engine: str = DEFAULT_ENGINE,
                        azimuth_deg: float | None = None,
                        ssl_model_path: str | Path | None = None,
                        log: Callable[[str], None] | None = None,
                        pipeline: 'SpeechPipeline | None' = None
                        ) -> Iterator[RecognitionResult]:
    """
    Yield the recognition of every utterance of a 2-channel audio file (any common rate).

    The file streams in blocks (``binaural_ssl.audio.stereo_blocks``, resampled to 16 kHz as
    it goes): memory does not grow with its length. ``domain`` defaults to the package domain;
    ``azimuth_deg`` and ``ssl_model_path`` are ``recognize_stream``'s (``channel='ssl'``),
    ``config`` and ``engine`` ``SpeechPipeline``'s. Raises ``AudioFormatError`` for a file
    that is not stereo or, at its end, held only digital silence; yields nothing when no
    utterance is detected. ``log`` hears that the audio clipped. A 16 kHz ``pipeline`` built
    once serves many files (``domain``, ``config`` and ``engine`` are then its).
    """
    rate, blocks = stereo_blocks(path)
    if pipeline is None:
        pipeline = SpeechPipeline(domain if domain is not None else load_domain(), config,
                                  engine=engine, sample_rate_hz=ENGINE_SAMPLE_RATE_HZ)
    resampler = (None if rate == ENGINE_SAMPLE_RATE_HZ else
                 StreamingResampler(from_rate_hz=rate, to_rate_hz=ENGINE_SAMPLE_RATE_HZ))
    peak, clipped = 0.0, 0

    def resampled():
        nonlocal peak, clipped
        for block in blocks:
            peak = max(peak, float(np.max(np.abs(block))))
            clipped += is_clipped(block)
            yield block if resampler is None else resampler.process(block)
    yield from recognize_stream(resampled(), sample_rate_hz=ENGINE_SAMPLE_RATE_HZ,
                                pipeline=pipeline, azimuth_deg=azimuth_deg,
                                ssl_model_path=ssl_model_path)
    if clipped and log is not None:
        log(f'{path}: the audio clips (at full scale in {clipped} block(s)): recognition '
            'there may suffer')
    if peak < SILENCE_PEAK:
        raise AudioFormatError(f'{path}: the file holds only silence (peak below -90 dBFS)')
