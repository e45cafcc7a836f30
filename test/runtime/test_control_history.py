"""Tests of YawHistory, NeckSimulator and the geometry helpers (no ROS)."""

import math

from binaural_ssl.control import (
    goal_direction_rad, NeckSimulator, quaternion_from_yaw, yaw_from_quaternion, YawHistory)
from binaural_ssl.errors import ParameterError
import pytest


def test_history_interpolates_and_bounds():
    """Linear interpolation inside, hold for a short gap after, None before/after."""
    history = YawHistory(max_age_s=2.0, max_gap_s=0.2)
    assert history.at(0.0) is None and history.sweep(0.0, 1.0) is None
    for k in range(11):
        history.add(k * 0.1, k * 0.01)
    assert history.at(0.55) == pytest.approx(0.055)
    assert history.at(1.1) == pytest.approx(0.1)
    assert history.at(1.3) is None
    assert history.at(-0.1) is None
    assert history.sweep(0.2, 0.5) == pytest.approx(0.03)
    assert history.sweep(-5.0, 0.5) == pytest.approx(0.05)


def test_history_forgets_old_samples_and_rejects_bad_ones():
    """Old samples are trimmed, non-monotonic and NaN samples rejected, a clock restart clears."""
    history = YawHistory(max_age_s=1.0)
    for k in range(50):
        history.add(k * 0.1, 0.0)
    assert len(history) == 11 and history.at(3.0) is None
    assert not history.add(4.8, 1.0) and not history.add(float('nan'), 1.0)
    assert history.rejected == 2
    assert history.add(0.0, 0.5)  # time went back by ~5 s: start over
    assert len(history) == 1 and history.latest() == (0.0, 0.5)
    with pytest.raises(ParameterError, match='max_age_s'):
        YawHistory(0.0)


def make_neck(**kwargs):
    """Return a neck with 60 deg/s, 240 deg/s^2 and +-90 deg limits."""
    args = {'max_velocity_rad_s': math.radians(60), 'max_acceleration_rad_s2': math.radians(240),
            'yaw_min_rad': -math.pi / 2, 'yaw_max_rad': math.pi / 2}
    args.update(kwargs)
    return NeckSimulator(**args)


def test_neck_respects_velocity_acceleration_and_reaches_target():
    """Speed and acceleration stay within the limits; the target is reached exactly."""
    neck = make_neck()
    neck.command(math.radians(60.0), 0.0)
    dt = 0.001
    velocities = []
    for _ in range(3000):
        neck.step(dt)
        velocities.append(neck.velocity_rad_s)
    accels = [(b - a) / dt for a, b in zip(velocities, velocities[1:])]
    assert max(abs(v) for v in velocities) <= math.radians(60.0) * 1.001
    # The last step snaps a residual speed below 2 a dt to 0: allow that one.
    assert sorted(abs(a) for a in accels)[-2] <= math.radians(240.0) * 1.001
    assert max(abs(a) for a in accels) <= 2 * math.radians(240.0) * 1.001
    assert neck.yaw_rad == pytest.approx(math.radians(60.0)) and not neck.moving


def test_neck_honours_duration_clamps_and_latency():
    """A slow trajectory takes its time; targets are clamped; latency delays the start."""
    neck = make_neck(latency_s=0.2)
    assert neck.command(math.radians(120.0), 6.0) == pytest.approx(math.pi / 2)
    neck.step(0.2)
    assert neck.yaw_rad == 0.0
    neck.step(3.0)
    assert 40.0 < math.degrees(neck.yaw_rad) < 50.0  # ~15 deg/s for 3 s
    neck.step(5.0)
    assert neck.yaw_rad == pytest.approx(math.pi / 2)
    with pytest.raises(ParameterError, match='finite position'):
        neck.command(float('nan'), 1.0)
    with pytest.raises(ParameterError, match='initial_yaw_rad must be between'):
        make_neck(initial_yaw_rad=3.0)


def test_encoder_noise_is_seeded():
    """Encoder noise has the given spread and repeats with the seed."""
    a = [make_neck(encoder_noise_rad=0.01, seed=5).measured_yaw_rad() for _ in range(3)]
    b = [make_neck(encoder_noise_rad=0.01, seed=5).measured_yaw_rad() for _ in range(3)]
    assert a == b and a[0] != 0.0
    assert make_neck().measured_yaw_rad() == 0.0


@pytest.mark.parametrize('yaw_deg', [-179.0, -90.0, 0.0, 30.0, 135.0])
def test_quaternion_round_trip(yaw_deg):
    """Round-trip yaw -> quaternion -> yaw (REP 103, about z)."""
    q = quaternion_from_yaw(math.radians(yaw_deg))
    assert math.degrees(yaw_from_quaternion(*q)) == pytest.approx(yaw_deg)
    scaled = tuple(2.0 * c for c in q)
    assert math.degrees(yaw_from_quaternion(*scaled)) == pytest.approx(yaw_deg)


def test_goal_direction():
    """Bearing of the position when non-zero, else the orientation's yaw."""
    assert math.degrees(goal_direction_rad((1.0, 1.0), (0, 0, 0, 1))) == pytest.approx(45.0)
    q = quaternion_from_yaw(math.radians(-30.0))
    assert math.degrees(goal_direction_rad((0.0, 0.0), q)) == pytest.approx(-30.0)
    with pytest.raises(ParameterError, match='must not be the zero quaternion'):
        goal_direction_rad((0.0, 0.0), (0.0, 0.0, 0.0, 0.0))
    with pytest.raises(ParameterError, match='orientation must be finite'):
        goal_direction_rad((0.0, 0.0), (0.0, 0.0, math.inf, 1.0))
    # Valid but huge components (a quaternion is normalized anyway): no overflow.
    assert math.degrees(goal_direction_rad((0.0, 0.0), (0.0, 0.0, 1e200, 1e200))) == \
        pytest.approx(90.0)
