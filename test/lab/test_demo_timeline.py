"""The demo without its nodes: the per-utterance summary, the plot, options, the wait's end."""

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


def test_demo_options_check_another_whisper_model_before_the_nodes_start(tmp_path):
    """--whisper-model DIR (demo, asr-latency): a folder without the model is one error."""
    from binaural_ssl.errors import ModelError
    from binaural_ssl.lab.demo.run import DemoOptions

    assert DemoOptions(bridge_params=(('whisper_model_path', ''),)).bridge_params
    with pytest.raises(ModelError, match='no such Whisper model folder'):
        DemoOptions(bridge_params=(('whisper_model_path', str(tmp_path / 'absent')),))
    with pytest.raises(ModelError, match='model.bin: Whisper model file missing'):
        DemoOptions(bridge_params=(('whisper_model_path', str(tmp_path)),))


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


def test_the_demo_waits_for_every_utterance_to_be_answered():
    """
    Each utterance must overlap a result; a result may answer two (merged, a lost span).

    A recognizer that has not answered yet 9 s after the last sentence is waited for, 20 s.
    """
    from binaural_ssl.lab.demo.run import playlist_answered

    timeline = Timeline()
    timeline.utterances = [(0.0, 'a'), (2.0, 'b'), (4.0, 'c')]
    assert not playlist_answered(timeline, 13.0)
    assert playlist_answered(timeline, 24.5)
    timeline.asr = [(5.0, {'start_s': 0.1, 'end_s': 1.5}), (9.0, {'start_s': 2.1, 'end_s': 5.0})]
    assert playlist_answered(timeline, 7.5)
    timeline.asr = [(5.0, {'start_s': 0.1, 'end_s': 1.5}), (6.0, {'start_s': 2.1, 'end_s': 3.0})]
    assert not playlist_answered(timeline, 7.5)          # 'c' not answered, results recent
    assert playlist_answered(timeline, 26.5)             # none for 20 s: the end
