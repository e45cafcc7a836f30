"""The soak benchmark's table on canned samples and log lines (no processes)."""

from binaural_ssl.lab.benchmarks import soak
import pytest

LOG = """\
[launcher] started ssl_node (pid 11): /venv/bin/ssl_node --ros-args
[head_controller_node] [WARN] [1798179371.949822297] [head_controller_node]: joint_states_stale: \
/joint_states never received (timeout 0.5 s), holding still
[virtual_room_node] [INFO] [1798179375.1] [virtual_room_node]: utterance 1/15 from loudspeaker 6 \
at +0 deg (head-relative +0): "turn left"
[virtual_room_node] [INFO] [1798179380.1] [virtual_room_node]: utterance 2/15 from loudspeaker 6 \
at +0 deg (head-relative +0): "turn right"
[virtual_room_node] [INFO] [1798179385.1] [virtual_room_node]: utterance 1/15 from loudspeaker 6 \
at +0 deg (head-relative +0): "turn left"
[virtual_room_node] [WARN] [1798179386.1] [virtual_room_node]: virtual room 9 chunks behind \
real time; skipping ahead
[virtual_room_node] [WARN] [1798179396.1] [virtual_room_node]: virtual room 12 chunks behind \
real time; skipping ahead
[asr_bridge_node] [INFO] [1798179384.9] [asr_bridge_node]: rejected: out of domain: margin -2.43
[asr_bridge_node] [INFO] [1798179385.9] [asr_bridge_node]: heard: "turn left"
[asr_bridge_node] [INFO] [1798179386.9] [asr_bridge_node]: dropped: queue full (30 waiting)
[asr_bridge_node] [ERROR] [1798179387.9] [asr_bridge_node]: recognizer died; restarting
[asr_bridge_node] Traceback (most recent call last):
[launcher] sent SIGINT to mock_neck_node, virtual_room_node, ssl_node
[virtual_room_node] [INFO] [1798179399.16] [virtual_room_node]: 376 chunks published, 21 skipped \
(behind real time), 1/15 utterances started
[ssl_node] [INFO] [1798179399.18] [ssl_node]: 376 chunks, 95 windows, 41 estimates published, \
19 below min_confidence, 0 malformed messages dropped, 0 chunks outside 10-1000 ms, 2048 frames \
estimated lost by the arrival rate (no frame counter), 21 chunks (21504 frames) lost in transit \
by the publisher's frame counter, 0 clipped chunks, 3 noise estimates, 2 gaps, audio clock moved \
back 0.00 s for chunks read in a burst; latency: p50 22.3 ms, p99 63.5 ms (n=41)
[asr_bridge_node] [INFO] [1798179399.4] [asr_bridge_node]: 376 chunks, 0 dropped_malformed, \
21 lost_chunks, 21504 lost_frames, 0 estimated_lost_frames, 3 utterances, 1 accepted, \
1 rejected, 1 dropped
"""


def test_log_gives_counts_per_node_and_the_summaries():
    """WARN/ERROR lines count per node; the three summaries and the results are read."""
    log = soak.parse_log(LOG.splitlines())
    assert log['warnings'] == {'head_controller_node': 1, 'virtual_room_node': 2}
    assert log['errors'] == {'asr_bridge_node': 1}
    assert log['tracebacks'] == {'asr_bridge_node': 1}
    # A looped playlist restarts its numbering: every announcement counts.
    assert log['utterances_started'] == 3
    assert log['results'] == {'accepted': 1, 'rejected': 1, 'dropped': 1}
    assert log['room'] == {'chunks': 376, 'skipped': 21}
    assert log['ssl'] == {'chunks': 376, 'published': 41, 'estimated': 2048, 'lost_chunks': 21,
                          'lost_frames': 21504, 'gaps': 2}
    assert log['asr']['lost_chunks'] == 21 and log['asr']['utterances'] == 3
    assert log['asr']['dropped'] == 1
    # Warnings that differ only in their numbers are one kind.
    assert log['warning_texts']['virtual_room_node'] == {
        'virtual room # chunks behind real time; skipping ahead': 2}


def test_rows_take_rss_after_the_first_minute_and_cpu_per_minute():
    """Start = the one-minute sample; CPU % median over the later minutes; growth end - start."""
    samples = [
        soak.Sample(0.0, {'ssl_node': 50 * 1024}, {'ssl_node': 0.5}),
        soak.Sample(60.0, {'ssl_node': 200 * 1024, 'asr_bridge_node (recognizer)': 900 * 1024},
                    {'ssl_node': 20.0, 'asr_bridge_node (recognizer)': 30.0}),
        soak.Sample(120.0, {'ssl_node': 201 * 1024, 'asr_bridge_node (recognizer)': 905 * 1024},
                    {'ssl_node': 26.0, 'asr_bridge_node (recognizer)': 60.0}),
        soak.Sample(180.0, {'ssl_node': 202 * 1024, 'asr_bridge_node (recognizer)': 904 * 1024},
                    {'ssl_node': 38.0, 'asr_bridge_node (recognizer)': 66.0}),
        soak.Sample(240.0, {'ssl_node': 204 * 1024, 'asr_bridge_node (recognizer)': 910 * 1024},
                    {'ssl_node': 47.0, 'asr_bridge_node (recognizer)': 75.0}),
    ]
    log = soak.parse_log(LOG.splitlines())
    rows = {r['process']: r for r in soak.build_rows(samples, log, {'ssl_node': 0})}
    ssl = rows['ssl_node']
    assert ssl['rss_start_mb'] == pytest.approx(200.0)
    assert ssl['rss_end_mb'] == pytest.approx(204.0)
    assert ssl['rss_growth_mb'] == pytest.approx(4.0)
    assert ssl['rss_peak_mb'] == pytest.approx(204.0)
    # Intervals after the first minute: 6, 12 and 9 s of CPU per 60 s.
    assert ssl['minutes'] == 3
    assert ssl['cpu_median_percent'] == pytest.approx(15.0)
    assert ssl['cpu_end_percent'] == pytest.approx(15.0)
    assert ssl['warnings'] == 0 and ssl['errors'] == 0 and ssl['exit'] == 0
    recognizer = rows['asr_bridge_node (recognizer)']
    assert recognizer['rss_growth_mb'] == pytest.approx(10.0)
    assert recognizer['cpu_median_percent'] == pytest.approx(15.0)
    assert recognizer['warnings'] is None and recognizer['exit'] is None

    text = soak.format_report(list(rows.values()), log, minutes=4)
    lines = text.splitlines()
    assert lines[2].split() == ['ssl_node', '200.0', '204.0', '+4.0', '204.0', '15.0', '15.0',
                                '0', '0', '0']
    assert 'median over 3 one-minute intervals' in text
    assert '3 utterances started' in text and '1 accepted, 1 rejected, 1 dropped' in text
    assert '376 chunks published, 21 skipped' in text
    assert '21 chunks (21504 frames) lost by the frame counter' in text
    assert 'warning virtual_room_node x2: virtual room # chunks behind' in text


def test_a_process_that_left_early_has_blank_figures_not_a_crash():
    """A node seen only at launch has no start, end or CPU figure."""
    samples = [soak.Sample(0.0, {'mock_neck_node': 1024}, {'mock_neck_node': 0.1}),
               soak.Sample(60.0, {}, {})]
    rows = soak.build_rows(samples, soak.parse_log([]))
    assert rows[0]['rss_start_mb'] is None and rows[0]['cpu_median_percent'] is None
    assert 'mock_neck_node' in soak.format_report(rows, soak.parse_log([]), minutes=1)
