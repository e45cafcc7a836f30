"""The snr listening policy: predicted better-ear SNR, the yaw that maximizes it, hysteresis."""

import math

from binaural_ssl.control import HeadController, HeadControllerConfig, with_changes
from binaural_ssl.control.listening import (best_listening_yaw, better_ear, EarGain,
                                            load_ear_gain)
from binaural_ssl.errors import ModelError, ParameterError
import numpy as np
import pytest

AZIMUTHS = np.arange(-180.0, 181.0, 10.0)


def cardioid(best_deg: float = 60.0, depth_db: float = 10.0) -> EarGain:
    """Return a left ear hearing best at ``best_deg`` (left), ``depth_db`` less behind."""
    return EarGain(AZIMUTHS, depth_db / 2 * np.cos(np.radians(AZIMUTHS - best_deg)),
                   head='cardioid')


def test_the_right_ear_mirrors_the_left():
    gain = cardioid()
    assert gain.ear_db('left', 60.0) == pytest.approx(5.0)
    assert gain.ear_db('right', -60.0) == pytest.approx(5.0)
    assert gain.ear_db('left', 420.0) == pytest.approx(5.0)          # wrapped


def test_without_a_directional_noise_the_ears_best_angle_wins():
    """Diffuse noise or the head's fan: the talker ends at the ear's best angle, in the limits."""
    choice = best_listening_yaw(cardioid(), talker_world_rad=math.radians(20.0),
                                noise_world_rad=None, yaw_min_rad=math.radians(-90),
                                yaw_max_rad=math.radians(90))
    # Left ear: talker at +60 head-relative means yaw -40; right ear: yaw +80. Both equal;
    # the tie goes to the smaller turn away from the talker (|-40 - 20| = 60 = |80 - 20|),
    # then the left ear.
    assert choice.ear == 'left' and math.degrees(choice.yaw_rad) == pytest.approx(-40.0)
    assert choice.snr_db == pytest.approx(5.0)


def test_a_noise_source_turns_the_better_ear_away_from_it():
    """Noise at +90 (world), talker at 0: the right ear listens; the best of every yaw."""
    gain = cardioid(depth_db=20.0)
    noise = math.radians(90.0)
    choice = best_listening_yaw(gain, talker_world_rad=0.0, noise_world_rad=noise,
                                yaw_min_rad=math.radians(-90), yaw_max_rad=math.radians(90))
    assert choice.ear == 'right'
    yaws = np.radians(np.arange(-90.0, 90.5, 1.0))
    brute = max(better_ear(gain, y, talker_world_rad=0.0, noise_world_rad=noise).snr_db
                for y in yaws)
    assert choice.snr_db == pytest.approx(brute)
    facing = better_ear(gain, 0.0, talker_world_rad=0.0, noise_world_rad=noise)
    assert choice.snr_db >= facing.snr_db
    # The right ear's gain toward the talker minus toward the noise, at that yaw.
    yaw_deg = math.degrees(choice.yaw_rad)
    expected = gain.ear_db('right', -yaw_deg) - gain.ear_db('right', 90.0 - yaw_deg)
    assert choice.snr_db == pytest.approx(float(expected))


def test_the_choice_stays_within_the_limits():
    choice = best_listening_yaw(cardioid(), talker_world_rad=math.radians(80.0),
                                noise_world_rad=None, yaw_min_rad=math.radians(-10),
                                yaw_max_rad=math.radians(10))
    assert -10.0 - 1e-9 <= math.degrees(choice.yaw_rad) <= 10.0 + 1e-9


def test_a_broken_gain_table_is_one_model_error(tmp_path, monkeypatch):
    with pytest.raises(ModelError, match='ascend over'):
        EarGain(np.array([0.0, 10.0, 20.0]), np.zeros(3))
    with pytest.raises(ModelError, match='no ear gain table'):
        load_ear_gain('no-such-head')


def test_the_shipped_kemar_table_has_the_pinna_gain_off_the_nose():
    """The left ear of KEMAR hears a source on its own side louder than one on the other."""
    gain = load_ear_gain('kemar')
    assert float(gain.ear_db('left', 60.0)) > float(gain.ear_db('left', -60.0)) + 3.0


def locked_listening(config: HeadControllerConfig, gain: EarGain) -> tuple[HeadController, float]:
    """Lock a controller in listen mode on a talker straight ahead; return it and its target."""
    controller = HeadController(config, ear_gain=gain)
    target = controller.on_estimate(0.0, yaw_at_window_rad=0.0, stamp_s=1.0, now_s=1.0)
    return controller, target


def test_listen_mode_with_the_snr_policy_holds_the_best_yaw_and_reports_it():
    gain = cardioid()
    config = HeadControllerConfig(mode='listen', listening_policy='snr', explore_step_deg=0.0,
                                  noise_azimuth_deg=90.0)
    controller, target = locked_listening(config, gain)
    best = best_listening_yaw(gain, talker_world_rad=0.0, noise_world_rad=math.radians(90),
                              yaw_min_rad=config.yaw_min_rad, yaw_max_rad=config.yaw_max_rad)
    assert target == pytest.approx(best.yaw_rad) and controller.ear == best.ear
    status = controller.status()
    assert status['listening_policy'] == 'snr' and status['noise_azimuth_deg'] == 90.0
    assert status['predicted_snr_db'] == pytest.approx(best.snr_db, abs=0.01)
    assert status['predicted_gain_over_facing_db'] >= 0.0


def test_hysteresis_keeps_the_yaw_for_a_small_change_and_moves_for_a_large_one():
    gain = cardioid()
    config = HeadControllerConfig(mode='listen', listening_policy='snr', explore_step_deg=0.0,
                                  noise_azimuth_deg=90.0, snr_hysteresis_db=3.0)
    controller, target = locked_listening(config, gain)
    controller.target_rad = target
    small = controller.set_config(with_changes(config, noise_azimuth_deg=85.0), now_s=2.0)
    assert small is None or small == pytest.approx(target)            # not worth moving
    large = controller.set_config(with_changes(config, noise_azimuth_deg=-90.0), now_s=3.0)
    assert large is not None and controller.ear == 'left'             # noise moved across


def test_the_offset_policy_is_unchanged_by_default():
    config = HeadControllerConfig(mode='listen', explore_step_deg=0.0)
    assert config.listening_policy == 'offset' and math.isnan(config.noise_azimuth_deg)
    controller, target = locked_listening(config, cardioid())
    assert abs(math.degrees(target)) == pytest.approx(config.listening_offset_deg)


def test_bad_policy_settings_are_one_line_errors():
    with pytest.raises(ParameterError, match='listening_policy must be one of offset, snr'):
        HeadControllerConfig(listening_policy='loudest')
    with pytest.raises(ParameterError, match='noise_azimuth_deg must be between -180 and 180'):
        HeadControllerConfig(noise_azimuth_deg=200.0)
    HeadControllerConfig(noise_azimuth_deg=math.nan)                  # NaN: no noise source


def test_a_steady_source_is_found_and_a_spread_field_is_not():
    """Estimates that agree make a directional source; spread ones (the fan) do not."""
    from binaural_ssl.control.listening import NoiseField

    field = NoiseField(memory_s=10.0)
    for k, deg in enumerate((88.0, 92.0, 90.0)):
        field.add(math.radians(deg), yaw_rad=0.0, stamp_s=float(k))
    assert field.direction_rad() is None                              # three are too few
    field.add(math.radians(91.0), yaw_rad=0.0, stamp_s=3.0)
    assert math.degrees(field.direction_rad()) == pytest.approx(90.0, abs=1.5)
    spread = NoiseField()
    for k, deg in enumerate((-60.0, 10.0, 70.0, -20.0, 40.0)):
        spread.add(math.radians(deg), yaw_rad=0.0, stamp_s=float(k))
    assert spread.direction_rad() is None and spread.summary()[1] < 0.9
    field.add(math.radians(-90.0), yaw_rad=0.0, stamp_s=30.0)       # the old ones expire
    assert field.summary()[2] == 1


def test_a_source_behind_the_nose_plane_stays_one_source_as_the_head_turns():
    """A frontal model reports a source at world +120 as +60 at rest and +60 at yaw +60."""
    from binaural_ssl.control.listening import NoiseField

    field = NoiseField()
    for k, (yaw_deg, head_deg) in enumerate(((0.0, 60.0), (0.0, 61.0), (60.0, 60.0),
                                             (60.0, 59.0), (30.0, 89.0))):
        field.add(math.radians(head_deg), yaw_rad=math.radians(yaw_deg), stamp_s=float(k))
    assert math.degrees(field.direction_rad()) == pytest.approx(120.0, abs=1.0)


def test_the_snr_policy_turns_away_from_a_noise_it_measured():
    """No noise configured: noise estimates that agree (world +90) move the listening yaw."""
    gain = cardioid(depth_db=20.0)
    config = HeadControllerConfig(mode='listen', listening_policy='snr', explore_step_deg=0.0)
    controller, target = locked_listening(config, gain)
    assert controller.status()['noise_source'] == 'none'
    moved = None
    for k in range(4):       # the head still at `target`: head-relative = world - yaw
        moved = controller.on_noise_estimate(math.radians(90.0) - target, yaw_at_window_rad=target,
                                             stamp_s=2.0 + k, now_s=2.0 + k) or moved
    status = controller.status()
    assert status['noise_source'] == 'measured'
    assert status['noise_azimuth_deg'] == pytest.approx(90.0, abs=0.01)
    best = best_listening_yaw(gain, talker_world_rad=0.0, noise_world_rad=math.radians(90),
                              yaw_min_rad=config.yaw_min_rad, yaw_max_rad=config.yaw_max_rad)
    assert controller.target_rad == pytest.approx(best.yaw_rad) and controller.ear == best.ear
    assert moved is not None or target == pytest.approx(best.yaw_rad)


@pytest.mark.parametrize('head_deg', [90.0, 85.0, 95.0])
def test_estimates_at_the_known_noise_source_are_dropped_not_followed(head_deg):
    """A source at world +90 (head at rest): estimates there or at its mirror do not move it."""
    config = HeadControllerConfig(explore_step_deg=0.0, noise_azimuth_deg=90.0,
                                  noise_exclusion_deg=15.0)
    controller = HeadController(config)
    for k in range(3):
        assert controller.on_estimate(math.radians(head_deg), yaw_at_window_rad=0.0,
                                      stamp_s=1.0 + k) is None
    assert controller.drops['noise_source'] == 3 and controller.target_rad is None
    target = controller.on_estimate(math.radians(40.0), yaw_at_window_rad=0.0, stamp_s=5.0)
    assert target == pytest.approx(math.radians(40.0))                # the talker is followed
    # After the turn the source lies at +50 deg head-relative, and is still recognized.
    assert controller.on_estimate(math.radians(50.0), yaw_at_window_rad=target,
                                  stamp_s=9.0) is None
    assert controller.drops['noise_source'] == 4


def test_noise_exclusion_needs_a_known_source_and_is_off_by_default():
    """Off by default; on, without a configured or measured source nothing is dropped."""
    assert HeadControllerConfig().noise_exclusion_deg == 0.0
    config = HeadControllerConfig(explore_step_deg=0.0, noise_exclusion_deg=15.0)
    controller = HeadController(config)
    target = controller.on_estimate(math.radians(90.0), yaw_at_window_rad=0.0, stamp_s=1.0)
    assert target == pytest.approx(math.radians(90.0))
    with pytest.raises(ParameterError, match='noise_exclusion_deg must be between 0 and 90'):
        HeadControllerConfig(noise_exclusion_deg=120.0)
