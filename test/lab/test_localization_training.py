"""Tests of the training recipe's room poses and of the shipped model with the head turned."""

from dataclasses import replace

from binaural_ssl.audio import resample
from binaural_ssl.errors import ParameterError
from binaural_ssl.lab.recipe import ONE_BOX, TrainingRecipe
from binaural_ssl.lab.sim.head import load_head
from binaural_ssl.lab.sim.render import render_source
from binaural_ssl.lab.sim.room import RoomConfig
from binaural_ssl.lab.training import _render_posed, _room_pose
from binaural_ssl.localization import Localizer
import numpy as np
import pytest


def test_room_poses_are_seeded_and_keep_the_source_in_the_room():
    """Poses repeat from a seed, stay in range and leave room for a source at 1.6 m."""
    recipe = TrainingRecipe(**ONE_BOX, room_yaw_range_deg=180.0, room_position_jitter_m=0.8,
                            room_default_pose_fraction=0.5)
    room = RoomConfig(rt60_s=0.3)

    def draw(seed):
        rng = np.random.default_rng(seed)
        return [_room_pose(room, recipe, distance_m=1.6, rng=rng) for _ in range(200)]

    poses = draw(4)
    assert [(r.head_m, y) for r, y in poses] == [(r.head_m, y) for r, y in draw(4)]
    plain = [r == room and y == 0.0 for r, y in poses]
    assert 0.35 < np.mean(plain) < 0.65          # the default pose, about half the time
    poses = [p for p, is_plain in zip(poses, plain) if not is_plain]
    yaws = np.array([y for _, y in poses])
    assert np.all(np.abs(yaws) <= 180.0) and yaws.min() < -150.0 and yaws.max() > 150.0
    heads = np.array([r.head_m for r, _ in poses])
    centre = np.array(room.head_m)
    assert np.all(np.abs(heads[:, :2] - centre[:2]) <= 0.8 + 1e-9)
    assert np.all(heads[:, :2] >= 1.8 - 1e-9)
    assert np.all(heads[:, :2] <= np.array(room.size_m[:2]) - 1.8 + 1e-9)
    assert np.ptp(heads[:, 0]) > 1.0 and np.ptp(heads[:, 1]) > 0.5
    fixed = replace(recipe, room_yaw_range_deg=0.0, room_position_jitter_m=0.0)
    assert not fixed.randomizes_room_pose and recipe.randomizes_room_pose
    same, yaw = _room_pose(room, fixed, distance_m=1.6, rng=np.random.default_rng(1))
    assert same == room and yaw == 0.0


def test_room_size_jitter_draws_other_boxes_and_moves_the_head_with_them():
    """Posed renders scale length and width within +-jitter; the head moves with the box."""
    recipe = TrainingRecipe(**ONE_BOX, room_yaw_range_deg=0.0, room_position_jitter_m=0.0,
                            room_size_jitter=0.3)
    assert recipe.randomizes_room_pose
    room = RoomConfig(rt60_s=0.4)
    rng = np.random.default_rng(7)
    rooms = [_room_pose(room, recipe, distance_m=1.6, rng=rng)[0] for _ in range(100)]
    sizes = np.array([r.size_m for r in rooms])
    ratio = sizes[:, :2] / np.array(room.size_m[:2])
    # Never narrower than 2 x (1.6 m + 0.5 m): the shrunk width (5 m x 0.7) is raised to it.
    assert np.all(sizes[:, :2] >= 4.2 - 1e-9) and np.all(ratio <= 1.3 + 1e-9)
    assert np.all((ratio >= 0.7 - 1e-9) | (sizes[:, :2] == 4.2)) and np.ptp(ratio[:, 0]) > 0.3
    assert np.all(sizes[:, 2] == room.size_m[2])
    assert all(r.head_m == RoomConfig(rt60_s=0.4, size_m=r.size_m).head_m for r in rooms)
    assert all(r.rt60_s == room.rt60_s for r in rooms)


@pytest.mark.parametrize('field, value', [('room_poses_per_angle', 0),
                                          ('room_yaw_range_deg', 181.0),
                                          ('room_position_jitter_m', -0.1),
                                          ('room_default_pose_fraction', 1.5),
                                          ('room_size_jitter', 0.6)])
def test_bad_pose_settings_are_rejected(field, value):
    """Out-of-range pose settings raise ParameterError naming the field."""
    with pytest.raises(ParameterError, match=field):
        TrainingRecipe(**{field: value})


def test_posed_render_at_the_default_pose_equals_render_source():
    """With yaw 0 in the default room the training render is the simulator's render_source."""
    head = load_head('kemar')
    room = RoomConfig(rt60_s=0.25)
    mono = np.random.default_rng(3).standard_normal(4000).astype(np.float32)
    ours = _render_posed(mono, azimuth_deg=30.0, head=head, room=room, head_yaw_deg=0.0,
                         sample_rate_hz=16000, speech_db_spl=62.0, ego_noise_db_spl=60.0,
                         distance_m=1.6, rng=np.random.default_rng(8))
    sims = render_source(mono, source_rate_hz=16000, azimuth_deg=30.0, head=head, room=room,
                         speech_db_spl=62.0, ego_noise_db_spl=60.0,
                         rng=np.random.default_rng(8))
    np.testing.assert_allclose(ours, sims, atol=1e-6)


def test_shipped_model_with_the_head_turned_in_a_room():
    """A talker straight ahead of a head turned in a room (+-15, +-30 deg) is placed ahead."""
    from binaural_ssl.lab.sim import tts

    utterances = [u for u in tts.shipped_utterances() if u.voice in tts.EVAL_VOICES]
    head = load_head('kemar')
    room = RoomConfig(rt60_s=0.3)
    localizer = Localizer.from_file(None)
    errors = []
    for utterance in utterances[:2]:
        mono, rate = tts.load_utterance(utterance)
        mono = resample(mono[:, None], from_rate_hz=rate, to_rate_hz=16000)[:, 0]
        mono = np.concatenate([np.zeros(8000, np.float32), mono])
        for head_yaw_deg in (-30.0, -15.0, 15.0, 30.0):
            audio = _render_posed(mono, azimuth_deg=0.0, head=head, room=room,
                                  head_yaw_deg=head_yaw_deg, sample_rate_hz=16000,
                                  speech_db_spl=60.0, ego_noise_db_spl=None, distance_m=1.6,
                                  rng=np.random.default_rng(11))
            localizer.reset()
            estimates = localizer.process(audio) + localizer.flush()
            errors += [abs(e.azimuth_deg) for e in estimates if e.active]
    # The model trained at yaw 0 only placed 56 % of these windows within half a bin.
    assert len(errors) >= 40
    assert np.mean(np.array(errors) < 7.5) >= 0.75
