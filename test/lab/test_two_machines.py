"""The two-machines benchmark's figures on canned log lines and timelines (no namespaces)."""

from binaural_ssl.lab.benchmarks import two_machines
from binaural_ssl.lab.benchmarks.two_machines import CutRecord
from binaural_ssl.lab.demo.timeline import Timeline, UtteranceSummary
import pytest

T0 = 1798179000.0


def loss_line(t_s: float, total: int, node: str = 'asr_bridge_node') -> str:
    """Return a node's frame-counter loss warning at ``t_s`` with the running ``total``."""
    return (f'[{node}] [WARN] [{T0 + t_s:.3f}] [{node}]: /audio/stereo: 1024 frames (64 ms) '
            f'lost before this chunk by its frame counter (9 chunks, {total} frames lost so '
            'far): delivery is best effort and the queue holds 50 chunks')


def test_losses_split_into_before_at_and_after_the_cut_by_the_running_totals():
    """A loss before, the cut's (its warning after the link is back), a throttled later one."""
    cut = CutRecord(at_utterance=3, down_s=20.0, up_s=25.0)
    lines = [loss_line(5.0, 1024), loss_line(25.5, 1024 + 80000),
             '[ssl_node] [INFO] [1798179030.0] [ssl_node]: a line that is no loss']
    losses = two_machines.losses_by_phase(lines, cut, t0_s=T0,
                                          totals={'asr_bridge_node': 1024 + 80000 + 2048,
                                                  'ssl_node': 0})
    assert losses == {'asr_bridge_node': {'before': 1024, 'cut': 80000, 'after': 2048},
                      'ssl_node': {'before': 0, 'cut': 0, 'after': 0}}


def summary(start_s, end_s, status='none', recognized=None):
    """Return an utterance summary with only what the rows read."""
    return UtteranceSummary(start_s=start_s, end_s=end_s, true_sentence='go',
                            recognized=recognized, status=status, true_azimuth_deg=30.0,
                            estimated_azimuth_deg=31.0, iterations_to_lock=2, lock_time_s=None)


def test_an_utterance_without_a_result_under_a_lost_span_is_dropped_for_its_reason():
    """The demo gives the span's drop to one utterance; the others it covers get its reason."""
    cut = CutRecord(at_utterance=2, down_s=10.0, up_s=15.0)
    reason = 'dropped: 5.0 s of audio lost in transit (the utterance it cut off is not recognized)'
    timeline = Timeline(asr=[(16.0, {'start_s': 9.5, 'end_s': 15.0, 'status': 'dropped',
                                     'reason': reason})])
    rows = two_machines.utterance_rows(
        [summary(5.0, 9.0, 'accepted', 'go'), summary(9.0, 12.0, 'dropped'),
         summary(12.0, 14.0), summary(15.5, 18.0)], timeline, cut)
    assert [r['when'] for r in rows] == ['before', 'cut', 'cut', 'after']
    assert [r['status'] for r in rows] == ['accepted', 'dropped', 'dropped', 'none']
    assert rows[2]['reason'] == reason and rows[3]['reason'] is None


def test_what_the_robot_did_during_the_cut():
    """SSL estimates and head moves while the link was down; the first result after it."""
    cut = CutRecord(at_utterance=2, down_s=10.0, up_s=15.0)
    timeline = Timeline(yaw=[(9.0, 0.0), (11.0, 10.0), (14.0, -50.0), (16.0, -60.0)],
                        ssl=[(9.5, 1.0, 1.0), (12.0, -60.0, 1.0), (13.0, -55.0, 1.0)],
                        asr=[(12.0, {'sentence': 'go'}),
                             (15.2, {'reason': 'dropped: 5.0 s of audio lost in transit'}),
                             (17.0, {'sentence': 'go', 'recognition_finished_at': 13.0})])
    seen = two_machines.during_cut(timeline, cut)
    assert seen['ssl_estimates'] == 2 and seen['head_moved_deg'] == 60.0
    assert seen['results_received'] == 1
    assert seen['results_held'] == 1 and seen['held_delivered_s'] == pytest.approx(2.0)
    assert seen['first_result_after_s'] == pytest.approx(0.2)
    assert seen['first_result_after'] == 'dropped: 5.0 s of audio lost in transit'
    assert two_machines.during_cut(timeline, CutRecord(at_utterance=9)) == {}


def test_the_namespaces_of_a_refused_build_are_removed(monkeypatch):
    """A refusal half way (the veth pair) removes the namespaces already added, in one line."""
    calls = []

    def fake_ip(*args, check=True):
        calls.append(args)
        if args[:2] == ('link', 'add') and check:
            raise two_machines.NamespacesUnavailable('ip link add: Operation not supported')
        return type('Done', (), {'stdout': '', 'returncode': 0})()

    monkeypatch.setattr(two_machines, '_ip', fake_ip)
    monkeypatch.setattr(two_machines.os, 'geteuid', lambda: 0)
    monkeypatch.setattr(two_machines.shutil, 'which', lambda name: '/usr/sbin/ip')
    net = two_machines.TwoMachines(tag=42)
    with pytest.raises(two_machines.NamespacesUnavailable, match='Operation not supported'):
        net.__enter__()
    deleted = [args[2] for args in calls if args[:2] == ('netns', 'del')]
    assert deleted == ['bssl2m-42-robot', 'bssl2m-42-recognizer']
    monkeypatch.setattr(two_machines.os, 'geteuid', lambda: 1000)
    assert two_machines.unavailable() == 'network namespaces need root (CAP_NET_ADMIN)'
