"""
Out-of-domain rejection rules of the grammar-hypothesis mode, compared on stored records.

``python -m binaural_ssl.benchmarks.rejection_rules FULL.json`` reads the records written by
``python -m binaural_ssl.benchmarks.asr_table --full --json FULL.json`` (nothing is decoded
again) and prints one markdown table: for each verification score of the worst word
(``binaural_ssl.speech.verify``) of the ``docks_fsg`` system (DOCKS 10-best + Sp-FSG, the
pipeline's default), the thresholds calibrated on the train voices' records (``calibration``:
lowest FAR at FRR(ok) <= 5 %, ``asr_table.calibrate``), the rates on those records, pooled
over leave-one-train-voice-out folds (calibrated on the other train voices, measured on the
one left out) and on the eval voices' records (``eval``). This is how the package's rule
(gap x sqrt(frames)) was chosen (README, "Rejection").

Rules: the worst word's gap x frames ** p for p = 0 (the gap per frame, the earlier rule),
0.5 (``'sqrt_frames'``, the default), 0.75 and 1 (its total deficit in nat), and the
second-worst word's gap per frame.
"""

import argparse
from dataclasses import dataclass
import json
import math
from pathlib import Path
import sys

from binaural_ssl.benchmarks.asr_table import (
    acceptance, calibrate, CONDITIONS, rendering_evidence)
from binaural_ssl.errors import AuditionError, DataFormatError
from binaural_ssl.speech.verify import worst_gap, worst_scaled_gap

KEY = 'docks_fsg'
RECORD_KEYS = ('text', 'voice', 'in_domain')
RENDERING_KEYS = (KEY, f'{KEY}_norm_distance', 'grammar_complete', 'segment_gaps')


def second_worst_gap(segment_gaps) -> float:
    """Return the second-lowest segment gap per frame (the only one's gap; -inf if none)."""
    gaps = sorted(float(g) for g, _ in segment_gaps)
    return gaps[min(1, len(gaps) - 1)] if gaps else -math.inf


RULES = {
    'worst word, gap per frame (earlier rule)': lambda s: worst_gap(s, 'per_frame'),
    'worst word, gap x sqrt(frames) (default)': lambda s: worst_gap(s, 'sqrt_frames'),
    'worst word, gap x frames^0.75': lambda s: worst_scaled_gap(s, 0.75),
    'worst word, gap x frames': lambda s: worst_scaled_gap(s, 1.0),
    'second-worst word, gap per frame': second_worst_gap,
}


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


def rule_evidence(records: list[dict], score) -> list[tuple]:
    """
    Return ``calibrate``'s evidence of the ``docks_fsg`` renderings with the gap by ``score``.

    ``score`` maps a rendering's ``(gap, frames)`` segments to its verification score
    (``asr_table.rendering_evidence``: -1e6 where it is not finite or the grammar path is
    partial).
    """
    return rendering_evidence(records, KEY, score)


def counts(evidence: list[tuple], max_distance: float, min_score: float) -> Counts:
    """Count false accepts and rejected correct matches at one setting (``acceptance``)."""
    rows = acceptance(evidence, max_distance, min_score)
    return Counts(sum(1 for i, _, a in rows if not i and a), sum(1 for i, _, _ in rows if not i),
                  sum(1 for i, ok, a in rows if i and ok and not a),
                  sum(1 for i, ok, _ in rows if i and ok))


def evaluate_rule(train: list[dict], evaluation: list[dict], score) -> RuleResult:
    """Calibrate ``score``'s thresholds on ``train``; count on train, held-out voices, eval."""
    # Evidence is per rendering, so each voice's is built once and the folds join them.
    by_voice = {voice: rule_evidence([r for r in train if r['voice'] == voice], score)
                for voice in sorted({r['voice'] for r in train})}
    train_evidence = [e for evidence in by_voice.values() for e in evidence]
    max_distance, min_score = calibrate(train_evidence)
    held_out = Counts()
    for voice, evidence in by_voice.items():
        fold = calibrate([e for other, ev in by_voice.items() if other != voice for e in ev])
        held_out += counts(evidence, *fold)
    return RuleResult(max_distance, min_score,
                      counts(train_evidence, max_distance, min_score), held_out,
                      counts(rule_evidence(evaluation, score), max_distance, min_score))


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


def table(train: list[dict], evaluation: list[dict]) -> list[str]:
    """Return the markdown table's lines, one row a rule of ``RULES``."""
    lines = ['| rule | thresholds (distance / score) | train FAR / FRR(ok) % | '
             'held-out train voice FAR / FRR(ok) % | eval FAR / FRR(ok) % |',
             '|---|---|---|---|---|']
    for name, score in RULES.items():
        r = evaluate_rule(train, evaluation, score)
        lines.append(f'| {name} | {r.max_distance:.3f} / {r.min_score:.2f} | '
                     f'{r.train.text()} | {r.held_out.text()} | {r.evaluation.text()} |')
    return lines


def main(argv: list[str] | None = None) -> int:
    """Print the table of ``RULES``; return 0 (1 on a user error, with a one-line message)."""
    parser = argparse.ArgumentParser(
        prog='python -m binaural_ssl.benchmarks.rejection_rules',
        description='Compare rejection rules of the grammar-hypothesis mode on the records of '
                    'benchmark asr --full --json FULL.json.')
    parser.add_argument('records', metavar='FULL.json', help='benchmark asr --json file')
    args = parser.parse_args(argv)
    try:
        train, evaluation = load_records(args.records)
    except AuditionError as exc:
        print(f'rejection_rules: error: {exc}', file=sys.stderr)
        return 1
    print('\n'.join(table(train, evaluation)))
    return 0


if __name__ == '__main__':
    sys.exit(main())
