"""The ASR benchmark's tables: stored decodes re-decided by the pipeline's rule; --pure-docks."""

import json

from binaural_ssl.lab.benchmarks.asr_table import (free_as_room_records, record_gap,
                                                   rejection_rates, rendering_evidence,
                                                   room_calibrate, room_decisions, room_summary,
                                                   whisper_margin_evidence)
from binaural_ssl.speech.calibration import (calibrate, calibrate_to_targets, Evidence,
                                             evidence_rates, NO_REJECTION, Thresholds)
from binaural_ssl.speech.pipeline import SpeechPipeline
import numpy as np
import pytest
from speech_test_utils import DOMAIN, FixedEngine


@pytest.fixture(scope='module')
def pipeline():
    """Give a grammar-hypothesis pipeline on the small domain (no real decoding used)."""
    return SpeechPipeline(DOMAIN, engine=FixedEngine(['pick up the bread cup']))


def _record(text, in_domain, hyps, grammar, gap):
    # One 1-frame segment: both gap rules score it as ``gap``.
    return {'text': text, 'voice': 'v', 'in_domain': in_domain, 'detected': True,
            'result': {'hypotheses': hyps, 'grammar_sentence': grammar,
                       'verification_gap': gap, 'segment_gaps': [[gap, 1]], 'sentence': None,
                       'candidate': None}}


def test_room_decisions_summary_and_calibration(pipeline):
    """Re-deciding stored decodes gives SER/FAR; calibration keeps FRR(ok) <= 5 %."""
    records = [_record('turn left', True, ['turn left'], 'turn left', 10.0),
               _record('turn right', True, ['turn bright'], 'turn right', 2.0),
               _record('what is on the chair', True, ['what is'], 'the cup is on the chair',
                       9.0),
               _record('turn the light on', False, ['turn the lift'], 'turn left', 1.0),
               _record('what is in the fridge', False, ['what is on the chair'], 'what is on',
                       15.0),
               {'text': 'turn left', 'voice': 'v', 'in_domain': True, 'detected': False,
                'result': None}]
    summary = room_summary(room_decisions(records, pipeline=pipeline, thresholds=NO_REJECTION))
    assert summary['n_in'] == 4 and summary['n_ood'] == 2
    assert summary['ser'] == pytest.approx(50.0) and summary['far'] == pytest.approx(100.0)
    max_d, min_g = room_calibrate(records, pipeline=pipeline, grammar_hypothesis=True)
    tuned = room_summary(room_decisions(records, pipeline=pipeline,
                                        thresholds=Thresholds(max_d, min_g)))
    assert tuned['correct'] == pytest.approx(50.0)  # both right choices still accepted
    assert tuned['far'] == pytest.approx(0.0)  # partial grammar + low gap rejected


def _free_record(pipeline, text, in_domain, nbest, grammar, gap):
    """Return a free-field benchmark record with the same decodes in both conditions."""
    complete = pipeline.is_domain_sentence(grammar)
    decision = pipeline.decide(nbest, grammar_sentence=grammar, grammar_hypothesis=True,
                               thresholds=NO_REJECTION)
    condition = {'detected': True, 'nbest': nbest, 'phones': [], 'gap': gap,
                 'segment_gaps': [[gap, 1]],
                 'grammar_complete': complete, 'docks_fsg': decision.candidate,
                 'docks_fsg_norm_distance': decision.normalized_distance}
    return {'text': text, 'voice': 'v', 'in_domain': in_domain,
            'clean': condition, 'binaural': dict(condition)}


def test_free_and_room_sweeps_are_one_rule():
    """The free-field sweep and the room sweep give one answer on the same decodes."""
    pipeline = SpeechPipeline(DOMAIN, engine=FixedEngine([]))
    records = [_free_record(pipeline, 'turn left', True, ['turn left'], 'turn left', -1.0),
               _free_record(pipeline, 'turn right', True, ['turn bright'], 'turn right', -2.0),
               _free_record(pipeline, 'the cup is on the chair', True, ['cup is on a chair'],
                            'the cup is on the chair', -3.0),
               _free_record(pipeline, 'turn the light on', False, ['turn the lift'],
                            'turn left', -2.5),
               _free_record(pipeline, 'what is in the fridge', False, ['what is on the chair'],
                            'what is on', 5.0),   # a partial grammar path, high gap
               _free_record(pipeline, 'pick up the pen', False, ['pick up the pen'],
                            'pick up the red cup', -8.0)]
    free = calibrate(rendering_evidence(records, 'docks_fsg'))
    room = room_calibrate(free_as_room_records(records), pipeline=pipeline,
                          grammar_hypothesis=True)
    assert free == room
    # The partial path is at distance 0 from its DOCKS choice: only the gap test rejects it,
    # at the lowest gap above -1e6.
    assert free == (pytest.approx(0.2143), -8.0)
    assert rejection_rates(records, *free, key='docks_fsg') == (0.0, 0.0, 0.0)
    # The partial grammar path fails at any gap, its high gap notwithstanding.
    assert rejection_rates(records[4:5], 1.0, -1e5, key='docks_fsg')[0] == 0.0
    assert rejection_rates(records[4:5], 1.0, None, key='docks_fsg')[0] == 100.0


def test_benchmark_scores_each_system_by_its_gap_rule():
    """docks_fsg evidence uses the relative rule, pure DOCKS the per-frame gap, from segments."""
    condition = {'docks10p': 'turn left', 'docks10p_norm_distance': 0.1,
                 'docks_fsg': 'turn left', 'docks_fsg_norm_distance': 0.1,
                 'gap': -4.0, 'segment_gaps': [[-4.0, 16], [-1.0, 40]], 'grammar_complete': True}
    records = [{'text': 'turn left', 'in_domain': True, 'clean': condition,
                'binaural': dict(condition)}]
    # (-4 - -1) * sqrt(16): the worst word against the other one.
    assert rendering_evidence(records, 'docks_fsg')[0][3] == pytest.approx(-12.0)
    assert rendering_evidence(records, 'docks_fsg', 'sqrt_frames')[0][3] == pytest.approx(-16.0)
    assert rendering_evidence(records, 'docks10p')[0][3] == pytest.approx(-4.0)
    assert rendering_evidence(records, 'docks_fsg', 'per_frame')[0][3] == pytest.approx(-4.0)
    assert record_gap([[-np.inf, 20], [1.0, 9]], 'sqrt_frames') == -1e6
    assert record_gap([], 'per_frame') == -1e6


def test_cli_pure_docks_switch(tmp_path, capsys):
    """`recognize --pure-docks` reports the N-best's own DOCKS choice as the candidate."""
    from binaural_ssl.audio import write_wav
    from binaural_ssl.cli import main as cli_main
    from binaural_ssl.lab.sim.tts import load_utterance, shipped_utterances

    shipped = {(u.voice, u.text): u for u in shipped_utterances()}
    mono, rate = load_utterance(shipped[('flite_slt', 'pick up the green cup')])
    pad = np.zeros(rate // 2, np.float32)
    mono = 0.5 * np.concatenate([pad, mono, pad])
    path = tmp_path / 'one.wav'
    write_wav(path, np.stack([mono, 0.8 * mono], axis=1), rate)
    rows = {}
    for flag in ('', '--pure-docks', '--grammar-hypothesis'):
        assert cli_main(['recognize', str(path), '--json'] + ([flag] if flag else [])) == 0
        rows[flag] = json.loads(capsys.readouterr().out.strip().splitlines()[0])
    assert rows['--pure-docks']['candidate'] == rows['--pure-docks']['docks_candidate']
    # Whisper's default is pure DOCKS with the phone loop: the grammar is never decoded.
    assert rows['']['sentence'] == 'pick up the green cup'
    assert rows['']['grammar_sentence'] is None and rows['']['phones']
    assert rows['--grammar-hypothesis']['grammar_sentence'] == 'pick up the green cup'
    assert rows['--grammar-hypothesis']['sentence'] == 'pick up the green cup'


def test_calibration_centred_in_the_targets_spends_the_frr_budget_less():
    """Lowest FAR takes a threshold at the out-of-domain edge; the centred one leaves room."""
    evidence = ([Evidence(True, True, 0.1, 0.0)] * 18
                + [Evidence(True, True, 0.3, 0.0), Evidence(True, True, 0.35, 0.0)]
                + [Evidence(False, False, 0.32, 0.0)] + [Evidence(False, False, 0.8, 0.0)] * 19)
    assert calibrate(evidence, use_gap=False) == (0.3, None)
    max_d, min_g = calibrate_to_targets(evidence)
    assert max_d == 0.35 and min_g == 0.0
    assert evidence_rates(evidence, max_d, min_g) == (5.0, 0.0, 0.0)
    assert evidence_rates(evidence, 0.3, None) == (0.0, 5.0, 5.0)
    # A margin test separates what the distance cannot.
    evidence[20] = Evidence(False, False, 0.32, -5.0)
    assert calibrate_to_targets(evidence) == (0.35, 0.0)
    assert evidence_rates(evidence, 0.35, 0.0)[:2] == (0.0, 0.0)
    record = {'text': 'turn left', 'in_domain': True,
              'clean': {'wh_docks10p': 'turn left', 'wh_docks10p_norm_distance': 0.1,
                        'wh_margin': -0.2},
              'binaural': {'wh_docks10p': 'turn right', 'wh_docks10p_norm_distance': 0.4,
                           'wh_margin': -1e6}}
    assert whisper_margin_evidence([record]) == [(True, True, 0.1, -0.2),
                                                 (True, False, 0.4, -1e6)]
