"""Rejection-rule study on hand-made benchmark asr records (calibration and rates by hand)."""

import json

from binaural_ssl.lab.benchmarks import rejection_rules
from binaural_ssl.lab.benchmarks.rejection_rules import Counts, evaluate_rule, RULES
from binaural_ssl.speech.calibration import Evidence


def _record(voice, in_domain, ok, distance, segments, complete=True):
    text = 'go to the kitchen' if in_domain else 'the weather is nice'
    rendering = {'docks_fsg': text if ok else 'go to the door',
                 'docks_fsg_norm_distance': distance, 'grammar_complete': complete,
                 'segment_gaps': segments}
    # Both conditions alike: every count below is doubled.
    return {'text': text, 'voice': voice, 'in_domain': in_domain,
            'clean': dict(rendering), 'binaural': dict(rendering)}


# Scores of the 'gap x frames' rule (min of gap * frames) in the comments.
TRAIN = [
    _record('a', True, True, 0.10, [[-0.5, 10], [-1.0, 4]]),    # -5
    _record('a', True, True, 0.20, [[-0.2, 20]]),               # -4
    _record('a', False, False, 0.15, [[-1.0, 10]]),             # -10
    _record('a', False, False, 0.15, [[-0.1, 10]]),             # -1
    _record('b', True, True, 0.30, [[-0.3, 10]]),               # -3
    _record('b', True, False, 0.50, [[-2.0, 10]]),              # wrong match: no FRR(ok)
    _record('b', False, False, 0.40, [[0.0, 10]]),              # 0, too far
    _record('b', False, False, 0.10, [[0.0, 10]], complete=False),  # partial grammar path
]
EVAL = [
    _record('e', True, True, 0.25, [[-0.4, 16]]),               # -6.4: rejected
    _record('e', True, True, 0.05, [[-0.1, 9]]),                # -0.9
    _record('e', False, False, 0.20, [[-0.2, 16]]),             # -3.2: false accept
    _record('e', False, False, 0.20, [[-1.0, 9]]),              # -9
]


def test_frames_rule_by_hand():
    result = evaluate_rule(TRAIN, EVAL, RULES['worst word, gap x frames'])
    # All train voices: 6 correct in-domain renderings, FRR(ok) <= 5 % rejects none of them:
    # max distance 0.30 (the farthest, b's), min score -5 (the lowest, a's first); only the
    # out-of-domain -1 is then accepted (both conditions: 2 of 8).
    assert (result.max_distance, result.min_score) == (0.30, -5.0)
    assert result.train == Counts(2, 8, 0, 6)
    # b held out, calibrated on a: (0.20, -5), b's correct 0.30 is rejected (2 of 2), nothing
    # of b's out-of-domain accepted. a held out, calibrated on b: (0.30, -20) (lowest gap of
    # the grid with no false accept), all of a accepted: 4 of 4 false accepts.
    assert result.held_out == Counts(4, 8, 2, 6)
    assert result.evaluation == Counts(2, 4, 2, 4)


def test_per_frame_rule_differs_on_eval():
    # Per frame the lowest correct train gap is -1.0 and the out-of-domain -1.0 and -0.1 are
    # accepted at it; ties in FAR go to the smallest gap of the grid with the same FAR: -2.0
    # (b's wrong match). The eval in-domain -0.4 passes: no correct one rejected.
    result = evaluate_rule(TRAIN, EVAL, RULES['worst word, gap per frame (earlier rule)'])
    assert (result.max_distance, result.min_score) == (0.30, -2.0)
    assert result.train == Counts(4, 8, 0, 6)
    assert result.evaluation.rejected_ok == 0


def test_second_worst_gap():
    assert rejection_rules.second_worst_gap([(-3.0, 10), (-1.0, 5), (-2.0, 8)]) == -2.0
    assert rejection_rules.second_worst_gap([(-3.0, 10)]) == -3.0


def test_main_prints_table(tmp_path, capsys):
    path = tmp_path / 'records.json'
    path.write_text(json.dumps({'eval': EVAL, 'calibration': TRAIN}), encoding='utf-8')
    assert rejection_rules.main([str(path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    # The table, a blank line, the bound's header and one line per score (no margins stored).
    assert len(lines) == 2 + len(RULES) + 4 and lines[2 + len(RULES)] == ''
    assert lines[-2].startswith('  worst word, gap x sqrt(frames): ')
    assert lines[-1].startswith('  worst word against the others: ')
    row = '| worst word, gap x frames | 0.300 / -5.00 | 25.0 / 0.0 | 50.0 / 33.3 | 50.0 / 50.0 |'
    assert row in lines


def test_bad_files_exit_1_with_one_line(tmp_path, capsys):
    no_eval = tmp_path / 'no_eval.json'
    no_eval.write_text(json.dumps({'eval': [], 'calibration': TRAIN}), encoding='utf-8')
    not_benchmark = tmp_path / 'list.json'
    not_benchmark.write_text('[1, 2]', encoding='utf-8')
    for path in (tmp_path / 'missing.json', not_benchmark, no_eval):
        assert rejection_rules.main([str(path)]) == 1
        err = capsys.readouterr().err
        assert err.startswith('rejection_rules: error: ') and err.count('\n') == 1


def _with_margins(records, margins):
    """Return copies of records whose renderings carry the given N-best margins."""
    return [{**r, **{c: {**r[c], 'nbest_margin': m} for c in ('clean', 'binaural')}}
            for r, m in zip(records, margins)]


def test_margin_row_rejects_what_the_gap_accepts(tmp_path, capsys):
    # TRAIN's out-of-domain -1 (a's 4th record) is accepted by every gap rule; a margin below
    # all the in-domain ones removes it. Both eval out-of-domain ones have low margins.
    train = _with_margins(TRAIN, [2.0, 1.5, 0.0, -4.0, 1.0, 0.5, 0.0, 0.0])
    evaluation = _with_margins(EVAL, [1.0, 2.0, -5.0, -6.0])
    default_rule = rejection_rules.MARGIN_RULES[-1][1]
    result = evaluate_rule(train, evaluation, default_rule, with_margin=True)
    assert result.min_margin is not None and -4.0 < result.min_margin <= 1.0
    assert result.train.false_accepts == 0 and result.train.rejected_ok == 0
    assert result.evaluation.false_accepts == 0
    path = tmp_path / 'records.json'
    path.write_text(json.dumps({'eval': evaluation, 'calibration': train}), encoding='utf-8')
    assert rejection_rules.main([str(path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    # Two margin rows; the bound of each margin rule without and with its margin.
    assert len(lines) == 2 + len(RULES) + 2 + 2 + 4
    assert lines[2 + len(RULES)].startswith('| worst word, gap x sqrt(frames) + N-best margin '
                                            '(previous default) |')
    assert lines[3 + len(RULES)].startswith('| worst word against the others + N-best margin '
                                            '(default) |')
    assert lines[-1].startswith('  worst word against the others + N-best margin (default): ')


def test_lowest_far_by_hand():
    # Two in-domain (gaps 1, 3) and two out-of-domain (gaps 2, 4) at one distance: at FRR 0
    # the lowest gap must stay (both out-of-domain accepted); rejecting one in-domain (FRR
    # 50 %) lets a min score of 3 drop the out-of-domain 2 (FAR 50 %). Margins separate the
    # out-of-domain 4 as well.
    evidence = [Evidence(*e) for e in [(True, True, 0.1, 1.0), (True, True, 0.1, 3.0),
                                       (False, False, 0.1, 2.0), (False, False, 0.1, 4.0)]]
    margins = [1.0, 1.0, 2.0, -1.0]
    assert rejection_rules.lowest_far(evidence, margins, (0.0, 50.0)) == [100.0, 50.0]
    assert rejection_rules.lowest_far(evidence, margins, (0.0, 50.0),
                                      with_margin=True) == [50.0, 0.0]
