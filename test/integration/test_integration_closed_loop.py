"""
The closed loop in the virtual room, every node its own process on a private domain.

virtual_room_node (talker, KEMAR, room, fan) -> ssl_node -> head_controller_node ->
mock_neck_node -> /joint_states -> virtual_room_node (renders for the new yaw).

- track: the talker alternates between the front loudspeaker and those at +30, +60, +90 deg,
  so the head starts each acquisition at another offset (0, +30, -30, +60, -60, +90, -90
  deg); it must lock within 3 SSL iterations and stay locked until the talker moves (the
  paper's Sec. IV-B, Fig. 10a). Three sentences (about 5 s) per loudspeaker.
- listen: the head locks on a talker at +60 deg, then presents the left ear at the listening
  offset (yaw +10); when the talker moves to -30 deg it re-acquires and presents the ear
  again (yaw -80).
"""

import math

import pytest
from ros_test_utils import wait_for
from test_integration_helpers import LoopProbe, start_loop

pytestmark = [pytest.mark.ros, pytest.mark.integration, pytest.mark.slow]

# Talker at 0, +30, 0, +60, 0, +90, 0 deg: the head (locked on the previous talker) starts
# each acquisition at 0, +30, -30, +60, -60, +90, -90 deg from the new one.
LOCK_SEQUENCE = [6, 8, 6, 10, 6, 12, 6]
AZIMUTH_DEG = {i: -90.0 + 15.0 * i for i in range(13)}
LOCKED_TOLERANCE_DEG = 10.0


def segments(probe, n_per_speaker):
    """Return [(start, end, talker_deg)] per loudspeaker from the recorded utterance starts."""
    starts = [t for t, _ in probe.utterances][::n_per_speaker]
    talkers = [probe_talker_at(probe, t + 0.05) for t in starts]
    ends = starts[1:] + [probe.utterances[-1][0] + 3.0]
    return list(zip(starts, ends, talkers))


def probe_talker_at(probe, t):
    """Return the talker azimuth (deg) announced last before ``t``."""
    value = None
    for when, azimuth in probe.talker:
        if when <= t:
            value = azimuth
    return value


def first_new_lock(probe, start, end):
    """Return (time, status) of the first status in [start, end) reporting a new lock."""
    before = [s['locks'] for t, s in probe.status if t < start] or [0]
    for t, status in probe.status:
        if start <= t < end and status['locked'] and status['locks'] > max(before):
            return t, status
    return None, None


def test_track_locks_within_three_iterations_from_every_offset(ros_harness, node_processes):
    """From start offsets 0, +-30, +-60, +-90 deg: lock in <= 3 iterations, stay locked."""
    per_speaker = 3
    probe = LoopProbe(ros_harness)
    procs = start_loop(node_processes, mode='track', room={
        'speaker_sequence': LOCK_SEQUENCE, 'utterances_per_speaker': per_speaker,
        'gap_s': 0.4, 'seed': 3})
    n = len(LOCK_SEQUENCE) * per_speaker
    wait_for(lambda: len(probe.utterances) == n, 180.0, what='the whole playlist')
    last = probe.utterances[-1][0]
    wait_for(lambda: probe.yaw and probe.yaw[-1][0] > last + 3.0, 20.0, what='the last lock')
    assert all(p.running() for p in procs.values())

    report = []
    previous = 0.0
    for (start, end, talker), index in zip(segments(probe, per_speaker), LOCK_SEQUENCE):
        assert talker == pytest.approx(AZIMUTH_DEG[index])
        row = {'talker': talker, 'offset': round(talker - previous),
               'actual_offset': round(talker - probe_yaw_at(probe, start), 1),
               'start': round(start, 2), 'end': round(end, 2)}
        previous = talker
        t_lock, status = first_new_lock(probe, start, end)
        row['iterations'] = status and status['iterations_to_lock']
        row['targets'] = sorted({(round(t - start, 1), round(v)) for t, v in probe.trajectories
                                 if start <= t < end})
        row['ssl'] = [(round(t - start, 2), round(v)) for t, v in probe.ssl if start <= t < end]
        if status is not None:
            row['lock_after_s'] = round(t_lock - start, 2)
            row['locked_on'] = status['talker_world_deg']
            row['stayed_locked'] = all(s['locked'] for t, s in probe.status
                                       if t_lock <= t < end - 0.3)
            row['yaw_range'] = probe.yaw_range(t_lock + 1.5, end - 0.3)
        report.append(row)
    text = '\n'.join(str(r) for r in report)
    assert sorted({r['offset'] for r in report}) == [-90, -60, -30, 0, 30, 60, 90], text
    for row in report:
        assert row['iterations'] is not None and row['iterations'] <= 3, text
        assert abs(row['locked_on'] - row['talker']) <= LOCKED_TOLERANCE_DEG, text
        assert row['stayed_locked'], text
        low, high = row['yaw_range']
        if low is not None:
            assert max(abs(low - row['talker']), abs(high - row['talker'])) <= \
                LOCKED_TOLERANCE_DEG, text


def probe_yaw_at(probe, t):
    """Return the neck yaw (deg) received last before ``t``."""
    value = 0.0
    for when, yaw in probe.yaw:
        if when > t:
            break
        value = yaw
    return value


def test_listen_presents_the_left_ear_and_reacquires(ros_harness, node_processes):
    """Listen mode, left ear: talker at +50 deg off the nose; re-acquired when it moves."""
    # Four sentences (about 7 s) per loudspeaker: acquiring, then presenting the ear, takes
    # two moves, each followed by a fresh window; a busy machine may delay both by seconds.
    per_speaker = 4
    offset_deg = 50.0
    probe = LoopProbe(ros_harness)
    procs = start_loop(node_processes, mode='listen', room={
        'speaker_sequence': [10, 4], 'utterances_per_speaker': per_speaker, 'gap_s': 0.4,
        'seed': 5}, controller={'preferred_ear': 'left', 'listening_offset_deg': offset_deg})
    wait_for(lambda: len(probe.utterances) == 2 * per_speaker, 120.0, what='the playlist')
    last = probe.utterances[-1][0]
    wait_for(lambda: probe.yaw and probe.yaw[-1][0] > last + 3.0, 20.0, what='the end')
    assert all(p.running() for p in procs.values())

    for start, end, talker in segments(probe, per_speaker):
        t_lock, status = first_new_lock(probe, start, end)
        trace = sorted({(round(t - start, 1), s['state'], s['iterations'], str(s['target_deg']),
                         str(s['reason'])) for t, s in probe.status if start <= t < end})
        ssl = [(round(t - start, 2), round(v)) for t, v in probe.ssl if start <= t < end]
        assert status is not None, f'no lock on the talker at {talker} deg: {trace} {ssl}'
        settled = [s for t, s in probe.status if t_lock <= t < end]
        assert settled[-1]['state'] == 'listening' and settled[-1]['ear'] == 'left', settled[-1]
        yaw = probe_yaw_at(probe, end - 0.2)
        relative = talker - yaw
        # The talker sits on the left (positive) side at the listening offset.
        assert abs(relative - offset_deg) <= LOCKED_TOLERANCE_DEG, (talker, yaw)
        assert math.copysign(1.0, relative) > 0


def test_rear_talkers_on_each_side_end_with_the_head_on_their_side(ros_harness, node_processes):
    """
    Behind the head: +150 deg, then -130 deg (the default frontal model hears both mirrored).

    The first is reached at the +90 deg limit from the front; the second, heard at the +90
    limit alike to a talker at +130, takes the head to the -90 deg limit (the issue's case).
    """
    per_speaker = 3
    probe = LoopProbe(ros_harness)
    procs = start_loop(node_processes, mode='track', room={
        'loudspeakers_deg': [150.0, -130.0], 'speaker_sequence': [0, 1],
        'utterances_per_speaker': per_speaker, 'seed': 11})
    wait_for(lambda: len(probe.utterances) == 2 * per_speaker, 120.0, what='the playlist')
    last = probe.utterances[-1][0]
    wait_for(lambda: probe.yaw and probe.yaw[-1][0] > last + 3.0, 20.0, what='the end')
    assert all(p.running() for p in procs.values())

    for (start, end, talker), limit in zip(segments(probe, per_speaker), (90.0, -90.0)):
        statuses = [s for t, s in probe.status if start <= t < end]
        trace = sorted({(round(t - start, 1), s['state'], s['front_back'], str(s['target_deg']))
                        for t, s in probe.status if start <= t < end})
        ssl = [(round(t - start, 2), round(v)) for t, v in probe.ssl if start <= t < end]
        yaw = probe_yaw_at(probe, end - 0.2)
        # On the talker's side: at the limit, or in an exploratory step (20 deg) from it,
        # which a new utterance after a silence may start.
        assert math.copysign(1.0, limit) * yaw >= 90.0 - 20.0 - LOCKED_TOLERANCE_DEG, \
            (talker, yaw, trace, ssl)
        assert statuses[-1]['front_back_decisions'].get('rear', 0) >= 1, statuses[-1]
        reached = [t for t, y in probe.yaw if start <= t < end and abs(y - limit) <= 7.5]
        assert reached and reached[0] - start <= 6.0, (talker, trace)
