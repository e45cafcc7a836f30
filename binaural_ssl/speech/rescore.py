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
"""

from collections.abc import Sequence
from dataclasses import dataclass
import math

import numpy.typing as npt


@dataclass(frozen=True)
class Rescored:
    """
    The shortlist's best sentence under the recognizer's own scores.

    ``sentence`` and ``score`` (nat per token); ``alternative`` the recognizer's first reading
    outside the domain and ``margin`` = ``score`` minus that reading's score (+inf when no
    reading competes); ``size`` the sentences scored.
    """

    sentence: str
    score: float
    alternative: str | None
    margin: float
    size: int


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
    best, best_score = None, -math.inf
    for sentence in matcher.shortlist(hypotheses, phones, size=size):
        score = engine.reading_score(mono, sentence)
        if score is not None and score > best_score:
            best, best_score = sentence, score
    if best is None:
        return None
    alternative, other = outside
    margin = math.inf if other is None else best_score - other
    return Rescored(best, best_score, alternative, margin, min(size, len(matcher.sentences)))
