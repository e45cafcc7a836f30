"""Unit tests of HeadControllerConfig and HeadController (no ROS)."""

import math

from binaural_ssl.control import HeadController, HeadControllerConfig, with_changes
from binaural_ssl.errors import ParameterError
import pytest

R = math.radians
# Tests of the lock logic itself start from a talker known to be in front (no exploration).
FRONT_ONLY = {'explore_step_deg': 0.0}


def deg(value_rad):
    """Convert to degrees (None stays None)."""
    return None if value_rad is None else math.degrees(value_rad)


def fresh(controller):
    """Mark both inputs of the watchdog fresh."""
    controller.update_watchdog(joint_state_age_s=0.0, ssl_age_s=0.0)
    return controller


@pytest.mark.parametrize('changes, match', [
    ({'mode': 'dance'}, 'mode must be one of track, listen, hold'),
    ({'preferred_ear': 'middle'}, 'preferred_ear must be one of'),
    ({'listening_offset_deg': 120.0},
     'listening_offset_deg must be between 0 and 90 deg, got 120'),
    ({'max_velocity_deg_s': 0.0}, 'max_velocity_deg_s must be between 1 and 720 deg/s, got 0'),
    ({'yaw_min_deg': 10.0, 'yaw_max_deg': 0.0}, 'yaw_min_deg must be below yaw_max_deg'),
    ({'dead_band_deg': float('nan')}, 'dead_band_deg must be between'),
    ({'reacquire_count': 1.5}, 'reacquire_count must be an integer'),
    ({'gain': True}, 'gain must be a number'),
    ({'dead_band_deg': 30.0, 'reacquire_deg': 20.0}, 'reacquire_deg must be above dead_band'),
])
def test_config_rejects_bad_values(changes, match):
    """Bad values name the value and the bound."""
    with pytest.raises(ParameterError, match=match):
        HeadControllerConfig(**changes)


def test_with_changes_validates_and_rejects_unknown_names():
    """with_changes is the runtime parameter validator."""
    config = with_changes(HeadControllerConfig(), mode='listen', listening_offset_deg=45.0)
    assert config.mode == 'listen' and config.listening_offset_deg == 45.0
    with pytest.raises(ParameterError, match='unknown head controller parameter'):
        with_changes(config, speed=3)
    with pytest.raises(ParameterError, match='yaw_max_deg must be between'):
        with_changes(config, yaw_max_deg=200.0)


def test_estimate_is_read_with_the_yaw_at_its_window():
    """An estimate from before a turn, delivered after it, gives the talker's true bearing."""
    controller = fresh(HeadController(HeadControllerConfig(mode='track')))
    # Window ending at t=1 s, head at yaw 0 then, talker 40 deg left: turn to 40 deg.
    target = controller.on_estimate(R(40.0), yaw_at_window_rad=0.0, stamp_s=1.0)
    assert deg(target) == pytest.approx(40.0)
    # The head has reached 40 deg; a window ending at 3 s (head at 40 deg during it) sees the
    # talker at +1 deg: it is read as world 41 deg, inside the dead band -> locked, no move.
    assert controller.on_estimate(R(1.0), yaw_at_window_rad=R(40.0), stamp_s=3.0) is None
    assert controller.locked and controller.iterations_to_lock == 2
    assert deg(controller.talker_world_rad) == pytest.approx(41.0)


def test_latest_yaw_would_be_wrong_but_window_yaw_is_right():
    """Reading +40 deg with yaw 0 (at its window) is world 40; with yaw 40 it would be 80."""
    controller = fresh(HeadController(HeadControllerConfig(mode='track', gain=1.0)))
    controller.on_estimate(R(40.0), yaw_at_window_rad=R(0.0), stamp_s=10.0, now_s=10.0)
    # A window that started after the command but while the head still sat at 0 (latency).
    target = controller.on_estimate(R(40.0), yaw_at_window_rad=R(0.0), stamp_s=10.6,
                                    now_s=10.7)
    assert target is None  # same target (40 deg), no new command
    assert deg(controller.target_rad) == pytest.approx(40.0)


def test_superseded_and_moving_windows_are_dropped():
    """Windows begun before the last command, or smeared by motion, do not count."""
    controller = fresh(HeadController(HeadControllerConfig(mode='track', ssl_window_s=0.5)))
    controller.on_estimate(R(30.0), yaw_at_window_rad=0.0, stamp_s=1.0, now_s=1.05)
    assert controller.on_estimate(R(30.0), yaw_at_window_rad=0.0, stamp_s=1.25,
                                  now_s=1.3) is None
    assert controller.drops['superseded'] == 1
    assert controller.on_estimate(R(10.0), yaw_at_window_rad=R(20.0), stamp_s=1.75,
                                  yaw_sweep_rad=R(15.0)) is None
    assert controller.drops['moving'] == 1
    assert controller.iterations == 1


def test_uncertain_and_invalid_estimates_are_dropped():
    """Too wide or non-finite estimates are counted and ignored."""
    controller = fresh(HeadController(HeadControllerConfig(max_std_deg=20.0)))
    assert controller.on_estimate(R(30.0), yaw_at_window_rad=0.0, stamp_s=1.0,
                                  variance_rad2=R(30.0) ** 2) is None
    assert controller.on_estimate(float('nan'), yaw_at_window_rad=0.0, stamp_s=2.0) is None
    assert controller.drops == {'uncertain': 1, 'invalid': 1}
    assert controller.target_rad is None and controller.state == 'idle'


def test_lock_is_stable_against_one_outlier_and_breaks_on_two():
    """One estimate beyond reacquire_deg is an outlier; reacquire_count of them re-acquire."""
    controller = fresh(HeadController(HeadControllerConfig(reacquire_deg=25.0,
                                                           reacquire_count=2, **FRONT_ONLY)))
    controller.on_estimate(R(2.0), yaw_at_window_rad=0.0, stamp_s=1.0)
    assert controller.locked and controller.iterations_to_lock == 1
    assert controller.on_estimate(R(10.0), yaw_at_window_rad=0.0, stamp_s=2.0) is None
    assert controller.on_estimate(R(50.0), yaw_at_window_rad=0.0, stamp_s=3.0) is None
    assert controller.locked and controller.drops['outlier'] == 1
    assert controller.on_estimate(R(2.0), yaw_at_window_rad=0.0, stamp_s=4.0) is None
    assert controller.on_estimate(R(50.0), yaw_at_window_rad=0.0, stamp_s=5.0) is None
    target = controller.on_estimate(R(52.0), yaw_at_window_rad=0.0, stamp_s=6.0)
    assert not controller.locked and deg(target) == pytest.approx(52.0)
    assert controller.state == 'acquiring' and controller.iterations == 1


@pytest.mark.parametrize('goal_deg, expected_deg', [(30.0, 30.0), (120.0, 90.0),
                                                    (-170.0, -90.0), (400.0, 40.0)])
@pytest.mark.parametrize('mode', ['track', 'listen', 'hold'])
def test_goal_turns_the_head_in_every_mode_clamped(mode, goal_deg, expected_deg):
    """Goals work in every mode and are wrapped, then clamped to the limits."""
    controller = fresh(HeadController(HeadControllerConfig(mode=mode)))
    assert deg(controller.on_goal(R(goal_deg), now_s=1.0)) == pytest.approx(expected_deg)
    assert controller.state == ('hold' if mode == 'hold' else 'goal')
    with pytest.raises(ParameterError, match='finite'):
        controller.on_goal(float('inf'))


def test_goal_releases_the_lock_then_track_returns_to_the_talker():
    """After a goal the next estimates re-acquire the talker (track keeps tracking)."""
    controller = fresh(HeadController(HeadControllerConfig(**FRONT_ONLY)))
    controller.on_estimate(R(1.0), yaw_at_window_rad=0.0, stamp_s=1.0)
    assert controller.locked
    controller.on_goal(R(45.0), now_s=2.0)
    assert not controller.locked
    target = controller.on_estimate(R(-44.0), yaw_at_window_rad=R(45.0), stamp_s=4.0)
    assert deg(target) == pytest.approx(1.0)


def test_hold_ignores_estimates():
    """Hold mode moves only on goals."""
    controller = fresh(HeadController(HeadControllerConfig(mode='hold')))
    assert controller.on_estimate(R(40.0), yaw_at_window_rad=0.0, stamp_s=1.0) is None
    assert controller.drops['hold'] == 1 and controller.target_rad is None


def test_stale_joint_states_hold_still_and_resume():
    """With stale joint states estimates are dropped with a reason; fresh ones resume."""
    controller = HeadController()
    reason = controller.update_watchdog(joint_state_age_s=2.0, ssl_age_s=0.1)
    assert reason.startswith('joint_states_stale') and 'timeout 0.5 s' in reason
    assert controller.on_estimate(R(40.0), yaw_at_window_rad=0.0, stamp_s=1.0) is None
    assert controller.drops['joint_states_stale'] == 1
    assert controller.status()['reason'].startswith('joint_states_stale')
    assert controller.update_watchdog(joint_state_age_s=0.01, ssl_age_s=0.1) is None
    assert deg(controller.on_estimate(R(40.0), yaw_at_window_rad=0.0,
                                      stamp_s=2.0)) == pytest.approx(40.0)


def test_no_ssl_is_reported():
    """No SSL for ssl_timeout_s is reported (but not in hold mode)."""
    controller = HeadController(HeadControllerConfig(ssl_timeout_s=3.0))
    assert controller.update_watchdog(joint_state_age_s=0.0, ssl_age_s=None).startswith(
        'no_ssl: /ssl/azimuth never received')
    assert 'none for 4.0 s' in controller.update_watchdog(joint_state_age_s=0.0, ssl_age_s=4.0)
    assert controller.update_watchdog(joint_state_age_s=0.0, ssl_age_s=1.0) is None
    controller.set_config(with_changes(controller.config, mode='hold'))
    assert controller.update_watchdog(joint_state_age_s=0.0, ssl_age_s=None) is None


def test_switching_to_listen_while_locked_presents_the_ear():
    """Switch track -> listen with a lock: turn to the offset; listen -> track faces the talker."""
    controller = fresh(HeadController(HeadControllerConfig(listening_offset_deg=50.0)))
    controller.on_estimate(R(-20.0), yaw_at_window_rad=R(30.0), stamp_s=1.0)
    controller.on_estimate(R(0.5), yaw_at_window_rad=R(10.0), stamp_s=3.0)
    assert controller.locked
    target = controller.set_config(with_changes(controller.config, mode='listen'), now_s=4.0)
    # The acquisition started at yaw 30 deg with the talker on the right: the right ear.
    assert controller.ear == 'right'
    assert deg(target) == pytest.approx(10.5 + 50.0)
    target = controller.set_config(with_changes(controller.config, preferred_ear='left'))
    assert deg(target) == pytest.approx(10.5 - 50.0) and controller.ear == 'left'
    target = controller.set_config(with_changes(controller.config, mode='track'))
    assert deg(target) == pytest.approx(10.5) and controller.state == 'locked'
    assert controller.set_config(with_changes(controller.config, mode='hold')) is None
    assert not controller.locked and controller.state == 'hold'


def test_auto_ear_prefers_the_side_within_limits():
    """A talker at 60 deg: the left-ear yaw 10 is within +-90, the right-ear yaw 110 is not."""
    controller = fresh(HeadController(HeadControllerConfig(mode='listen', **FRONT_ONLY)))
    controller.on_estimate(R(0.0), yaw_at_window_rad=R(60.0), stamp_s=1.0)
    assert controller.ear == 'left' and deg(controller.target_rad) == pytest.approx(10.0)


def test_new_limits_clamp_the_current_target():
    """Narrowing the limits below the current target moves the head inside them."""
    controller = fresh(HeadController())
    controller.on_goal(R(80.0))
    target = controller.set_config(with_changes(controller.config, yaw_max_deg=45.0))
    assert deg(target) == pytest.approx(45.0)


def test_move_duration_respects_the_velocity_limit():
    """time_from_start = distance / max velocity, at least min_move_duration_s."""
    controller = HeadController(HeadControllerConfig(max_velocity_deg_s=60.0,
                                                     min_move_duration_s=0.1))
    assert controller.move_duration_s(R(90.0), R(-30.0)) == pytest.approx(2.0)
    assert controller.move_duration_s(R(1.0), R(0.0)) == pytest.approx(0.1)


def test_status_is_json_ready():
    """The status dict has the documented keys with plain values."""
    import json

    controller = fresh(HeadController())
    controller.on_estimate(R(30.0), yaw_at_window_rad=0.0, stamp_s=1.0)
    status = json.loads(json.dumps(controller.status()))
    assert status['mode'] == 'track' and status['state'] == 'acquiring'
    assert status['target_deg'] == pytest.approx(30.0) and status['locked'] is False
    assert set(status) >= {'mode', 'locked', 'iterations', 'target_deg', 'reason'}
