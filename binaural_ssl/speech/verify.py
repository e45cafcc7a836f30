"""
Utterance verification for rejecting out-of-domain speech (an addition to the paper's DOCKS).

The utterance is decoded twice more: once constrained by the domain grammar (JSGF) and once
with pocketsphinx's unconstrained phone loop (``allphone``). For a domain sentence every word
of the grammar path fits the audio almost as well as the free phone loop does over the same
frames; out-of-domain speech forces at least one poor word (or a silence/filler segment over
speech). Each segment's gap, ``(grammar word acoustic score - phone loop acoustic score over
its frames) / frames`` in natural log units per 10 ms frame, is therefore high in domain and
low outside it; ``SpeechPipeline`` rejects an utterance whose worst segment scores below
``min_gap`` (calibrated in ``binaural-ssl benchmark asr``). A gap over the whole utterance
would dilute one wrong word ("what is in the fridge" decoded as "what is on the floor") and
accepts many more out-of-domain sentences (docs/results.md, 'Rejecting out-of-domain speech').

Rules score a segment (``worst_gap``): ``'per_frame'``, its gap, and ``'sqrt_frames'``,
its gap times the square root of its frames, i.e. its total deficit over ``n`` frames divided
by ``sqrt(n)``. Were the per-frame differences independent with one spread, the total's spread
would grow as ``sqrt(n)``: the score is the deficit in units of its own noise, so a short word
with a very low gap (little evidence) weighs less and a long word that fits badly throughout
more. On the full benchmark's train voices it gave the lower false-accept rate at the same
false-reject limit, also pooled over held-out train voices (each left out of the calibration
in turn; docs/results.md, 'Rejecting out-of-domain speech').

The rule ``'relative'`` (the grammar mode's default) measures each segment against the rest
of its own utterance: ``(gap - median gap of the other segments) * sqrt(frames)``. A voice that
the acoustic model fits poorly throughout (espeak's formant voices) lowers every word's gap
alike, so by the absolute rules a right sentence fails as out-of-domain speech does; relative to
its neighbours only the word that does not belong stands out. On the full benchmark it lowered
the false-accept rate on the train voices, pooled over held-out train voices and on the eval
voices, and the false-reject rate on the eval voices (docs/results.md, 'Rejecting
out-of-domain speech').

A further test weighs the grammar's whole path against the recognizer's own N-best
(``nbest_margin``): the general-LM hypotheses that are not domain sentences are decoded as a
grammar of their own (``PocketSphinxEngine.best_path``), and the margin is the grammar path's
acoustic score minus that best alternative's, over ``sqrt(frames)`` (the ``'sqrt_frames'``
scaling). A near miss such as "stop the music" (flite_rms, clean), forced onto "stop moving",
loses to its own N-best reading "stop to music", while for a domain sentence the N-best's
misreadings ("ticket to read cup") fit the audio no better than the grammar's path does. The
phone loop is no such competitor: it fits any speech better than words do. On the full
benchmark the margin lowers the false-accept rate on the train voices and on a held-out one
(docs/results.md, 'Rejecting out-of-domain speech').

The phone loop's phones are returned too: a domain-independent hypothesis in phoneme space
that DOCKS uses beside the N-best (``binaural_ssl.speech.docks``).
"""

import copy
from dataclasses import dataclass
import math
import threading

from binaural_ssl.errors import ParameterError
from binaural_ssl.model_files import pocketsphinx_model_dir
from binaural_ssl.speech.calibration import FAILED
from binaural_ssl.speech.engines import PathScore, to_pcm16
from binaural_ssl.speech.engines.pocketsphinx import (decode_segments, PocketSphinxConfig,
                                                      PocketSphinxEngine)
from binaural_ssl.speech.phonemes import PHONE_TO_CHAR
import numpy as np
import numpy.typing as npt

# Segment scores of ``worst_gap`` (module docstring).
GAP_RULES = ('per_frame', 'sqrt_frames', 'relative')
# Segments shorter than this many 10 ms frames are too short to score on their own.
MIN_WORD_FRAMES = 5


@dataclass(frozen=True)
class Verification:
    """
    The grammar decode's sentence, its worst-segment gap and the phone loop's phones.

    ``gap`` is the worst segment's gap in nat per frame (the ``'per_frame'`` rule of
    ``worst_gap``; -inf when nothing could be scored); ``segment_gaps`` the ``(gap, frames)``
    of each segment, from which ``worst_gap`` scores any rule; ``phones`` are ARPAbet phones
    without silences and fillers; ``grammar_path`` the grammar decode's whole path
    (``nbest_margin``; None when the grammar found no path).
    """

    grammar_sentence: str
    gap: float
    phones: tuple[str, ...] = ()
    segment_gaps: tuple[tuple[float, int], ...] = ()
    grammar_path: PathScore | None = None


class GrammarVerifier:
    """
    Score how well the domain grammar explains an utterance relative to a free phone loop.

    Parameters
    ----------
    domain
        Domain sentences (a grammar of them is built unless ``jsgf_path`` is given).
    jsgf_path
        A JSGF grammar of the domain, e.g. ``config/domain.jsgf``.

    """

    def __init__(self, domain: list[str], *, jsgf_path: str | None = None) -> None:
        import pocketsphinx

        model = pocketsphinx_model_dir()
        phone_lm = model / 'en-us/en-us-phone.lm.bin'
        self._domain, self._jsgf_path = domain, jsgf_path
        self._grammar: PocketSphinxEngine | None = None    # built when first needed
        self._phones = pocketsphinx.Decoder(hmm=str(model / 'en-us/en-us'),
                                            allphone=str(phone_lm), lm=None,
                                            loglevel='FATAL', samprate=16000.0,
                                            maxhmmpf=3000)
        self._lock = threading.Lock()

    def with_domain(self, domain: list[str]) -> 'GrammarVerifier':
        """Return a verifier of another domain sharing this one's phone loop (and its lock)."""
        swapped = copy.copy(self)
        swapped._domain, swapped._jsgf_path, swapped._grammar = domain, None, None
        return swapped

    def _grammar_decoder(self):
        if self._grammar is None:
            self._grammar = PocketSphinxEngine(
                PocketSphinxConfig(mode='jsgf', nbest=1, jsgf_path=self._jsgf_path),
                domain=self._domain)
        return self._grammar._decoder

    def verify(self, mono: npt.NDArray) -> Verification:
        """Return the verification of a 16 kHz mono ``(n,)`` utterance (float or int16)."""
        pcm = to_pcm16(mono)
        with self._lock:
            frames, sentence, words = decode_segments(self._grammar_decoder(), pcm)
            _, _, phone_segments = decode_segments(self._phones, pcm)
        phones = tuple(p for p, _, _, _ in phone_segments if p in PHONE_TO_CHAR)
        gaps = segment_gaps(words, phone_segments, frames)
        return Verification(sentence, worst_gap(gaps, 'per_frame'), phones, gaps,
                            PathScore.of_decode(frames, sentence, words))

    def phones(self, mono: npt.NDArray) -> Verification:
        """
        Return the phone loop's phones alone (no grammar decode: its fields are empty).

        For a decision that uses the phones as a DOCKS witness and nothing of the grammar
        (pure DOCKS without a gap or pocketsphinx margin test): the grammar of a large domain
        is then never built or searched.
        """
        with self._lock:
            _, _, phone_segments = decode_segments(self._phones, to_pcm16(mono))
        phones = tuple(p for p, _, _, _ in phone_segments if p in PHONE_TO_CHAR)
        return Verification(None, -math.inf, phones, (), None)


def nbest_margin(grammar_path: PathScore | None, alternative: PathScore | None) -> float:
    """
    Return the grammar path's acoustic score minus the best N-best alternative's, per sqrt frame.

    In nat per sqrt(10 ms frame) (module docstring); +inf without an alternative (no N-best
    reading outside the domain: nothing competes), -inf without a grammar path.
    """
    if alternative is None or not math.isfinite(alternative.score):
        return math.inf
    if grammar_path is None or not math.isfinite(grammar_path.score):
        return -math.inf
    return (grammar_path.score - alternative.score) / math.sqrt(max(grammar_path.frames, 1))


def scored_gap(segment_gaps, rule) -> float:
    """
    Return the worst-word score of stored ``(gap, frames)`` segments, ``FAILED`` if not finite.

    ``rule`` is a name of ``GAP_RULES`` (``worst_gap``) or a function of the segments (the
    rules ``binaural_ssl.lab.benchmarks.rejection_rules`` compares); ``FAILED`` (nothing
    scored) is what ``binaural_ssl.speech.calibration.calibrate`` expects.
    """
    segments = segment_gaps or ()
    score = rule(segments) if callable(rule) else worst_gap(segments, rule)
    return score if math.isfinite(score) else FAILED


def worst_gap(segment_gaps, rule: str) -> float:
    """
    Return the lowest segment score of ``(gap, frames)`` pairs under ``rule`` (``GAP_RULES``).

    ``'per_frame'``: the gap (nat per frame); ``'sqrt_frames'``: gap * sqrt(frames), the
    segment's total deficit over its noise spread; ``'relative'``: the same of the gap minus
    the median gap of the other segments (``worst_relative_gap``; module docstring). -inf
    without segments.
    """
    if rule not in GAP_RULES:
        raise ParameterError(f'gap rule must be one of {", ".join(GAP_RULES)}, got {rule!r}')
    if rule == 'relative':
        return worst_relative_gap(segment_gaps)
    return worst_scaled_gap(segment_gaps, 0.0 if rule == 'per_frame' else 0.5)


def worst_scaled_gap(segment_gaps, power: float) -> float:
    """Return the lowest ``gap * frames ** power`` of ``(gap, frames)`` pairs (-inf if none)."""
    return min((float(g) * float(n) ** power for g, n in segment_gaps), default=-math.inf)


def worst_relative_gap(segment_gaps) -> float:
    """
    Return the lowest ``(gap - median gap of the other segments) * sqrt(frames)`` of the pairs.

    A segment without others is measured against 0 (the phone loop). -inf without segments or
    when a gap is not finite (a segment's score underflowed: nothing to compare).
    """
    gaps = np.array([float(g) for g, _ in segment_gaps], dtype=np.float64)
    if gaps.size == 0 or not np.all(np.isfinite(gaps)):
        return -math.inf
    frames = np.array([float(n) for _, n in segment_gaps], dtype=np.float64)
    others = [np.delete(gaps, k) for k in range(gaps.size)]
    baseline = np.array([float(np.median(o)) if o.size else 0.0 for o in others])
    return float(np.min((gaps - baseline) * np.sqrt(frames)))


def segment_gaps(words: list, phone_segments: list,
                 frames: int) -> tuple[tuple[float, int], ...]:
    """
    Return ``(gap, frames)`` of every grammar segment; empty without phone-loop segments.

    A segment's gap is its acoustic score minus the phone loop's over the same frames, per
    frame (nat).

    ``words`` and ``phone_segments`` are ``(label, first_frame, last_frame, ln ascore)``; each
    phone's score is spread evenly over its frames, so any span of frames has a phone-loop
    score. Silences and fillers count as words: the grammar search can cover speech that no
    domain word fits with them. Segments shorter than ``MIN_WORD_FRAMES`` are skipped.
    """
    if not phone_segments:
        return ()
    loop = np.zeros(frames + 1)
    for _, first, last, score in phone_segments:
        last = min(last, frames)
        if last >= first:
            loop[first:last + 1] += score / (last - first + 1)
    return tuple((float((score - loop[first:last + 1].sum()) / (last - first + 1)),
                  last - first + 1)
                 for _, first, last, score in words
                 if last - first + 1 >= MIN_WORD_FRAMES and last <= frames)
