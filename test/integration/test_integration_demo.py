"""The demo and the ear-policy experiment end to end: the nodes over DDS, --quick and --smoke."""

import json
import shutil

import pytest


@pytest.mark.integration
@pytest.mark.slow
def test_quick_demo_runs_end_to_end(tmp_path):
    """``binaural-ssl demo --quick`` (4 utterances): summary, plot, CPU, clean exit."""
    if shutil.which('ssl_node') is None and not (
            __import__('pathlib').Path(__import__('sys').executable).parent / 'ssl_node'
    ).exists():
        pytest.skip('console scripts are not installed (pip install -e .)')
    from binaural_ssl.cli import main
    from ros_test_utils import unique_domain_env
    domain = int(unique_domain_env()['ROS_DOMAIN_ID'])
    code = main(['demo', '--quick', '--speakers', '8', '2', '--per-speaker', '2',
                 '--out', str(tmp_path), '--domain-id', str(domain)])
    assert code == 0
    summary = json.loads((tmp_path / 'summary.json').read_text())
    utterances = summary['utterances']
    assert [round(u['true_azimuth_deg']) for u in utterances] == [30, 30, -60, -60]
    assert (tmp_path / 'timeline.png').stat().st_size > 10000
    assert all(u['estimated_azimuth_deg'] is not None for u in utterances)
    # The detector may merge two sentences into one utterance (one result for both), but
    # most sentences must come back with a result.
    assert sum(u['status'] != 'none' for u in utterances) >= 2, utterances
    # Every node, and the ASR bridge's recognizer process beside it.
    assert set(summary['cpu']) == {'mock_neck_node', 'virtual_room_node', 'ssl_node',
                                   'head_controller_node', 'asr_bridge_node',
                                   'asr_bridge_node (recognizer)'}


@pytest.mark.integration
@pytest.mark.slow
def test_ear_policy_runs_the_nodes_once_per_policy(tmp_path):
    """``experiment ear-policy --smoke``: each policy is one run of the nodes over DDS."""
    if shutil.which('ssl_node') is None and not (
            __import__('pathlib').Path(__import__('sys').executable).parent / 'ssl_node'
    ).exists():
        pytest.skip('console scripts are not installed (pip install -e .)')
    import csv

    from binaural_ssl.cli import main
    from ros_test_utils import unique_domain_env
    domain = int(unique_domain_env()['ROS_DOMAIN_ID'])
    code = main(['experiment', 'ear-policy', '--smoke', '--policies', 'still-mix', 'listen',
                 '--out', str(tmp_path), '--domain-id', str(domain)])
    assert code == 0
    with (tmp_path / 'trials.csv').open() as handle:
        rows = list(csv.DictReader(handle))
    assert [r['policy'] for r in rows] == ['still-mix'] * 3 + ['listen'] * 3
    # The same playlist for both policies: the same sentence from the same talker position.
    assert [r['sentence'] for r in rows[:3]] == [r['sentence'] for r in rows[3:]]
    assert [r['talker_deg'] for r in rows[:3]] == [r['talker_deg'] for r in rows[3:]]
    assert 'channel mix' in (tmp_path / 'still-mix' / 'nodes.log').read_text()
    assert 'mode hold' in (tmp_path / 'still-mix' / 'nodes.log').read_text()
    assert 'mode listen' in (tmp_path / 'listen' / 'nodes.log').read_text()
    summary = json.loads((tmp_path / 'summary.json').read_text())
    assert set(summary['policies']) == {'still-mix', 'listen'}
    assert set(summary['dynamic']) == {'listen'}
    assert (tmp_path / 'ear_policy.png').stat().st_size > 10000
