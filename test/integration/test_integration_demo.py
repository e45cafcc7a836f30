"""The demo: its per-utterance summary (pure) and, marked integration, a --quick run."""

import json
import shutil

from binaural_ssl.lab.demo.timeline import format_summary, plot_timeline, summarize, Timeline
import pytest


def synthetic_timeline():
    """Return a timeline: talker at +60 then -30, head turning to face then presenting."""
    timeline = Timeline()
    timeline.utterances = [(1.0, 'turn left'), (6.0, 'go to the kitchen')]
    timeline.talker = [(1.0, 60.0), (6.0, -30.0)]
    for i in range(0, 110):
        t = i * 0.1
        if t < 1.5:
            yaw = 0.0
        elif t < 2.5:
            yaw = 60.0 * (t - 1.5)
        elif t < 6.5:
            yaw = 60.0
        elif t < 8.0:
            yaw = 60.0 - 60.0 * (t - 6.5)
        else:
            yaw = -30.0
        timeline.yaw.append((t, max(yaw, -30.0)))
    # SSL: head-relative = talker - yaw, one per 0.25 s while speaking.
    for k in range(12):
        stamp = 1.5 + 0.25 * k
        timeline.ssl.append((stamp, 60.0 - timeline.yaw_at(stamp), 4.0))
    for k in range(12):
        stamp = 6.5 + 0.25 * k
        timeline.ssl.append((stamp, -30.0 - timeline.yaw_at(stamp), 4.0))
    timeline.asr = [(4.0, {'start_s': 1.1, 'end_s': 3.0, 'sentence': 'turn left',
                           'status': 'accepted'}),
                    (9.0, {'start_s': 6.1, 'end_s': 8.5, 'sentence': None,
                           'status': 'rejected', 'reason': 'too far'})]
    return timeline


def test_summary_reports_truth_recognition_azimuth_and_lock(tmp_path):
    """Each utterance gets its sentence, result, azimuths and iterations until locked."""
    timeline = synthetic_timeline()
    summaries = summarize(timeline, end_s=11.0, mode='track')
    assert [s.true_sentence for s in summaries] == ['turn left', 'go to the kitchen']
    first, second = summaries
    assert first.correct and first.recognized == 'turn left'
    assert second.recognized is None and second.status == 'rejected'
    assert first.true_azimuth_deg == 60.0 and second.true_azimuth_deg == -30.0
    assert first.estimated_azimuth_deg == pytest.approx(60.0)
    assert second.estimated_azimuth_deg == pytest.approx(-30.0)
    # The head reaches +60 at 2.5 s: estimates stamped 1.5 .. 2.5 s count (5 of them).
    assert first.lock_time_s == pytest.approx(2.5) and first.iterations_to_lock == 5
    assert second.lock_time_s == pytest.approx(8.0)
    assert first.answer_s == 4.0 and second.answer_s == 9.0     # when each result came
    text = format_summary(summaries)
    assert '1/2 sentences recognized correctly' in text
    plot_timeline(timeline, summaries, tmp_path / 'plot.png')
    assert (tmp_path / 'plot.png').stat().st_size > 10000


def test_controller_status_overrides_the_settling_estimate():
    """When the controller reports iterations_to_lock, the summary uses it."""
    timeline = synthetic_timeline()
    timeline.status = [(0.5, {'state': 'locked', 'locked': True, 'locks': 3,
                              'iterations_to_lock': 7}),
                       (1.2, {'state': 'locked', 'locked': True, 'locks': 3,
                              'iterations_to_lock': 7}),
                       (2.6, {'state': 'locked', 'locked': True, 'locks': 4,
                              'iterations_to_lock': 2})]
    first, second = summarize(timeline, end_s=11.0, mode='track')
    assert first.iterations_to_lock == 2 and first.lock_time_s == pytest.approx(2.6)
    assert second.lock_time_s == pytest.approx(8.0)    # no new lock reported: settling


def test_demo_options_name_a_bad_mode_or_channel():
    """The options the experiments pass (hold mode, an ear policy) are checked up front."""
    from binaural_ssl.errors import ParameterError
    from binaural_ssl.lab.demo.run import DemoOptions

    assert DemoOptions(mode='hold', channel='mix').channel == 'mix'
    with pytest.raises(ParameterError, match='channel must be one of louder, left'):
        DemoOptions(channel='both')
    with pytest.raises(ParameterError, match='mode must be one of track, listen, hold'):
        DemoOptions(mode='dance')


class _Process:
    name = 'ssl_node'

    @staticmethod
    def running():
        return True


class _Monitor:
    """A demo monitor whose timeline stands still at ``played`` of 3 announced utterances."""

    def __init__(self, played, now_s, failure=None):
        import threading

        self.lock = threading.Lock()
        self.timeline = Timeline()
        self.timeline.utterances = [(float(k), 'go') for k in range(played)]
        self.failure = failure
        self._now_s = now_s

    def now_s(self):
        return self._now_s


def test_the_wait_ends_when_the_monitor_stops_or_the_playlist_is_not_announced():
    """A monitor that died, or utterances that stop being announced, end the wait with why."""
    from binaural_ssl.lab.demo import run

    class Status:

        def show(self, text):
            pass

    launcher = type('Launcher', (), {'processes': [_Process()]})()
    options = run.DemoOptions()
    died = _Monitor(1, 5.0, failure='the demo monitor stopped: KeyError')
    assert run._wait_until_done(options, launcher, died, Status(), 3) == died.failure
    silent = _Monitor(2, 2.0 + run.ANNOUNCE_TIMEOUT_S)
    failure = run._wait_until_done(options, launcher, silent, Status(), 3)
    assert failure == '2 of 3 utterances were announced on /scene/utterance, none for 60 s'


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
