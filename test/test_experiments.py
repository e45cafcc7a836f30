"""Tests of the paper's experiments, the SSL benchmark's scoring and their command lines."""

import csv
import math

from binaural_ssl.cli import main
from binaural_ssl.errors import DataFormatError, ParameterError
from binaural_ssl.lab.benchmarks.ssl_benchmark import score_rows, speech_windows
from binaural_ssl.lab.experiments import dynamic_ssl, listening_angle
from binaural_ssl.lab.experiments.common import model_training_material, read_manifest
import numpy as np
import pytest


def _row(kind, truth, estimate, flagged=False):
    """Build one scored window."""
    return {'kind': kind, 'truth_deg': truth, 'estimate_deg': estimate, 'flagged': flagged}


def test_score_rows_matches_a_hand_computation():
    """Accuracy counts misses as wrong; MAE skips them; rear confusion = estimate in front."""
    rows = [_row('grid', 0.0, 2.0), _row('grid', 45.0, 60.0), _row('grid', -90.0, float('nan')),
            _row('offgrid', 23.0, 20.0), _row('rear', 150.0, 30.0),
            _row('rear', -120.0, -118.0, True)]
    s = score_rows(rows)
    assert s['acc_grid'] == pytest.approx(1 / 3)
    assert s['acc_front'] == pytest.approx(2 / 4)
    assert s['mae_front'] == pytest.approx((2 + 15 + 3) / 3)
    assert s['mae_30'] == pytest.approx((2 + 3) / 2)
    assert s['fb_confusion'] == pytest.approx(0.5)
    assert s['fb_flagged'] == pytest.approx(0.5)
    assert s['rear_mae_folded'] == pytest.approx((0 + 2) / 2)
    assert s['coverage'] == pytest.approx(5 / 6)


def test_score_rows_gives_the_signed_error_of_each_off_grid_angle_within_40_deg():
    """Per off-grid angle: the mean of estimate - truth over windows with an estimate."""
    rows = [_row('offgrid', 23.0, 27.0), _row('offgrid', 23.0, 25.0),
            _row('offgrid', 23.0, float('nan')), _row('offgrid', -8.0, -9.0),
            _row('offgrid', 52.0, 40.0), _row('grid', 15.0, 20.0)]
    bias = score_rows(rows)['offgrid_bias_40']
    assert list(bias) == [-8.0, 23.0]            # 52 deg is beyond 40, 15 deg is on the grid
    assert bias[23.0] == pytest.approx(3.0)
    assert bias[-8.0] == pytest.approx(-1.0)


def test_score_rows_wraps_errors_across_180():
    """An estimate of -179 for a talker at 179 is 2 deg off, not 358."""
    s = score_rows([_row('offgrid', 179.0, -179.0)])
    assert s['mae_front'] == pytest.approx(2.0)


def test_speech_windows_follow_the_dry_source():
    """Windows over the talker hold speech; windows over the silence after it do not."""
    mono = np.concatenate([np.ones(16000, np.float32) * 0.1, np.zeros(16000, np.float32)])
    marks = speech_windows(mono, source_rate_hz=16000, sample_rate_hz=16000, n_frames=32000,
                           window_frames=8000, hop_frames=4000)
    assert marks[8000] and marks[16000]
    assert not marks[32000] and not marks[28000]


def test_model_training_material_reads_nested_metadata():
    """Training voices and sentences are found at the top level or under 'training'."""
    voices, sentences = model_training_material(
        {'training': {'voices': ['kal', 'slt'], 'sentences': ['Pick up the RED cup.']}})
    assert voices == {'kal', 'slt'}
    assert sentences == {'pick up the red cup'}
    assert model_training_material(None) == (set(), set())


def _la_rows(ser_by_channel_theta):
    """Build listening-angle rows: {channel: {theta: [correct per repetition]}}."""
    rows = []
    for channel, by_theta in ser_by_channel_theta.items():
        for theta, outcomes in by_theta.items():
            for rep, correct in enumerate(outcomes):
                rows.append({'condition': 'soundman', 'repetition': rep, 'channel': channel,
                             'theta_lspk_deg': theta, 'correct': correct,
                             'phoneme_distance': 0 if correct else 6})
    return rows


def test_listening_angle_summary_finds_delta_best_and_the_ratio():
    """The louder ear's best angle, its SER ratio to the average and the folded offset."""
    thetas = (45.0, 90.0, 135.0)
    data = {
        'left': {45.0: [False, False], 90.0: [True, False], 135.0: [True, True]},
        'right': {45.0: [True, True], 90.0: [True, False], 135.0: [False, False]},
        'mix': {45.0: [True, False], 90.0: [True, False], 135.0: [True, False]},
        'louder': {45.0: [True, True], 90.0: [True, False], 135.0: [True, False]},
    }
    summary = listening_angle.summarize(_la_rows(data))
    cond = summary['conditions']['soundman']
    assert cond['thetas_deg'] == list(thetas)
    assert cond['curves']['louder']['ser'] == [0.0, 0.5, 0.5]
    assert cond['curves']['left']['ser_std'] == [0.0, 0.5, 0.0]
    assert cond['delta_best_theta_deg'] == 45.0
    assert cond['ser_ratio_louder_over_average'] == pytest.approx(0.0)
    assert cond['listening_offset_deg'] == 45.0
    assert cond['curves']['mix']['distance'] == [3.0, 3.0, 3.0]


def test_dynamic_summary_counts_iterations_to_converge():
    """Convergence = the first iteration from which the head faces the talker for good."""
    its, trials = [], []
    for trial, diffs in enumerate(([45.0, 20.0, 5.0, 2.0, 1.0], [0.0, 0.0, 0.0])):
        for k, diff in enumerate(diffs, start=1):
            its.append({'condition': 'icub', 'trial': trial, 'delta_start_deg': diffs[0],
                        'iteration': k, 'ssl_error_deg': diff / 10.0, 'delta_diff_deg': diff})
        conv = next(k for k in range(len(diffs)) if all(d <= 7.5 for d in diffs[k:]))
        trials.append({'condition': 'icub', 'trial': trial, 'delta_start_deg': diffs[0],
                       'iterations_to_converge': conv})
    cond = dynamic_ssl.summarize(its, trials, max_iterations=5)['conditions']['icub']
    assert cond['delta_start_curves']['45'][:3] == pytest.approx([4.5, 2.0, 0.5])
    assert cond['iterations_to_converge_median'] == pytest.approx(1.0)
    assert cond['share_converged_within_3'] == 1.0
    assert cond['accumulated_by_delta_diff']['45']['n'] == 1
    assert math.isfinite(cond['mean_curve_deg'][0])


def test_plans_validate_their_ranges():
    """Out-of-range sizes and unknown conditions are parameter errors naming the bound."""
    with pytest.raises(ParameterError, match='between 1 and 20'):
        listening_angle.make_plan(quick=True, repetitions=50)
    with pytest.raises(ParameterError, match='unknown condition'):
        dynamic_ssl.make_plan(quick=True, conditions=['mars'])
    plan = dynamic_ssl.make_plan(quick=False)
    assert plan.necks_deg == (45.0, 60.0, 75.0, 90.0, 105.0, 120.0, 135.0)
    assert len(plan.speakers_deg) == 13


def test_recordings_manifest_errors(tmp_path):
    """A recordings folder without a usable manifest gives one clear DataFormatError."""
    with pytest.raises(DataFormatError, match='no manifest.csv'):
        read_manifest(tmp_path, ('sentence',))
    (tmp_path / 'manifest.csv').write_text('file,theta_deg\na.wav,45\n')
    with pytest.raises(DataFormatError, match='missing column'):
        read_manifest(tmp_path, ('sentence',))
    (tmp_path / 'manifest.csv').write_text('file,theta_deg,sentence\na.wav,45,stop\n')
    with pytest.raises(DataFormatError, match="no such file 'a.wav'"):
        read_manifest(tmp_path, ('sentence',))


def test_command_line_errors_are_one_line(tmp_path, capsys):
    """Bad arguments exit 1 with one line on stderr and no traceback."""
    assert main(['benchmark', 'ssl', '--utterances', '0']) == 1
    assert main(['experiment', 'dynamic-ssl', '--recordings', str(tmp_path)]) == 1
    assert main(['experiment', 'listening-angle', '--recordings', str(tmp_path / 'x')]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and 'Traceback' not in ''.join(err)
    assert 'between 1 and 50' in err[0]
    assert 'closed loop' in err[1]
    assert 'no such recordings folder' in err[2]


def test_experiments_smoke(tmp_path, capsys):
    """Both experiments run end to end in smoke mode and write CSV, JSON and a PNG figure."""
    pytest.importorskip('binaural_ssl.lab.sim.streaming')
    pytest.importorskip('binaural_ssl.speech.pipeline')
    localization = pytest.importorskip('binaural_ssl.localization')
    if not hasattr(localization, 'Localizer'):
        pytest.skip('the Localizer has not landed')
    la_dir, dyn_dir = tmp_path / 'la', tmp_path / 'dyn'
    assert main(['experiment', 'listening-angle', '--smoke', '--out', str(la_dir)]) == 0
    assert main(['experiment', 'dynamic-ssl', '--smoke', '--out', str(dyn_dir)]) == 0
    out = capsys.readouterr().out
    assert 'listening_offset_deg:' in out
    assert 'iterations to converge' in out
    with (la_dir / 'trials.csv').open() as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 3 * 4  # 3 angles x 4 channels, 1 sentence
    assert {r['channel'] for r in rows} == {'left', 'right', 'mix', 'louder'}
    with (dyn_dir / 'trials.csv').open() as handle:
        trials = list(csv.DictReader(handle))
    assert len(trials) == 3
    for figure in (la_dir / 'listening_angle.png', dyn_dir / 'dynamic_ssl.png'):
        assert figure.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
