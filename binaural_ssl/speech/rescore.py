"""
Forced rescoring of DOCKS's shortlist: the recognizer weighs the domain sentences itself.

In strong noise a general recognizer's N-best drifts away from what was said ("bring me to
yellow time"), and the phoneme distance of DOCKS (Sec. III-C) then picks the wrong sentence
or rejects a right one. The recognizer's acoustic evidence is still there: forcing each of the
``size`` domain sentences DOCKS ranks closest through the recognizer's decoder (Whisper's
``reading_score``, mean log probability per token) and keeping the best is a small
closed-set decision on the same encoder output, far more robust than matching the free
reading. Its margin over the recognizer's first reading outside the domain (as in
``SpeechPipeline.reading_margin``) is the rejection evidence. Not part of the paper; measured in
``binaural-ssl benchmark asr --condition fan``.

A sentence-wide score dilutes a single changed word: a near miss ("bring me the blue plate",
said; "bring me the blue book", forced) fits the audio almost as well per token as a right
sentence (issue 30). ``span_margin`` weighs only the words in which the forced sentence
differs from the recognizer's reading (plus the word after each difference, which an
insertion or a deletion disturbs), in nat summed over their tokens: the evidence
``SpeechPipeline`` tests before it acts on a sentence that is not what the recognizer read
(the ``confirm`` outcome).
"""

from collections.abc import Sequence
from dataclasses import dataclass
import difflib
import math

import numpy.typing as npt


@dataclass(frozen=True)
class Rescored:
    """
    The shortlist's best sentence under the recognizer's own scores.

    ``sentence`` and ``score`` (nat per token); ``alternative`` the recognizer's first reading
    outside the domain and ``margin`` = ``score`` minus that reading's score (+inf when no
    reading competes); ``size`` the sentences scored; ``runner_up`` = ``score`` minus the
    second best sentence's score (+inf when one was scored).
    """

    sentence: str
    score: float
    alternative: str | None
    margin: float
    size: int
    runner_up: float = math.inf


@dataclass(frozen=True)
class Span:
    """
    The evidence for the words in which a sentence differs from the recognizer's reading.

    ``words`` the sentence's differing words, ``read`` the reading's words in their place;
    ``margin`` (nat) the sentence's log probability over those words (and the word after each
    difference) minus the reading's over its own (``span_margin``); -inf when either could not
    be scored.
    """

    words: tuple[str, ...]
    read: tuple[str, ...]
    margin: float


def span_margin(own: list[tuple[str, float]] | None,
                other: list[tuple[str, float]] | None) -> Span:
    """
    Return the ``Span`` of two forced readings, ``(word, log probability)`` each.

    ``own`` is the sentence's (``RecognizerEngine.reading_word_scores``), ``other`` the
    recognizer's reading's. The word sequences are aligned (``difflib``); every block that
    differs counts the log probabilities of its words plus those of the next common word (the
    context an insertion or a deletion disturbs; at the end the closing full stop is already
    in the last word) on each side. Equal sequences give an empty span of margin 0.
    """
    if own is None or other is None:
        return Span((), (), -math.inf)
    a, b = [w for w, _ in own], [w for w, _ in other]
    words, read, margin = [], [], 0.0
    for tag, i1, i2, j1, j2 in difflib.SequenceMatcher(a=a, b=b, autojunk=False).get_opcodes():
        if tag == 'equal':
            continue
        words += a[i1:i2]
        read += b[j1:j2]
        margin += (sum(v for _, v in own[i1:i2 + 1])
                   - sum(v for _, v in other[j1:j2 + 1]))
    return Span(tuple(words), tuple(read), margin)


def rescore(engine, matcher, mono: npt.NDArray, hypotheses: list[str],
            phones: Sequence[str] | None, *, size: int,
            outside: tuple[str | None, float | None]) -> Rescored | None:
    """
    Return the best of DOCKS's ``size`` closest sentences by ``engine.reading_score``.

    ``matcher`` is the pipeline's ``DocksMatcher``, ``mono`` the prepared ear, ``hypotheses``
    and ``phones`` the evidence DOCKS ranks by; ``outside`` the recognizer's first reading
    outside the domain and its score (``SpeechPipeline.outside_reading``). None when nothing
    could be scored.
    """
    scores = []
    for sentence in matcher.shortlist(hypotheses, phones, size=size):
        score = engine.reading_score(mono, sentence)
        if score is not None:
            scores.append((score, sentence))
    if not scores:
        return None
    scores.sort(key=lambda pair: -pair[0])
    (best_score, best), runner_up = scores[0], math.inf
    if len(scores) > 1:
        runner_up = best_score - scores[1][0]
    alternative, other = outside
    margin = math.inf if other is None else best_score - other
    return Rescored(best, best_score, alternative, margin, min(size, len(matcher.sentences)),
                    runner_up)
