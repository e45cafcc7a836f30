"""
The speech decision as data: the calibrated rejection thresholds, and how they are calibrated.

``SpeechPipeline.decide`` rejects the chosen domain sentence by three tests (``Thresholds``):
its normalised phoneme distance to the recognizer's hypotheses, the grammar path's worst word
against a free phone loop (the gap, by a rule of ``binaural_ssl.speech.verify.GAP_RULES``) and
the N-best margin. Their calibrated values depend on the recognizer, the decision mode
(``grammar_hypothesis``) and the gap rule, and live in one table, ``CALIBRATION``, one record
per engine (``EngineCalibration``: its decision mode, its thresholds, its rescoring margin); a
setting left at ``CALIBRATED`` takes its value from there (``SpeechConfig.resolved``).

An engine names the record it was calibrated as by its ``calibration`` attribute
(``RecognizerEngine``): this module never tests an engine's name. An engine without one has no
calibrated defaults and must be given every threshold.

The calibration itself: every rendering of a calibration set gives one piece of ``Evidence``
``(in_domain, correct, distance, gap)`` (the margin is folded into the gap by
``margin_gated``); ``calibrate`` returns the thresholds with the lowest false-accept rate (FAR,
out-of-domain renderings accepted) at a false-reject rate of correctly chosen in-domain
renderings, FRR(ok), of at most ``MAX_FRR``. Every shipped value was calibrated so on the five
train voices of ``binaural-ssl benchmark asr --full`` (docs/results.md, 'Calibrated rejection
thresholds').
"""

from dataclasses import dataclass
import enum
import math
from typing import NamedTuple

from binaural_ssl.errors import ParameterError
import numpy as np


class Calibrated(enum.Enum):
    """The type of ``CALIBRATED``."""

    CALIBRATED = 'calibrated'

    def __repr__(self) -> str:
        """Return the name users write."""
        return 'CALIBRATED'


CALIBRATED = Calibrated.CALIBRATED
"""A setting's value meaning "the calibrated default of the engine, mode and gap rule"."""


@dataclass(frozen=True)
class Thresholds:
    """
    The three rejection tests of a decision.

    ``reject_threshold``: the largest accepted normalised phoneme distance (0..1);
    ``min_gap``: the smallest accepted worst-word score (None: no gap test); ``min_margin``:
    the smallest accepted N-best margin (None: no margin test).
    """

    reject_threshold: float
    min_gap: float | None = None
    min_margin: float | None = None


NO_REJECTION = Thresholds(1.0)
"""Thresholds that accept every chosen sentence (the benchmark's sweeps start from here)."""

FAILED = -1e6
"""The gap (or margin) of a rendering whose test fails at any threshold, e.g. nothing scored."""

MAX_FRR = 0.05
"""The calibration's limit on FRR(ok) (5 % of the correctly chosen in-domain renderings)."""

GAP_RULE = {True: 'relative', False: 'per_frame'}
"""The calibrated gap rule of each decision mode (``grammar_hypothesis``)."""

ANY_RULE = None
"""The gap-rule key of thresholds that test no gap (any rule gets them)."""


@dataclass(frozen=True)
class EngineCalibration:
    """
    One engine's calibrated decision: a record of ``CALIBRATION``.

    ``grammar_hypothesis`` is its decision mode; ``thresholds`` the calibrated ``Thresholds``
    of each ``(grammar_hypothesis, gap rule)`` (rule ``ANY_RULE``: thresholds without a gap
    test, for any rule); ``rescore_min_margin`` the smallest accepted margin of a forced
    rescoring (``binaural_ssl.speech.rescore``, nat per token; None: the engine does not
    rescore); ``span_min_margin`` the smallest span margin (``binaural_ssl.speech.rescore.
    span_margin``, nat) on which a sentence that is not what the engine read is acted on
    (below: ``confirm``; None: no span test); ``span_confidence`` the ``(intercept, slope)``
    of the logistic that turns a span margin into the probability that the sentence is the one
    said (``span_confidence``; None: the confidence stays DOCKS's).
    """

    grammar_hypothesis: bool
    thresholds: dict[tuple[bool, str | None], Thresholds]
    rescore_min_margin: float | None = None
    span_min_margin: float | None = None
    span_confidence: tuple[float, float] | None = None

    def thresholds_of(self, grammar_hypothesis: bool, gap_rule: str) -> Thresholds | None:
        """Return the calibrated thresholds of a mode and gap rule; None: none."""
        return (self.thresholds.get((grammar_hypothesis, gap_rule))
                or self.thresholds.get((grammar_hypothesis, ANY_RULE)))


# calibration -> its record. The gap is in nat per frame ('per_frame') or per sqrt(frame);
# Whisper's margins in nat per token.
CALIBRATION: dict[str, EngineCalibration] = {
    # pocketsphinx's general LM rarely carries the sentence, so the grammar decode's sentence
    # joins its N-best.
    'pocketsphinx': EngineCalibration(grammar_hypothesis=True, thresholds={
        # The grammar decode's sentence as a hypothesis ("Go + Sp-HMM + FSG").
        (True, 'relative'): Thresholds(0.8125, -16.36, -17.16),
        (True, 'sqrt_frames'): Thresholds(0.8125, -29.23, -14.28),
        (True, 'per_frame'): Thresholds(0.80, -6.06),
        # Pure DOCKS with the phone loop (`benchmark asr --sentences 48 --ood 16`).
        (False, 'per_frame'): Thresholds(0.50, -6.06),
    }),
    # Whisper tiny.en: its N-best carries the sentence (pure DOCKS), which tests the distance and
    # its N-best margin; the grammar mode the distance alone (its gap test lowered FAR no
    # further). Its rescoring margin: the most right at FAR <= 1 % on the train voices of
    # `benchmark asr --condition fan --sentences 12 --ood 8` (SNR 20, 10, 5, 0 dB pooled;
    # docs/results.md). The span test (issue 30) is off: no threshold met both targets on the
    # eval voices of `benchmark asr --condition fan --negatives near-miss` (near-miss FAR <= 2 %
    # at 10 dB with at most 3 points fewer sentences accepted right); --span-min-margin or
    # SpeechConfig turn it on. Its confidence: the logistic fitted on the train voices of that
    # run.
    'whisper': EngineCalibration(grammar_hypothesis=False, thresholds={
        (False, ANY_RULE): Thresholds(0.3636, None, -1.886),
        (True, ANY_RULE): Thresholds(0.2308),
    }, rescore_min_margin=-1.228, span_min_margin=None, span_confidence=(1.335, 0.244)),
}


def span_confidence(calibration: str | None, margin: float) -> float | None:
    """
    Return the calibrated probability that a sentence weighed on its span is the one said.

    ``1 / (1 + exp(-(intercept + slope * margin)))`` of the engine's record
    (``EngineCalibration.span_confidence``); None when the record has none.
    """
    record = CALIBRATION.get(calibration)
    if record is None or record.span_confidence is None:
        return None
    intercept, slope = record.span_confidence
    z = intercept + slope * max(min(margin, 1e3), -1e3)
    return float(1.0 / (1.0 + math.exp(-z))) if z > -700 else 0.0


def default_mode(calibration: str | None) -> bool:
    """Return the calibrated ``grammar_hypothesis`` of an engine's calibration."""
    if calibration not in CALIBRATION:
        raise ParameterError(f'the engine has no calibrated decision mode (calibration '
                             f'{calibration!r}); give grammar_hypothesis')
    return CALIBRATION[calibration].grammar_hypothesis


def calibrated(calibration: str | None, grammar_hypothesis: bool,
               gap_rule: str) -> Thresholds | None:
    """Return the calibrated thresholds of a calibration, mode and gap rule; None: none."""
    record = CALIBRATION.get(calibration)
    return None if record is None else record.thresholds_of(grammar_hypothesis, gap_rule)


class Evidence(NamedTuple):
    """
    One rendering (or recording) as the calibration sees it (``calibrate``).

    ``in_domain``: what was said is a domain sentence; ``correct``: the chosen sentence is the
    one said; ``distance``: the chosen sentence's normalised phoneme distance; ``gap``: the
    verification gap, ``FAILED`` where verification fails at any gap (a margin-only test puts
    the margin here: ``margin_as_gap``).
    """

    in_domain: bool
    correct: bool
    distance: float
    gap: float


def margin_gated(evidence: list[Evidence], margins: np.ndarray,
                 min_margin: float | None) -> list[Evidence]:
    """Return ``evidence`` with the gap of every rendering whose margin < ``min_margin`` failed."""
    if min_margin is None:
        return evidence
    return [e if m >= min_margin else e._replace(gap=FAILED) for e, m in zip(evidence, margins)]


def margin_as_gap(evidence: list[Evidence], margins: np.ndarray) -> list[Evidence]:
    """Return ``evidence`` with each rendering's margin in the gap's place (a margin-only test)."""
    return [e._replace(gap=m) for e, m in zip(evidence, margins)]


def margin_candidates(evidence: list[Evidence], margins: np.ndarray,
                      decimals: int | None = 3) -> list[float]:
    """
    Return the min margins that each reject one more out-of-domain rendering, ascending.

    Every margin of the out-of-domain renderings (rounded to ``decimals``; None: as they are),
    moved just above itself; flagged margins (+-1e6: nothing competed) are left out.
    """
    ood = np.array([not e.in_domain for e in evidence], dtype=bool)
    return sorted({math.nextafter(float(m) if decimals is None else round(float(m), decimals),
                                  math.inf)
                   for m in np.asarray(margins)[ood] if abs(m) < 1e6})


def acceptance(evidence: list[Evidence], max_distance: float,
               min_gap: float | None) -> list[tuple[bool, bool, bool]]:
    """
    Return ``(in_domain, correct, accepted)`` per rendering of ``calibrate``'s evidence.

    Accepted: distance <= ``max_distance`` and gap >= ``min_gap`` (``None``: no gap test).
    """
    return [(e.in_domain, e.correct,
             e.distance <= max_distance and (min_gap is None or e.gap >= min_gap))
            for e in evidence]


def error_counts(rows: list[tuple[bool, bool, bool]]) -> tuple[int, int, int, int]:
    """
    Return the counts of ``acceptance`` rows that the error rates are made of.

    ``(out-of-domain accepted, out-of-domain, correct in-domain rejected, correct in-domain)``.
    """
    return (sum(1 for i, _, a in rows if not i and a), sum(1 for i, _, _ in rows if not i),
            sum(1 for i, ok, a in rows if i and ok and not a),
            sum(1 for i, ok, _ in rows if i and ok))


def evidence_rates(evidence: list[Evidence], max_distance: float,
                   min_gap: float | None) -> tuple[float, float, float]:
    """Return (FAR, FRR, FRR(ok)) in % of ``calibrate``'s evidence at one setting."""
    rows = acceptance(evidence, max_distance, min_gap)
    ood = [a for i, _, a in rows if not i]
    ind = [a for i, _, a in rows if i]
    ind_ok = [a for i, ok, a in rows if i and ok]
    return (100.0 * sum(ood) / max(len(ood), 1),
            100.0 * (len(ind) - sum(ind)) / max(len(ind), 1),
            100.0 * (len(ind_ok) - sum(ind_ok)) / max(len(ind_ok), 1))


def acceptance_grid(evidence: list[Evidence], *, use_gap: bool = True):
    """
    Yield the renderings ``calibrate``'s grid accepts, one max distance at a time, ascending.

    The grid: every distance of ``evidence`` (4 decimals) and 1.0, by every gap (3 decimals;
    without ``use_gap`` or evidence, one gap of -inf: no gap test). Yields ``(max distance,
    min gaps, accepted in-domain, accepted correct in-domain, accepted out-of-domain)``, the
    counts one per min gap: renderings at most that far with a gap at least that high.
    """
    inside = np.array([e.in_domain for e in evidence], dtype=bool)
    ok = inside & np.array([e.correct for e in evidence], dtype=bool)
    dist = np.array([e.distance for e in evidence], dtype=np.float64)
    gap = np.array([e.gap for e in evidence], dtype=np.float64)
    gaps = np.unique(np.round(gap, 3)) if use_gap and gap.size else np.array([-np.inf])
    for d in np.union1d(np.round(dist, 4), [1.0]):
        near = dist <= d
        counts = []
        for group in (inside, ok, ~inside):
            sorted_gaps = np.sort(gap[near & group])
            counts.append(sorted_gaps.size - np.searchsorted(sorted_gaps, gaps, side='left'))
        yield (float(d), gaps, *counts)


def calibrate(evidence: list[Evidence], *, use_gap: bool = True,
              max_frr: float = 100.0 * MAX_FRR) -> tuple[float, float | None]:
    """
    Return ``(max distance, min gap)`` with the lowest FAR at FRR(ok) <= ``max_frr`` %.

    ``evidence`` holds one ``Evidence`` per rendering. A rendering is accepted when its
    distance <= max distance and its gap >= min gap. FRR(ok) counts the correctly chosen
    in-domain renderings that are rejected (rejecting a wrong choice is a correct decision),
    FAR the out-of-domain ones accepted. The grid: every distance of the evidence (4 decimals)
    and 1.0, by every gap (3 decimals); without ``use_gap`` no gap test (min gap None). Ties in
    FAR go to the lowest FRR(ok), then to the smallest distance and the smallest gap. When no
    setting meets ``max_frr``, the loosest of the grid is returned.
    """
    n_ok = sum(1 for e in evidence if e.in_domain and e.correct)
    best = loosest = None
    for d, gaps, _, accepted_ok, accepted_ood in acceptance_grid(evidence, use_gap=use_gap):
        loosest = (d, float(gaps[0]))
        rejected_ok = n_ok - accepted_ok
        valid = np.flatnonzero(100.0 * rejected_ok / max(n_ok, 1) <= max_frr)
        if valid.size == 0:
            continue
        k = valid[np.lexsort((valid, rejected_ok[valid], accepted_ood[valid]))[0]]
        if best is None or (accepted_ood[k], rejected_ok[k]) < best[:2]:
            best = (int(accepted_ood[k]), int(rejected_ok[k]), d, float(gaps[k]))
    max_d, min_g = best[2:] if best is not None else loosest
    return max_d, (min_g if use_gap else None)


def calibrate_with_margin(evidence: list[Evidence], margins: np.ndarray, *,
                          max_frr: float = 100.0 * MAX_FRR) -> tuple[float, float, float | None]:
    """
    Return ``(max distance, min gap, min margin)`` with the lowest FAR at FRR(ok) <= max_frr.

    ``calibrate`` on the evidence gated by each candidate margin (``margin_gated``: a rendering
    below it fails as a failed verification does): ``margin_candidates`` (3 decimals) and None
    (no margin test). Ties in FAR go to the lowest FRR(ok), then to the lowest margin.
    """
    best = None
    for min_margin in [None] + margin_candidates(evidence, margins):
        gated = margin_gated(evidence, margins, min_margin)
        max_d, min_g = calibrate(gated, max_frr=max_frr)
        far, _, rejected_ok, n_ok = error_counts(acceptance(gated, max_d, min_g))
        if 100.0 * rejected_ok / max(n_ok, 1) > max_frr:
            continue
        if best is None or (far, rejected_ok) < best[0]:
            best = ((far, rejected_ok), max_d, min_g, min_margin)
    if best is None:
        return (*calibrate(evidence, max_frr=max_frr), None)
    return best[1], best[2], best[3]


def calibrate_to_targets(evidence: list[Evidence], *, max_far: float = 10.0,
                         max_frr: float = 100.0 * MAX_FRR) -> tuple[float, float]:
    """
    Return ``(max distance, min gap)`` centred in the targets FAR <= max_far, FRR <= max_frr.

    The setting of the smallest ``max(FAR / max_far, FRR / max_frr)``, FRR over every
    in-domain rendering (a rejected wrong choice counts too), on ``calibrate``'s grid; ties go
    to the smallest FAR + FRR, then to the smallest distance and gap. ``calibrate`` instead
    drives FAR as low as FRR(ok) allows, which puts the threshold at the edge of the train
    voices' out-of-domain renderings.
    """
    n_in = max(sum(1 for e in evidence if e.in_domain), 1)
    n_ood = max(len(evidence) - sum(1 for e in evidence if e.in_domain), 1)
    best = None
    for d, gaps, accepted_in, _, accepted_ood in acceptance_grid(evidence):
        far = 100.0 * accepted_ood / n_ood
        frr = 100.0 - 100.0 * accepted_in / n_in
        score = np.maximum(far / max_far, frr / max_frr)
        k = np.lexsort((far + frr, score))[0]
        if best is None or (score[k], far[k] + frr[k]) < best[0]:
            best = ((score[k], far[k] + frr[k]), d, float(gaps[k]))
    return best[1], best[2]
