"""Closed-loop tests of the head controller with a simulated neck and a noisy SSL model."""

import math

from binaural_ssl.control import HeadController, HeadControllerConfig, NeckSimulator
from binaural_ssl.control.loop import lock_statistics, noisy_ssl_model, run_closed_loop
import numpy as np
import pytest

OFFSETS_DEG = (0, 30, -30, 60, -60, 90, -90)


def make_neck(initial_yaw_deg: float) -> NeckSimulator:
    """Return a neck like the mock neck's defaults, with latency and encoder noise."""
    return NeckSimulator(max_velocity_rad_s=math.radians(90),
                         max_acceleration_rad_s2=math.radians(360),
                         yaw_min_rad=-math.pi / 2, yaw_max_rad=math.pi / 2,
                         initial_yaw_rad=math.radians(initial_yaw_deg), latency_s=0.02,
                         encoder_noise_rad=math.radians(0.1), seed=3)


def yaw_deg_after(trace, t_s: float) -> np.ndarray:
    """Return the true yaw (deg) of every sample from ``t_s`` on."""
    times = np.asarray(trace.times_s)
    return np.degrees(np.asarray(trace.yaws_rad)[times >= t_s])


@pytest.mark.parametrize('offset_deg', OFFSETS_DEG)
@pytest.mark.parametrize('seed', [1, 2, 3])
def test_track_locks_within_three_iterations_and_stays(offset_deg, seed):
    """From every start offset the head locks in <= 3 SSL iterations and then holds still."""
    controller = HeadController(HeadControllerConfig(mode='track'))
    neck = make_neck(-offset_deg)  # talker at world 0, so it starts at +offset_deg
    trace = run_closed_loop(controller, neck, talker_world_rad=lambda t: 0.0, duration_s=12.0,
                            rng=np.random.default_rng(seed))
    assert trace.iterations_to_lock and trace.iterations_to_lock[0] <= 3
    assert len(trace.lock_times_s) == 1, 'the lock must not break while the talker is still'
    assert controller.locked and controller.state == 'locked'
    after = yaw_deg_after(trace, trace.lock_times_s[0])
    assert np.all(np.abs(after) <= 6.0)
    assert np.ptp(after) < 0.5, 'locked head must not move'


@pytest.mark.parametrize('offset_deg', OFFSETS_DEG)
def test_listen_settles_at_offset_with_talker_on_chosen_ear_side(offset_deg, rng):
    """Listen mode locks, then puts the talker at the listening offset on the chosen ear."""
    config = HeadControllerConfig(mode='listen', listening_offset_deg=50.0)
    controller = HeadController(config)
    neck = make_neck(-offset_deg)
    trace = run_closed_loop(controller, neck, talker_world_rad=lambda t: 0.0, duration_s=12.0,
                            rng=rng)
    assert trace.iterations_to_lock[0] <= 3 and len(trace.lock_times_s) == 1
    assert controller.state == 'listening' and controller.ear in ('left', 'right')
    talker_rel_deg = -math.degrees(neck.yaw_rad)  # head-relative azimuth of the talker
    assert abs(abs(talker_rel_deg) - 50.0) < 6.0
    # Left ear faces the talker when the talker is on the left (positive azimuth).
    assert (talker_rel_deg > 0) == (controller.ear == 'left')
    if offset_deg != 0:
        # auto: the ear that already faced the talker at the start (the smaller turn)
        assert controller.ear == ('left' if offset_deg > 0 else 'right')
    assert np.ptp(yaw_deg_after(trace, 8.0)) < 0.5


@pytest.mark.parametrize('ear, sign', [('left', 1.0), ('right', -1.0)])
def test_listen_with_preferred_ear(ear, sign, rng):
    """A preferred ear is used whatever side the talker came from."""
    controller = HeadController(HeadControllerConfig(mode='listen', preferred_ear=ear,
                                                     listening_offset_deg=45.0))
    neck = make_neck(0.0)
    run_closed_loop(controller, neck, talker_world_rad=lambda t: math.radians(20.0),
                    duration_s=10.0, rng=rng)
    talker_rel_deg = 20.0 - math.degrees(neck.yaw_rad)
    assert controller.ear == ear
    assert talker_rel_deg == pytest.approx(sign * 45.0, abs=6.0)


@pytest.mark.parametrize('mode', ['track', 'listen'])
def test_reacquires_when_the_talker_moves(mode, rng):
    """The talker jumps from 0 to 60 deg: the lock breaks and a new one forms on 60 deg."""
    controller = HeadController(HeadControllerConfig(mode=mode))
    neck = make_neck(0.0)

    def talker(t_s):
        return 0.0 if t_s < 8.0 else math.radians(60.0)

    trace = run_closed_loop(controller, neck, talker_world_rad=talker, duration_s=18.0,
                            rng=rng)
    assert len(trace.lock_times_s) == 2
    assert trace.lock_times_s[1] > 8.0
    assert trace.iterations_to_lock[1] <= 3
    assert math.degrees(controller.talker_world_rad) == pytest.approx(60.0, abs=6.0)
    expected_yaw = 60.0 if mode == 'track' else (60.0 - 50.0 if controller.ear == 'left'
                                                 else 60.0 + 50.0)
    expected_yaw = min(expected_yaw, 90.0)
    assert math.degrees(neck.yaw_rad) == pytest.approx(expected_yaw, abs=6.0)


def test_talker_beyond_the_limits_clamps_and_does_not_hunt(rng):
    """
    A talker at 150 deg with limits +-90: the head stops at the limit and stays there.

    Two commands: the exploratory turn (by the lateral angle, 30 deg), then to the limit.
    """
    controller = HeadController(HeadControllerConfig(mode='track'))
    neck = make_neck(0.0)

    def exact(rel, _rng):
        return rel, 1e-4

    trace = run_closed_loop(controller, neck, talker_world_rad=lambda t: math.radians(150.0),
                            duration_s=10.0, rng=rng, ssl_model=exact)
    assert math.degrees(neck.yaw_rad) == pytest.approx(90.0, abs=0.01)
    assert not controller.locked and len(trace.commands) == 2
    assert controller.front_back == 'rear'
    assert controller.drops['at_limit'] > 0


def test_noisy_ssl_model_is_worse_at_the_sides(rng):
    """The SSL model used above is accurate in front and noisier at 90 deg (Sec. IV-B)."""
    front = [noisy_ssl_model(0.0, rng)[0] for _ in range(500)]
    side = [noisy_ssl_model(math.pi / 2, rng)[0] - math.pi / 2 for _ in range(500)]
    assert np.std(np.degrees(front)) < 1.5 < np.std(np.degrees(side))


def test_lock_statistics_by_start_offset():
    """
    Fig. 10a protocol: every trial locks within 3 iterations.

    The paper's talkers stand in front: known to be there, 1 iteration at 0 deg. Not known
    (the default), a talker straight ahead costs the exploratory turn and the turn back.
    """
    stats = lock_statistics((0, 45, 90), trials=4, seed=7, duration_s=8.0, explore_step_deg=0.0)
    assert stats[0.0] == [1, 1, 1, 1]
    assert all(r is not None and r <= 3 for runs in stats.values() for r in runs)
    assert np.mean(stats[90.0]) >= np.mean(stats[0.0])
    explored = lock_statistics((0, 45, 90), trials=4, seed=7, duration_s=8.0)
    assert explored[0.0] == [3, 3, 3, 3]
    assert all(r is not None and r <= 3 for runs in explored.values() for r in runs)


def lateral_bias_model(head_azimuth_rad, rng):
    """Return an SSL that reads lateral talkers 30 deg too far to the front (beyond 40 deg)."""
    estimate, variance = noisy_ssl_model(head_azimuth_rad, rng)
    if abs(head_azimuth_rad) > math.radians(40.0):
        estimate -= math.copysign(math.radians(30.0), head_azimuth_rad)
    return estimate, variance


def test_listen_is_stable_with_a_biased_ssl_at_the_ear_and_still_reacquires(rng):
    """A 30-deg bias at the ear is not a moving talker; a real move (at 15 s) still is."""
    controller = HeadController(HeadControllerConfig(mode='listen', preferred_ear='left'))
    neck = make_neck(0.0)

    def talker(t_s):
        return math.radians(-20.0) if t_s < 15.0 else math.radians(40.0)

    trace = run_closed_loop(controller, neck, talker_world_rad=talker, duration_s=28.0,
                            rng=rng, ssl_model=lateral_bias_model)
    first_phase = [t for t in trace.lock_times_s if t < 15.0]
    assert len(first_phase) == 1, 'the biased reading at the ear must not break the lock'
    assert len(trace.lock_times_s) == 2 and controller.state == 'listening'
    assert math.degrees(controller.talker_world_rad) == pytest.approx(40.0, abs=6.0)
    assert 40.0 - math.degrees(neck.yaw_rad) == pytest.approx(50.0, abs=6.0)
