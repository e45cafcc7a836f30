"""The rear-talker benchmark's scoring and the share interval (no ROS)."""

from binaural_ssl.lab.benchmarks.rear_talkers import score_trial, targets_deg
from binaural_ssl.lab.stats import share_interval
import pytest


def test_targets_face_the_talker_or_the_limit_on_its_side():
    """Front: the talker; behind: the limit on its side and the mirror's yaw; 180: either."""
    assert targets_deg(30.0) == ([30.0], None)
    assert targets_deg(150.0) == ([90.0], 30.0)
    assert targets_deg(-130.0) == ([-90.0], -50.0)
    assert targets_deg(180.0) == ([-90.0, 90.0], 0.0)


def test_score_trial_reads_the_time_to_reach_and_the_end():
    """The issue's failure (-130 deg left at +90) is 'other'; the mirror is named as such."""
    yaws = [(10.0 + 0.1 * k, min(90.0, 10.0 * k)) for k in range(60)]
    row = score_trial(150.0, yaws, 10.0, 16.0)
    assert row['outcome'] == 'talker' and row['reached_s'] == pytest.approx(0.9)
    assert row['within_6s'] and row['rear']
    assert score_trial(-130.0, yaws, 10.0, 16.0)['outcome'] == 'other'
    mirror = [(10.0, 0.0), (12.0, 30.0)]
    assert score_trial(150.0, mirror, 10.0, 16.0)['outcome'] == 'mirror'
    assert score_trial(150.0, mirror, 10.0, 16.0)['reached_s'] is None


def test_share_interval_is_wilson():
    """A known Wilson interval; it stays wide at 100 % of few trials."""
    low, high = share_interval(48, 48)
    assert (low, high) == pytest.approx((0.926, 1.0), abs=1e-3)
    low, high = share_interval(5, 10)
    assert (low, high) == pytest.approx((0.237, 0.763), abs=1e-3)


def test_summary_pools_both_heads_and_reads_back(tmp_path, capsys):
    """Shares per head and pooled; --from-trials prints the same summary from the CSV."""
    from binaural_ssl.lab.benchmarks.rear_talkers import main, summarize
    from binaural_ssl.lab.experiments.common import write_csv

    rows = []
    for name, outcome in (('icub', 'talker'), ('icub', 'mirror'), ('soundman', 'talker')):
        rows.append({**score_trial(150.0, [(0.0, 90.0)], 0.0, 1.0), 'condition': name,
                     'outcome': outcome})
    summary = summarize(rows)
    assert summary['icub']['on_talker_side']['share'] == 0.5
    assert summary['pooled']['rear_on_mirror']['n'] == 3
    assert summary['pooled']['reached_within_6s']['share'] == 1.0
    write_csv(tmp_path / 'trials.csv', rows)
    assert main(['--from-trials', str(tmp_path / 'trials.csv')]) == 0
    out = capsys.readouterr().out
    assert 'both heads' in out and '66.7 %' in out and 'MISSED' in out
    assert main(['--from-trials', str(tmp_path / 'missing.csv')]) == 1
