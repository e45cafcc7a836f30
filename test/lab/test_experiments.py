"""Tests of the paper's experiments, the SSL benchmark's scoring and their command lines."""

import csv
import math

from binaural_ssl.cli import main
from binaural_ssl.errors import DataFormatError, ParameterError
from binaural_ssl.lab import stats
from binaural_ssl.lab.benchmarks.ssl_benchmark import score_rows, speech_windows
from binaural_ssl.lab.experiments import dynamic_ssl, ear_policy, listening_angle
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


def _la_rows(errors_by_channel, thetas, *, recognizer='default', condition='soundman'):
    """Build listening-angle rows from ``{channel: (units, angles) bool errors}``."""
    rows = []
    for channel, errors in errors_by_channel.items():
        for unit, unit_errors in enumerate(errors):
            for theta, error in zip(thetas, unit_errors):
                rows.append({'condition': condition, 'recognizer': recognizer,
                             'utterance': unit, 'channel': channel, 'theta_lspk_deg': theta,
                             'correct': not error, 'false_accept': False,
                             'phoneme_distance': 6 if error else 0})
    return rows


def test_listening_angle_finds_delta_best_with_its_interval_and_the_ratio():
    """A clear optimum: its interval is the one offset, the louder/average ratio there is 0."""
    thetas = (0.0, 45.0, 90.0, 135.0, 180.0)        # offsets 90, 45, 0, 45, 90
    units = 20
    half = np.arange(units) % 2 == 0
    louder = np.stack([half, np.zeros(units, bool), half, np.zeros(units, bool), half], axis=1)
    mix = np.stack([half, half, half, half, half], axis=1)
    data = {'left': mix, 'right': mix, 'mix': mix, 'louder': louder}
    summary = listening_angle.summarize(_la_rows(data, thetas))
    result = summary['results']['default/soundman']
    assert result['curves']['louder']['ser'] == [0.5, 0.0, 0.5, 0.0, 0.5]
    assert result['curves']['louder']['ser_low'][1] == 0.0
    low, high = result['curves']['mix']['ser_low'][0], result['curves']['mix']['ser_high'][0]
    assert 0.2 < low < 0.5 < high < 0.8
    assert result['delta_best_offset_deg'] == 45.0
    assert result['delta_best_interval_deg'] == [45.0, 45.0]
    assert result['ser_ratio_louder_over_average'] == pytest.approx(0.0)
    # Off the nose: louder 0.25 (offset 45: 0, offset 90: 0.5) against the average's 0.5.
    assert result['ser_ratio_off_nose'] == pytest.approx(0.5)
    assert summary['offsets']['default']['offset_deg'] == 45.0
    assert summary['listening_offset_deg'] == 45.0


def test_listening_offset_stays_50_while_the_interval_holds_it():
    """Offsets 45 and 60 equally good: the interval spans both and the shipped 50 stays."""
    thetas = (30.0, 45.0, 90.0, 135.0, 150.0)       # offsets 60, 45, 0, 45, 60
    rng = np.random.default_rng(3)
    errors = rng.random((40, 5)) < 0.2
    errors[:, 2] = True                              # the nose is worst
    data = {c: errors for c in ('left', 'right', 'mix', 'louder')}
    rows = _la_rows(data, thetas) + _la_rows(data, thetas, condition='icub')
    summary = listening_angle.summarize(rows)
    pooled = summary['offsets']['default']
    assert pooled['heads'] == ['soundman', 'icub']
    assert pooled['low_deg'] == 45.0 and pooled['high_deg'] == 60.0
    assert summary['listening_offset_deg'] == 50.0


def test_unit_picks_keep_each_group_size():
    """A stratified bootstrap resamples within each head and keeps its number of units."""
    groups = np.array(['a'] * 3 + ['b'] * 5)
    picks = stats.unit_picks(groups, np.random.default_rng(0), resamples=50)
    assert picks.shape == (50, 8)
    assert set(picks[:, :3].ravel()) <= {0, 1, 2}
    assert set(picks[:, 3:].ravel()) <= {3, 4, 5, 6, 7}
    value, low, high = stats.estimate_interval([0.0, 1.0] * 20, np.random.default_rng(0))
    assert value == 0.5 and 0.3 < low < 0.5 < high < 0.7


def test_cluster_picks_resample_the_clusters_then_their_units():
    """Two-stage picks: whole clusters drawn with replacement, then units within each."""
    clusters = np.array([0] * 4 + [1] * 4 + [2] * 4)
    picks = stats.cluster_picks(clusters, np.random.default_rng(0), resamples=300)
    assert len(picks) == 300 and all(p.size == 12 for p in picks)
    # Each block of 4 comes from one cluster; some resamples repeat a cluster.
    blocks = [{int(clusters[i]) for i in p[k:k + 4]} for p in picks for k in (0, 4, 8)]
    assert all(len(b) == 1 for b in blocks)
    assert any(len({min(b) for b in blocks[3 * n:3 * n + 3]}) < 3 for n in range(300))
    # Clusters that differ while their units agree: the one-stage (stratified) interval is a
    # point, the two-stage interval covers the draw of the clusters.
    values = np.repeat([0.0, 0.5, 1.0], 4)
    one_stage = values[stats.unit_picks(clusters, np.random.default_rng(1))].mean(axis=1)
    assert stats.interval(one_stage) == (0.5, 0.5)
    two_stage = [values[p].mean() for p in stats.cluster_picks(clusters,
                                                               np.random.default_rng(1))]
    low, high = stats.interval(two_stage)
    assert low <= 1.0 / 6.0 and high >= 5.0 / 6.0
    # One cluster: a plain bootstrap of its units (spread from the units alone).
    single = [np.mean(np.array([0.0, 1.0] * 20)[p])
              for p in stats.cluster_picks(np.zeros(40), np.random.default_rng(0))]
    assert 0.3 < stats.interval(single)[0] < 0.5 < stats.interval(single)[1] < 0.7


def _policy_rows(name, correct, *, facing=None):
    return [{'policy': name, 'utterance': k, 'position': k // 2,
             'correct': ok, 'false_accept': not ok and k % 3 == 0,
             'rejected': not ok and k % 3 != 0, 'answer_latency_s': 1.0 + 0.1 * k if ok else None,
             'iterations_to_lock': 2 if facing else None,
             **({'facing_errors_deg': facing, 'localization_errors_deg': [1.0] * len(facing)}
                if facing else {})}
            for k, ok in enumerate(correct)]


def test_ear_policy_summary_pairs_utterances_and_counts_convergence():
    """Right, false accepts, rejections per policy; the paired gain; Fig. 10 over DDS."""
    base = [True, False] * 10
    better = [True] * 20
    rows = (_policy_rows('still-mix', base)
            + _policy_rows('track', better, facing=[40.0, 20.0])
            + _policy_rows('listen', better, facing=[40.0, 5.0]))
    summary = ear_policy.summarize(rows)
    mix, track = summary['policies']['still-mix'], summary['policies']['track']
    assert mix['correct'][0] == 0.5 and track['correct'][0] == 1.0
    assert mix['false_accept'][0] + mix['rejected'][0] == pytest.approx(0.5)
    gain, low, high = track['correct_minus_still_mix']
    assert gain == 0.5 and 0.2 <= low < 0.5 < high <= 0.8
    assert mix['latency_s'][0] == pytest.approx(1.9)     # the ten right ones: 1.0 .. 2.8
    dynamic = summary['dynamic']['track']
    assert dynamic['trials'] == 10                # two utterances per position
    assert dynamic['share_never_facing'] == 1.0   # 40, 20, 40, 20: never within 7.5 deg
    assert dynamic['mean_facing_error_by_iteration_deg'] == [40.0, 20.0, 40.0, 20.0]
    assert dynamic['iterations_to_lock_median'] == 2
    listen = summary['dynamic']['listen']     # 40, 5, 40, 5: facing for good from the 4th
    assert listen['iterations_to_face_median'] == 3 and listen['share_never_facing'] == 0.0
    assert listen['localization_error_once_facing_deg'] == 1.0
    assert 'still-mix' not in summary['dynamic']


def test_ear_policy_summary_pairs_moving_policies_with_the_still_louder_ear():
    """What the turn adds over choosing the ear: moving policies minus still-louder, paired."""
    rows = (_policy_rows('still-mix', [False] * 20)
            + _policy_rows('still-louder', [True, False] * 10)
            + _policy_rows('listen-snr', [True] * 20, facing=[5.0]))
    policies = ear_policy.summarize(rows)['policies']
    gain, low, high = policies['listen-snr']['correct_minus_still_louder']
    assert gain == 0.5 and 0.2 <= low < 0.5 < high <= 0.8
    assert policies['listen-snr']['correct_minus_still_mix'][0] == 1.0
    assert 'correct_minus_still_louder' not in policies['still-louder']
    assert 'correct_minus_still_louder' not in policies['still-mix']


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


def test_ssl_errors_count_only_the_windows_the_controller_can_act_on():
    """A window that saw the neck turn is no iteration; the truth is at the window's yaw."""
    from binaural_ssl.lab.demo.timeline import Timeline, UtteranceSummary

    timeline = Timeline()
    timeline.yaw = [(0.0, 0.0), (1.0, 0.0), (2.0, 60.0), (4.0, 60.0)]     # turns 1 -> 2 s
    # Estimates (head-relative) stamped at window ends: still, turning, still again.
    timeline.ssl = [(0.9, 62.0, 4.0), (1.6, 30.0, 4.0), (3.0, 1.0, 4.0)]
    utterance = UtteranceSummary(start_s=0.0, end_s=4.0, true_sentence='turn left',
                                 recognized=None, status='none', true_azimuth_deg=60.0,
                                 estimated_azimuth_deg=None, iterations_to_lock=None,
                                 lock_time_s=None)
    facing, localization = ear_policy.ssl_errors(timeline, utterance, targets=[0.0])
    assert facing == pytest.approx([60.0, 0.0])
    assert localization == pytest.approx([2.0, 1.0])


@pytest.fixture
def demo_options(monkeypatch):
    """Record the DemoOptions each policy run asks for, instead of running the nodes."""
    from binaural_ssl.lab.demo import run as demo_run
    from binaural_ssl.lab.demo.timeline import Timeline

    seen = []

    def collect(options, **_):
        seen.append(options)
        return demo_run.DemoResult(timeline=Timeline(), summaries=[], cpu={}, failure=None)

    monkeypatch.setattr(demo_run, 'collect_demo', collect)
    return seen


def test_ear_policy_listen_snr_reaches_the_head_controller(tmp_path, demo_options):
    """``listen-snr``: listen mode, the louder ear, ``listening_policy: snr`` on the launch."""
    import io

    from binaural_ssl.lab.demo import run as demo_run
    from binaural_ssl.lab.experiments.common import condition_in_room

    seen = demo_options
    for name in ('listen', 'listen-snr'):
        ear_policy.run_policy(name, out_dir=tmp_path, order=[6], sentences=['go'],
                              per_position=1, condition=condition_in_room('hard', 0.25),
                              listening_offset_deg=50.0, seed=0, log=io.StringIO())
    assert [(o.mode, o.channel, o.listening_policy) for o in seen] == [
        ('listen', 'louder', 'offset'), ('listen', 'louder', 'snr')]
    launcher = demo_run.build_launcher(seen[1], env={}, log=io.StringIO())
    head = next(p for p in launcher.processes if p.name == 'head_controller_node')
    assert 'mode:=listen' in head.cmd and 'listening_policy:=snr' in head.cmd
    with pytest.raises(ParameterError, match='listening policy must be one of offset, snr'):
        demo_run.DemoOptions(listening_policy='loud')


def test_ear_policy_noise_source_reaches_the_room_and_the_oracle_the_snr_policy(
        tmp_path, demo_options):
    """``--noise-source-deg``: the room stands the source; only listen-snr is told where."""
    import io

    from binaural_ssl.lab.demo import run as demo_run
    from binaural_ssl.lab.experiments.common import condition_in_room

    seen = demo_options
    noise = ear_policy.NoiseSource(90.0, 60.0)
    for name in ('listen', 'listen-snr'):
        ear_policy.run_policy(name, out_dir=tmp_path, order=[6], sentences=['go'],
                              per_position=1, condition=condition_in_room('hard', 0.25),
                              listening_offset_deg=50.0, seed=0, log=io.StringIO(), noise=noise)
    for options in seen:
        assert dict(options.room_params)['noise_source_azimuth_deg'] == 90.0
        assert dict(options.room_params)['noise_source_db_spl'] == 60.0
    assert [dict(o.controller_params) for o in seen] == [{}, {'noise_azimuth_deg': 90.0}]
    launcher = demo_run.build_launcher(seen[1], env={}, log=io.StringIO())
    head = next(p for p in launcher.processes if p.name == 'head_controller_node')
    room = next(p for p in launcher.processes if p.name == 'virtual_room_node')
    assert 'noise_azimuth_deg:=90.0' in head.cmd
    assert 'noise_source_azimuth_deg:=90.0' in room.cmd
    with pytest.raises(ParameterError, match='noise-source-deg'):
        ear_policy.NoiseSource(270.0, 60.0)


def test_ear_policy_noise_exclusion_tells_every_moving_policy_the_source(
        tmp_path, demo_options):
    """``--noise-exclusion``: track and listen get it and the source; the still head does not."""
    import io

    from binaural_ssl.lab.experiments.common import condition_in_room

    seen = demo_options
    noise = ear_policy.NoiseSource(90.0, 60.0)
    for name in ('still-louder', 'track', 'listen-snr'):
        ear_policy.run_policy(name, out_dir=tmp_path, order=[6], sentences=['go'],
                              per_position=1, condition=condition_in_room('hard', 0.25),
                              listening_offset_deg=50.0, seed=0, log=io.StringIO(), noise=noise,
                              noise_exclusion_deg=15.0)
    told = {'noise_exclusion_deg': 15.0, 'noise_azimuth_deg': 90.0}
    assert [dict(o.controller_params) for o in seen] == [{}, told, told]


def test_ear_policy_snr_sets_the_fan_or_the_source():
    """``--snr-db``: the fan at speech - S without a source; the source at speech - S with one."""
    import argparse

    parser = argparse.ArgumentParser()
    ear_policy.add_arguments(parser)
    condition, noise = ear_policy.condition_at_snr(parser.parse_args(['--condition', 'icub']), 0.0)
    assert condition.ego_noise_db_spl == condition.speech_db_spl and noise is None
    args = parser.parse_args(['--condition', 'icub', '--noise-source-deg', '90'])
    condition, noise = ear_policy.condition_at_snr(args, 10.0)
    assert condition.ego_noise_db_spl == 60.0                    # the fan as the condition has it
    assert noise.db_spl == condition.speech_db_spl - 10.0 and noise.azimuth_deg == 90.0
    with pytest.raises(ParameterError, match='not with --fan-off'):
        ear_policy.condition_at_snr(parser.parse_args(['--fan-off']), 5.0)


def test_ear_policy_measured_noise_and_the_channel_mask_reach_the_ssl_node(
        tmp_path, demo_options):
    """``--measure-noise``: listen-snr is told nothing, ssl_node measures; the mask passes."""
    import io

    from binaural_ssl.lab.demo import run as demo_run
    from binaural_ssl.lab.experiments.common import condition_in_room

    seen = demo_options
    noise = ear_policy.NoiseSource(90.0, 60.0, oracle=False)
    ssl_params = (('channel_snr_db', 3.0), ('noise_every', ear_policy.NOISE_EVERY))
    ear_policy.run_policy('listen-snr', out_dir=tmp_path, order=[6], sentences=['go'],
                          per_position=1, condition=condition_in_room('hard', 0.25),
                          listening_offset_deg=50.0, seed=0, log=io.StringIO(), noise=noise,
                          ssl_params=ssl_params)
    assert dict(seen[0].controller_params) == {}
    launcher = demo_run.build_launcher(seen[0], env={}, log=io.StringIO())
    ssl = next(p for p in launcher.processes if p.name == 'ssl_node')
    assert 'channel_snr_db:=3.0' in ssl.cmd and 'noise_every:=4' in ssl.cmd
    assert 'measures its direction' in noise.label(65.0)


def test_ear_policy_snr_targets_come_from_the_controller_status():
    """The snr target is where the controller holds the talker; before it, the table's best."""
    from binaural_ssl.lab.demo.timeline import Timeline

    timeline = Timeline()
    timeline.status = [(1.0, {'state': 'acquiring', 'target_deg': 10.0,
                              'talker_world_deg': 30.0}),
                       (2.0, {'state': 'listening', 'target_deg': -25.0,
                              'talker_world_deg': 30.0})]
    best = ear_policy._table_best_deg()
    assert 30.0 <= best <= 90.0
    assert ear_policy.status_targets(timeline, 1.5) == [0.0, best, -best]
    assert ear_policy.status_targets(timeline, 2.5) == pytest.approx([0.0, 55.0])
