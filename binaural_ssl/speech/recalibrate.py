"""
Rejection thresholds for a domain of your own, from recordings: ``binaural-ssl calibrate``.

The shipped thresholds (``calibration.CALIBRATION``) were calibrated on the default domain.
For another domain, record (or synthesize) utterances of its sentences and some speech outside
it, list them in a manifest (``file``, ``text``: what was said), and this module recognizes
each with the engine's decision mode but no rejection, collects the evidence of every
recording and calibrates the same tests as the engine's shipped row, by the same rule (lowest
FAR at FRR(ok) <= 5 %, ``calibration.calibrate``). A recording whose ``text`` is not a domain
sentence counts as out of domain; a ``text`` that is missing, empty (no word), null or not a
string (a JSON number, NaN) is a one-line error naming the entry, never the words "none" or
"nan".
"""

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from binaural_ssl.domain import normalize_sentence
from binaural_ssl.errors import DataFormatError
from binaural_ssl.manifests import read_rows
from binaural_ssl.speech.calibration import (calibrate, calibrate_with_margin, calibrated,
                                             default_mode, Evidence, evidence_rates, FAILED,
                                             GAP_RULE, margin_as_gap, margin_gated, MAX_FRR,
                                             Thresholds)
from binaural_ssl.speech.verify import scored_gap
import numpy as np

UNSEEN = FAILED
"""The gap or margin of a recording whose test cannot pass."""
SCORE_MARGIN = -1e9
"""A margin threshold that rejects nothing, so that the margin is computed for every choice."""


@dataclass(frozen=True)
class Recalibration:
    """The thresholds found, the evidence's counts and the rates on it."""

    thresholds: Thresholds
    in_domain: int
    correct: int
    out_of_domain: int
    far: float
    frr: float
    frr_ok: float


def said_text(manifest: str | Path, n: int, text) -> str:
    """Return entry ``n``'s normalized ``text``; a missing, empty or non-string one is an error."""
    if not isinstance(text, str):
        what = 'missing' if text is None else f'not a string ({text!r})'
        raise DataFormatError(f'{manifest}: entry {n}: text is {what}: write what was said '
                              '(speech outside the domain: the sentence said)')
    said = normalize_sentence(text)
    if not said:
        raise DataFormatError(f'{manifest}: entry {n}: text {text!r} holds no word: write what '
                              'was said (speech outside the domain: the sentence said)')
    return said


def recording_evidence(manifest: str | Path, *, domain: list[str], engine: str,
                       grammar_hypothesis: bool | None = None,
                       progress: Callable[[str], None] | None = None,
                       whisper_model_path: str = ''):
    """
    Return ``(evidence, margins, row, mode)`` of a manifest's recordings.

    ``evidence`` holds one ``calibration.Evidence`` per recording (``calibration.calibrate``),
    ``margins`` the N-best margins, ``row`` the engine's shipped thresholds (which tests to
    calibrate) and ``mode`` the decision mode used. ``whisper_model_path``: another
    CTranslate2 Whisper folder for engine whisper (the bridge's parameter; '' = tiny.en).
    """
    from binaural_ssl.speech.engines import general_engine
    from binaural_ssl.speech.pipeline import (grammar_path_fails, iter_recognize_file,
                                              SpeechConfig, SpeechPipeline)

    rows = read_rows(manifest, ('file', 'text'))
    said_in = [said_text(manifest, n, entry['text']) for n, entry, _ in rows]
    recognizer = general_engine(engine, whisper_model_path=whisper_model_path)
    mode = default_mode(recognizer.calibration) if grammar_hypothesis is None \
        else grammar_hypothesis
    row = calibrated(recognizer.calibration, mode, GAP_RULE[mode])
    if row is None:
        raise DataFormatError(f'{engine} has no calibrated row for grammar_hypothesis={mode}')
    config = SpeechConfig(grammar_hypothesis=mode, reject_threshold=1.0, min_gap=None,
                          min_margin=None if row.min_margin is None else SCORE_MARGIN,
                          decode_grammar=True)
    pipeline = SpeechPipeline(domain, config, engine=recognizer)
    sentences = set(pipeline.domain)
    evidence, margins = [], []
    for (n, entry, file), said in zip(rows, said_in):
        inside = said in sentences
        heard = list(iter_recognize_file(file, pipeline=pipeline))
        if not heard:       # nothing detected: a rejection of whatever was said
            evidence.append(Evidence(inside, False, 1.0, UNSEEN))
            margins.append(UNSEEN)
            continue
        result = max(heard, key=lambda r: r.end_s - r.start_s)
        gap = (UNSEEN if grammar_path_fails(mode, pipeline.is_domain_sentence(
            result.grammar_sentence)) else scored_gap(result.segment_gaps, GAP_RULE[mode]))
        margin = result.nbest_margin if result.nbest_margin is not None else UNSEEN
        evidence.append(Evidence(inside, result.candidate == said,
                                 1.0 if result.normalized_distance is None
                                 else result.normalized_distance, gap))
        margins.append(float(np.clip(margin, -1e6, 1e6)))
        if progress is not None:
            progress(f'{n}/{len(rows)} {file.name}: {"in" if inside else "out of"} domain, '
                     f'chose {result.candidate!r}')
    return evidence, np.asarray(margins), row, mode


def held_out_rates(evidence: list[Evidence], margins: np.ndarray, row: Thresholds,
                   thresholds: Thresholds) -> tuple[float, float, float]:
    """Return (FAR, FRR, FRR(ok)) in % of other recordings' evidence at ``thresholds``."""
    if row.min_gap is None and row.min_margin is not None:
        rated = margin_as_gap(evidence, margins)
        return evidence_rates(rated, thresholds.reject_threshold, thresholds.min_margin)
    rated = margin_gated(evidence, margins, thresholds.min_margin)
    return evidence_rates(rated, thresholds.reject_threshold, thresholds.min_gap)


def recalibrate(evidence: list[Evidence], margins: np.ndarray, row: Thresholds, *,
                max_frr: float = 100.0 * MAX_FRR) -> Recalibration:
    """Calibrate the tests of ``row`` on the evidence; the rates are on the same evidence."""
    n_in = sum(1 for e in evidence if e.in_domain)
    n_ok = sum(1 for e in evidence if e.in_domain and e.correct)
    n_out = len(evidence) - n_in
    if n_ok < 2 or n_out < 1:
        raise DataFormatError(f'need at least 2 in-domain recordings recognized right and 1 '
                              f'out of domain, got {n_ok} and {n_out}')
    if row.min_gap is not None and row.min_margin is not None:
        max_d, min_g, min_m = calibrate_with_margin(evidence, margins, max_frr=max_frr)
        rated = margin_gated(evidence, margins, min_m)
    elif row.min_margin is not None:           # the margin takes the gap's place
        rated = margin_as_gap(evidence, margins)
        max_d, min_m = calibrate(rated, max_frr=max_frr)
        min_g = None
    else:
        max_d, min_g = calibrate(evidence, use_gap=row.min_gap is not None, max_frr=max_frr)
        min_m, rated = None, evidence
    far, frr, frr_ok = evidence_rates(rated, max_d, min_g if min_g is not None
                                      else min_m if row.min_margin is not None else None)
    return Recalibration(Thresholds(max_d, min_g, min_m), n_in, n_ok, n_out, far, frr,
                         frr_ok)
