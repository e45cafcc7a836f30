"""
Out-of-domain rejection rules of the grammar-hypothesis mode, compared on stored records.

``python -m binaural_ssl.lab.benchmarks.rejection_rules FULL.json`` reads the records written by
``python -m binaural_ssl.lab.benchmarks.asr_table --full --json FULL.json`` (nothing is decoded
again) and prints one markdown table: for each verification score of the worst word
(``binaural_ssl.speech.verify``) of the ``docks_fsg`` system (DOCKS 10-best + Sp-FSG, the
pipeline's default), the thresholds calibrated on the train voices' records (``calibration``:
lowest FAR at FRR(ok) <= 5 %, ``binaural_ssl.speech.calibration.calibrate``), the rates on
those records, pooled over leave-one-train-voice-out folds (calibrated on the other train
voices, measured on the one left out) and on the eval voices' records (``eval``). The
package's rule, ``'relative'`` with the N-best margin, was chosen with it (docs/results.md,
'Rejecting out-of-domain speech').

Rules: the worst word's gap x frames ** p for p = 0 (the gap per frame, ``'per_frame'``),
0.5 (``'sqrt_frames'``), 0.75 and 1 (its total deficit in nat), the second-worst word's gap
per frame, and the worst word's gap minus the median gap of the other segments, x
sqrt(frames) (``'relative'``); when the records hold N-best margins (``nbest_margin``; older
records have none), also ``'sqrt_frames'`` and ``'relative'`` with the N-best margin test
(``calibrate_with_margin``), the latter the package's rule. Below the
table: the lowest FAR the eval decodes allow at a few false-reject limits, thresholds fitted to
them (``lowest_far``), of these two scores with and without the margin test.
"""

import argparse
from dataclasses import dataclass
import json
import math
from pathlib import Path
import sys

from binaural_ssl.errors import AuditionError, DataFormatError
from binaural_ssl.lab.benchmarks.asr_table import (CONDITIONS, rendering_evidence,
                                                   rendering_margins)
from binaural_ssl.speech.calibration import (acceptance, calibrate, calibrate_with_margin,
                                             error_counts, Evidence, margin_candidates,
                                             margin_gated)
from binaural_ssl.speech.verify import worst_gap, worst_scaled_gap
import numpy as np

KEY = 'docks_fsg'
RECORD_KEYS = ('text', 'voice', 'in_domain')
RENDERING_KEYS = (KEY, f'{KEY}_norm_distance', 'grammar_complete', 'segment_gaps')


def second_worst_gap(segment_gaps) -> float:
    """Return the second-lowest segment gap per frame (the only one's gap; -inf if none)."""
    gaps = sorted(float(g) for g, _ in segment_gaps)
    return gaps[min(1, len(gaps) - 1)] if gaps else -math.inf


RULES = {
    'worst word, gap per frame (earlier rule)': lambda s: worst_gap(s, 'per_frame'),
    'worst word, gap x sqrt(frames)': lambda s: worst_gap(s, 'sqrt_frames'),
    'worst word, gap x frames^0.75': lambda s: worst_scaled_gap(s, 0.75),
    'worst word, gap x frames': lambda s: worst_scaled_gap(s, 1.0),
    'second-worst word, gap per frame': second_worst_gap,
    'worst word against the others, (gap - their median) x sqrt(frames)':
        lambda s: worst_gap(s, 'relative'),
}
# The rules with the N-best margin test: 'sqrt_frames', then the package's rule ('relative').
MARGIN_RULES = (('worst word, gap x sqrt(frames) + N-best margin (previous default)',
                 RULES['worst word, gap x sqrt(frames)']),
                ('worst word against the others + N-best margin (default)',
                 RULES['worst word against the others, (gap - their median) x sqrt(frames)']))


@dataclass(frozen=True)
class Counts:
    """Out-of-domain renderings accepted of all, correctly matched in-domain rejected of all."""

    false_accepts: int = 0
    n_ood: int = 0
    rejected_ok: int = 0
    n_ok: int = 0

    def __add__(self, other: 'Counts') -> 'Counts':
        """Pool two sets of renderings."""
        return Counts(self.false_accepts + other.false_accepts, self.n_ood + other.n_ood,
                      self.rejected_ok + other.rejected_ok, self.n_ok + other.n_ok)

    def text(self) -> str:
        """Return 'FAR / FRR(ok)' in % (one decimal)."""
        far = 100.0 * self.false_accepts / max(self.n_ood, 1)
        frr_ok = 100.0 * self.rejected_ok / max(self.n_ok, 1)
        return f'{far:.1f} / {frr_ok:.1f}'


@dataclass(frozen=True)
class RuleResult:
    """One rule's train-calibrated thresholds and its counts on the three sets."""

    max_distance: float
    min_score: float
    train: Counts
    held_out: Counts
    evaluation: Counts
    min_margin: float | None = None


def rule_evidence(records: list[dict], score) -> tuple[list[Evidence], list[float]]:
    """
    Return ``calibrate``'s evidence of the ``docks_fsg`` renderings and their N-best margins.

    ``score`` maps a rendering's ``(gap, frames)`` segments to its verification score
    (``asr_table.rendering_evidence``: -1e6 where it is not finite or the grammar path is
    partial); the margins are ``asr_table.rendering_margins``.
    """
    return rendering_evidence(records, KEY, score), list(rendering_margins(records))


def fitted(evidence: list[Evidence], margins: list[float],
           with_margin: bool) -> tuple[float, float, float | None]:
    """Return the calibrated (max distance, min score, min margin or None) of the evidence."""
    if with_margin:
        return calibrate_with_margin(evidence, np.asarray(margins))
    return (*calibrate(evidence), None)


def counts(evidence: list[Evidence], margins: list[float], max_distance: float, min_score: float,
           min_margin: float | None = None) -> Counts:
    """Count false accepts and rejected correct matches at one setting (``acceptance``)."""
    return Counts(*error_counts(acceptance(margin_gated(evidence, margins, min_margin),
                                           max_distance, min_score)))


def evaluate_rule(train: list[dict], evaluation: list[dict], score,
                  with_margin: bool = False) -> RuleResult:
    """Calibrate ``score``'s thresholds on ``train``; count on train, held-out voices, eval."""
    # Evidence is per rendering, so each voice's is built once and the folds join them.
    by_voice = {voice: rule_evidence([r for r in train if r['voice'] == voice], score)
                for voice in sorted({r['voice'] for r in train})}

    def pooled(voices):
        return ([e for v in voices for e in by_voice[v][0]],
                [m for v in voices for m in by_voice[v][1]])

    train_evidence = pooled(by_voice)
    thresholds = fitted(*train_evidence, with_margin)
    held_out = Counts()
    for voice in by_voice:
        fold = fitted(*pooled([v for v in by_voice if v != voice]), with_margin)
        held_out += counts(*by_voice[voice], *fold)
    return RuleResult(thresholds[0], thresholds[1], counts(*train_evidence, *thresholds),
                      held_out, counts(*rule_evidence(evaluation, score), *thresholds),
                      thresholds[2])


def load_records(path: str) -> tuple[list[dict], list[dict]]:
    """Return the (train voices', eval voices') records of a ``benchmark asr --json`` file."""
    try:
        data = json.loads(Path(path).read_text(encoding='utf-8'))
    except OSError as exc:
        raise DataFormatError(f'{path}: cannot read: {exc.strerror}') from exc
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DataFormatError(f'{path}: not JSON ({exc})') from exc
    splits = {'calibration': 'train', 'eval': 'eval'}
    if not isinstance(data, dict) or not all(isinstance(data.get(s), list) for s in splits):
        raise DataFormatError(f'{path}: not a benchmark asr --json file (expected "eval" and '
                              '"calibration" lists of records)')
    for split, label in splits.items():
        if not data[split]:
            raise DataFormatError(f'{path}: no records of the {label} voices ("{split}")')
        for r in data[split]:
            if (not isinstance(r, dict) or any(k not in r for k in RECORD_KEYS)
                    or any(not isinstance(r.get(c), dict) or any(k not in r[c]
                                                                 for k in RENDERING_KEYS)
                           for c in CONDITIONS)):
                raise DataFormatError(f'{path}: a "{split}" record lacks the fields of '
                                      f'benchmark asr --json ({", ".join(RENDERING_KEYS)} '
                                      f'per condition)')
    if len({r['voice'] for r in data['calibration']}) < 2:
        raise DataFormatError(f'{path}: the held-out-voice check needs records of at least 2 '
                              'train voices')
    return data['calibration'], data['eval']


# False-reject limits (% of all in-domain renderings) of ``lowest_far``.
FRR_LIMITS = (4.0, 5.0, 6.0, 7.0, 8.0)


def lowest_far(evidence: list[Evidence], margins, limits=FRR_LIMITS,
               with_margin: bool = False) -> list[float]:
    """
    Return the lowest FAR (%) at FRR <= each limit (% of all in-domain) over all thresholds.

    Every max distance of the evidence, every min margin just above an out-of-domain margin
    (``with_margin``) and every min score are tried: a bound of what the rule can separate on
    this evidence (thresholds fitted to it), not a calibrated result. 100 where no setting
    meets a limit.
    """
    inside = np.array([e.in_domain for e in evidence], dtype=bool)
    dist = np.array([e.distance for e in evidence], dtype=np.float64)
    gap = np.array([e.gap for e in evidence], dtype=np.float64)
    margins = np.asarray(margins, dtype=np.float64)
    n_in, n_ood = max(int(inside.sum()), 1), max(int((~inside).sum()), 1)
    candidates = [-np.inf]
    if with_margin:
        candidates += margin_candidates(evidence, margins, decimals=None)
    best = np.full(len(limits), 100.0)
    gaps = np.unique(gap)
    for min_margin in candidates:
        for max_d in np.unique(dist):
            near = (dist <= max_d) & (margins >= min_margin)
            in_gaps, ood_gaps = np.sort(gap[near & inside]), np.sort(gap[near & ~inside])
            frr = 100.0 * (n_in - (in_gaps.size - np.searchsorted(in_gaps, gaps))) / n_in
            far = 100.0 * (ood_gaps.size - np.searchsorted(ood_gaps, gaps)) / n_ood
            for k, limit in enumerate(limits):
                ok = frr <= limit
                if ok.any():
                    best[k] = min(best[k], float(far[ok].min()))
    return [float(b) for b in best]


def frontier_lines(evaluation: list[dict]) -> list[str]:
    """Return the ``lowest_far`` lines of the eval records: ``MARGIN_RULES``, +- the margin."""
    limits = ' / '.join(f'{limit:g}' for limit in FRR_LIMITS)
    lines = [f'Eval voices, thresholds fitted to them (a bound, not a result): lowest FAR % at '
             f'FRR <= {limits} % of all in-domain']
    for name, score in MARGIN_RULES:
        evidence, margins = rule_evidence(evaluation, score)
        variants = [(name.split(' + ')[0], False)]
        if any(abs(m) < 1e6 for m in margins):
            variants.append((name, True))
        for label, with_margin in variants:
            far = lowest_far(evidence, margins, with_margin=with_margin)
            lines.append(f'  {label}: ' + ' / '.join(f'{f:.1f}' for f in far))
    return lines


def table(train: list[dict], evaluation: list[dict]) -> list[str]:
    """Return the markdown table's lines, one row a rule of ``RULES``."""
    lines = ['| rule | thresholds (distance / score [/ margin]) | train FAR / FRR(ok) % | '
             'held-out train voice FAR / FRR(ok) % | eval FAR / FRR(ok) % |',
             '|---|---|---|---|---|']
    rows = [(name, score, False) for name, score in RULES.items()]
    if any('nbest_margin' in r[c] for r in train for c in CONDITIONS):
        rows += [(name, score, True) for name, score in MARGIN_RULES]
    for name, score, with_margin in rows:
        r = evaluate_rule(train, evaluation, score, with_margin)
        margin = '' if r.min_margin is None else f' / {r.min_margin:.2f}'
        lines.append(f'| {name} | {r.max_distance:.3f} / {r.min_score:.2f}{margin} | '
                     f'{r.train.text()} | {r.held_out.text()} | {r.evaluation.text()} |')
    return lines


def main(argv: list[str] | None = None) -> int:
    """Print the table of ``RULES``; return 0 (1 on a user error, with a one-line message)."""
    parser = argparse.ArgumentParser(
        prog='python -m binaural_ssl.lab.benchmarks.rejection_rules',
        description='Compare rejection rules of the grammar-hypothesis mode on the records of '
                    'benchmark asr --full --json FULL.json.')
    parser.add_argument('records', metavar='FULL.json', help='benchmark asr --json file')
    args = parser.parse_args(argv)
    try:
        train, evaluation = load_records(args.records)
    except AuditionError as exc:
        print(f'rejection_rules: error: {exc}', file=sys.stderr)
        return 1
    print('\n'.join(table(train, evaluation) + [''] + frontier_lines(evaluation)))
    return 0


if __name__ == '__main__':
    sys.exit(main())
