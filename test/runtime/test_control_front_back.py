"""Front or back from an exploratory turn: the geometry, the controller's decision, the loop."""

import math

from binaural_ssl.angles import mirror_front_back_deg, wrap_deg
from binaural_ssl.control import HeadController, HeadControllerConfig, NeckSimulator
from binaural_ssl.control.front_back import Exploration, lateral_rad, Observation
from binaural_ssl.control.loop import run_closed_loop
import numpy as np
import pytest

R = math.radians


def frontal(world_deg, yaw_deg):
    """Return what a frontal model hears (deg): the lateral angle of the talker."""
    return math.degrees(lateral_rad(R(world_deg - yaw_deg)))


def fresh(config=None):
    """Return a controller with fresh watchdog inputs."""
    controller = HeadController(config or HeadControllerConfig())
    controller.update_watchdog(joint_state_age_s=0.0, ssl_age_s=0.0)
    return controller


def feed(controller, world_deg, yaw_deg, stamp_s, *, noise_deg=0.0):
    """Give the controller one frontal-model estimate of a talker; return the target (deg)."""
    target = controller.on_estimate(R(frontal(world_deg, yaw_deg) + noise_deg),
                                    yaw_at_window_rad=R(yaw_deg), stamp_s=stamp_s,
                                    variance_rad2=R(2.0) ** 2)
    return None if target is None else math.degrees(target)


@pytest.mark.parametrize('world_deg, yaw_deg', [(30, 0), (-60, 0), (150, 0), (-130, 20),
                                                (100, -40), (180, 10)])
def test_relative_azimuth_moves_against_the_turn_in_front_and_with_it_behind(world_deg,
                                                                             yaw_deg):
    """A turn by +d: a frontal talker's lateral angle moves by -d, a rear one's by +d."""
    d = 5.0
    before, after = frontal(world_deg, yaw_deg), frontal(world_deg, yaw_deg + d)
    in_front = abs(wrap_deg(world_deg - yaw_deg)) < 90.0
    assert after - before == pytest.approx(-d if in_front else d, abs=0.1)
    # The two readings of an estimate: the talker itself and its front/back mirror.
    obs = Observation(R(yaw_deg), R(before))
    candidates = sorted(round(float(wrap_deg(math.degrees(c)))) for c in obs.candidates())
    mirror = float(wrap_deg(yaw_deg + mirror_front_back_deg(world_deg - yaw_deg)))
    assert candidates == sorted([round(float(wrap_deg(world_deg))), round(mirror)])


@pytest.mark.parametrize('world_deg, expected', [(20, 'front'), (-45, 'front'), (150, 'rear'),
                                                 (-150, 'rear'), (110, 'rear'), (-120, 'rear')])
def test_score_of_one_turn_says_front_or_back(world_deg, expected):
    """After a 20-degree turn toward the talker's side the sign of the score is its side."""
    first = Observation(0.0, R(frontal(world_deg, 0.0)))
    turn = math.copysign(20.0, frontal(world_deg, 0.0))
    ex = Exploration(first, 0.0, R(turn))
    ex.later.append(Observation(R(turn), R(frontal(world_deg, turn))))
    assert (ex.score() > 3.0) == (expected == 'front')
    assert abs(ex.score()) > 3.0
    assert math.degrees(ex.world_rad(expected)) == pytest.approx(wrap_deg(world_deg), abs=1e-6)


def test_front_talker_turns_explores_and_locks():
    """At +30 deg: the exploratory turn is the turn to it; the next estimate says front."""
    controller = fresh()
    assert feed(controller, 30.0, 0.0, 1.0) == pytest.approx(30.0)
    assert controller.status()['front_back'] == 'exploring'
    assert feed(controller, 30.0, 30.0, 2.0) is None
    status = controller.status()
    assert controller.locked and status['front_back'] == 'front'
    assert status['front_back_world_deg'] == pytest.approx(30.0)
    assert status['explorations'] == 1 and status['front_back_decisions'] == {'front': 1}
    assert controller.iterations_to_lock == 2


def test_talker_straight_ahead_costs_a_step_and_the_turn_back():
    """Straight ahead (or behind) the step goes toward the roomier side, then back."""
    controller = fresh()
    assert feed(controller, 0.0, 0.0, 1.0) == pytest.approx(20.0)
    assert feed(controller, 0.0, 20.0, 1.5) == pytest.approx(0.0)
    assert controller.front_back == 'front'
    assert feed(controller, 0.0, 0.0, 2.0) is None and controller.locked


@pytest.mark.parametrize('world_deg, start_deg, limit_deg', [
    (150.0, 0.0, 90.0), (-150.0, 0.0, -90.0), (-130.0, 90.0, -90.0), (130.0, -90.0, 90.0),
    (180.0, 0.0, 90.0), (105.0, 0.0, 90.0)])
def test_rear_talker_goes_to_the_limit_on_its_side(world_deg, start_deg, limit_deg):
    """Behind the head, on either side, from the centre or from the other limit."""
    controller = fresh()
    first = feed(controller, world_deg, start_deg, 1.0)
    assert first is not None and controller.front_back == 'exploring'
    assert feed(controller, world_deg, first, 1.5) == pytest.approx(limit_deg)
    status = controller.status()
    assert status['front_back'] == 'rear' and status['state'] == 'acquiring'
    assert status['front_back_world_deg'] == pytest.approx(wrap_deg(world_deg), abs=1e-6)
    # At the limit the talker is heard in front of the head (the frontal model is right
    # there); it is still read as the talker found, so the head stays at the limit.
    assert feed(controller, world_deg, limit_deg, 2.0) is None
    assert controller.drops['at_limit'] == 1 and controller.front_back == 'rear'


def test_after_a_silence_a_talker_behind_is_explored_again():
    """The issue's case: +150 deg, then a new talker at -130 heard alike at the +90 limit."""
    controller = fresh()
    feed(controller, 150.0, 0.0, 1.0)
    assert feed(controller, 150.0, 30.0, 1.5) == pytest.approx(90.0)
    assert feed(controller, 150.0, 90.0, 2.0) is None      # at the limit, no gap: no step
    # After a silence the same talker is heard where expected: no step either.
    assert feed(controller, 150.0, 90.0, 3.0, noise_deg=6.0) is None
    # -130 at yaw 90 is heard at 40 deg, as a talker at 130: 20 deg from the one found.
    assert frontal(-130.0, 90.0) == pytest.approx(40.0)
    assert feed(controller, -130.0, 90.0, 4.5) == pytest.approx(70.0)   # after 1.5 s: step
    assert controller.front_back == 'exploring' and controller.explorations == 2
    assert feed(controller, -130.0, 70.0, 5.0) == pytest.approx(-90.0)
    assert controller.front_back == 'rear'
    assert controller.status()['front_back_world_deg'] == pytest.approx(-130.0)


def test_estimates_before_the_turn_do_not_decide():
    """A window heard before half of the exploratory turn is dropped as 'exploring'."""
    controller = fresh()
    feed(controller, 150.0, 0.0, 1.0)                     # turn to 30
    assert feed(controller, 150.0, 5.0, 1.6) is None
    assert controller.drops['exploring'] == 1 and controller.front_back == 'exploring'
    assert feed(controller, 150.0, 30.0, 2.5) == pytest.approx(90.0)


def test_an_unclear_estimate_waits_for_the_next():
    """A later estimate between the two predictions waits; the next one decides."""
    controller = fresh()
    assert feed(controller, 170.0, 0.0, 1.0) == pytest.approx(20.0)   # 10 deg heard
    # At yaw 20 front predicts -10 deg, rear +30 deg: +10 deg is as far from both.
    assert controller.on_estimate(R(10.0), yaw_at_window_rad=R(20.0), stamp_s=2.0,
                                  variance_rad2=R(2.0) ** 2) is None
    assert controller.front_back == 'exploring'
    assert feed(controller, 170.0, 20.0, 2.5) == pytest.approx(90.0)
    assert controller.front_back == 'rear'


def test_blocked_exploration_assumes_front():
    """With no room to turn (limits 5 deg apart), the estimate is taken as frontal."""
    controller = fresh(HeadControllerConfig(yaw_min_deg=-2.0, yaw_max_deg=3.0,
                                            dead_band_deg=1.0, reacquire_deg=10.0))
    assert feed(controller, 150.0, 0.0, 1.0) == pytest.approx(3.0)
    assert controller.front_back == 'assumed_front'


def test_goal_and_exploration_off_reset_the_decision():
    """A goal forgets the side; explore_step_deg 0 reads every estimate as frontal."""
    controller = fresh()
    feed(controller, 150.0, 0.0, 1.0)
    feed(controller, 150.0, 30.0, 2.0)
    assert controller.front_back == 'rear'
    controller.on_goal(0.0, now_s=3.0)
    assert controller.front_back == 'unresolved'
    off = fresh(HeadControllerConfig(explore_step_deg=0.0))
    assert feed(off, 150.0, 0.0, 1.0) == pytest.approx(30.0)
    assert off.status()['front_back'] == 'off' and off.explorations == 0


def test_a_new_talker_during_the_exploration_starts_it_again():
    """An estimate that fits neither side of the first talker is another talker."""
    controller = fresh()
    feed(controller, 150.0, 0.0, 1.0)                     # turn to 30
    # At yaw 30 a talker at -60 (heard -90): front predicts 0, rear 60 deg.
    assert feed(controller, -60.0, 30.0, 2.0) is not None
    assert controller.explorations == 2 and controller.front_back == 'exploring'


def make_neck(yaw_deg):
    """Return a neck like the mock neck's defaults."""
    return NeckSimulator(max_velocity_rad_s=R(60), max_acceleration_rad_s2=R(240),
                         yaw_min_rad=-math.pi / 2, yaw_max_rad=math.pi / 2,
                         initial_yaw_rad=R(yaw_deg), latency_s=0.02,
                         encoder_noise_rad=R(0.1), seed=1)


def noisy_frontal_model(std_deg):
    """Return an SSL model that hears only the lateral angle, with Gaussian noise."""
    def model(head_azimuth_rad, rng):
        estimate = lateral_rad(head_azimuth_rad) + R(float(rng.normal(0.0, std_deg)))
        return estimate, R(std_deg) ** 2
    return model


@pytest.mark.parametrize('std_deg', [2.0, 5.0])
def test_noisy_frontal_model_over_the_full_circle_ends_on_the_talkers_side(std_deg):
    """Talkers every 15 deg, head at 0: facing the talker, or at the limit on its side."""
    rng = np.random.default_rng(4)
    wrong = []
    for world_deg in range(-165, 181, 15):
        controller = HeadController(HeadControllerConfig())
        neck = make_neck(0.0)
        run_closed_loop(controller, neck, talker_world_rad=lambda t: R(world_deg),
                        duration_s=6.0, rng=rng, ssl_model=noisy_frontal_model(std_deg))
        yaw = math.degrees(neck.yaw_rad)
        goal = [90.0, -90.0] if world_deg == 180 else [max(-90.0, min(90.0, world_deg))]
        if min(abs(yaw - g) for g in goal) > 3.0 * std_deg + 5.0:
            wrong.append((world_deg, round(yaw, 1), controller.front_back))
    assert not wrong
