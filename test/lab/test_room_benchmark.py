"""Tests of the unseen-room benchmark: the rooms it draws and the table it prints."""

from dataclasses import replace
import math

from binaural_ssl.errors import DataFormatError, ParameterError
from binaural_ssl.lab.benchmarks.room_benchmark import (
    _figures, compare, draw_rooms, format_comparison, format_table, read_windows,
    UNSEEN_MIN_ASPECT, UNSEEN_REGION)
from binaural_ssl.lab.experiments.common import write_csv
from binaural_ssl.lab.recipe import LAB_VARIETY, ONE_BOX, TRAINING_MAX_ASPECT, TrainingRecipe
from binaural_ssl.lab.sim.room import RoomConfig
from binaural_ssl.lab.training import _drawn_room, _talker_near_wall, simulated_dataset
import numpy as np
import pytest


def test_unseen_rooms_are_seeded_and_disjoint_from_every_training_draw():
    """Held-out rooms repeat from a seed, lie in their region and are never a training room."""
    rooms = draw_rooms(40, seed=3)
    assert rooms == draw_rooms(40, seed=3) and rooms != draw_rooms(40, seed=4)
    rng = np.random.default_rng(5)
    trained = [_drawn_room(RoomConfig(rt60_s=0.4), recipe, rng)[0] for _ in range(300)
               for recipe in (TrainingRecipe(), TrainingRecipe(**LAB_VARIETY))]
    assert max(max(r.size_m[:2]) / min(r.size_m[:2]) for r in trained) <= TRAINING_MAX_ASPECT
    assert TRAINING_MAX_ASPECT < UNSEEN_MIN_ASPECT
    for room in rooms:
        length, width, _ = room.size_m
        assert length / width >= UNSEEN_MIN_ASPECT - 0.01
        low, high = UNSEEN_REGION['rt60_s']
        assert low <= room.rt60_s <= high
        low, high = UNSEEN_REGION['fan_db_spl']
        assert low <= room.fan_db_spl <= high
        # Every frontal talker fits 0.3 m from the walls (RoomConfig and the source check).
        x, y, _ = room.head_position_m
        d = room.distance_m
        assert x + d <= length - 0.29 and d + 0.29 <= y <= width - d - 0.29
        room.room()
    # The default recipe renders one box, which is none of them.
    assert all(r.size_m != RoomConfig().size_m for r in rooms)
    with pytest.raises(ParameterError, match='rooms'):
        draw_rooms(0, seed=1)


def _rows(room, hits, misses, error_deg):
    """Return grid windows of one room: ``hits`` within the bin, ``misses`` without one."""
    rows = []
    for i in range(hits + misses):
        error = error_deg if i < hits else math.nan
        rows.append({'room': room, 'trial': i, 'kind': 'grid', 'truth_deg': 0.0,
                     'estimate_deg': error, 'flagged': False})
    return rows


def test_figures_and_table_report_the_targets_met_or_missed():
    """Pooled figures carry bootstrap intervals; the verdicts follow the targets."""
    rng = np.random.default_rng(0)
    good = _figures(_rows(0, 50, 0, 1.0), rng)
    assert good['acc_grid'] == 1.0 and good['acc_ci'] == (1.0, 1.0)
    assert math.isclose(good['mae_40'], 1.0)
    mixed = _figures(_rows(0, 45, 5, 1.0) + _rows(1, 40, 10, 1.0), rng)
    assert math.isclose(mixed['acc_grid'], 0.85)
    assert mixed['acc_ci'][0] < 0.85 < mixed['acc_ci'][1]
    # Rooms that differ while the utterances within each agree: the pooled interval covers
    # the draw of the rooms (resampling utterances within the drawn rooms gives a point).
    apart = _figures(_rows(0, 30, 0, 1.0) + _rows(1, 15, 15, 1.0) + _rows(2, 0, 30, 1.0), rng)
    assert math.isclose(apart['acc_grid'], 0.5)
    assert apart['acc_ci'][0] <= 0.2 and apart['acc_ci'][1] >= 0.8
    spec = draw_rooms(1, seed=2)[0].__dict__
    result = {'per_room': [{'room': 1, 'condition': c, **spec, **good}
                           for c in ('soundman', 'icub')],
              'pooled': {'soundman': good, 'icub': mixed}}
    table = format_table(result)
    assert table.count('| 1 |') == 2 and 'Soundman-like' in table
    soundman, icub = [line for line in table.splitlines() if line.startswith('- ')]
    assert 'target >= 98 %: met' in soundman
    assert '>= 95 %: MISSED' in icub and 'MAE <= 2 deg: met' in icub


def test_compare_pairs_the_same_rooms_and_utterances(tmp_path):
    """After minus before on the same units, paired; other rooms are a one-line error."""
    def run(hits):
        rows = []
        for room, n in enumerate(hits):
            for r in _rows(room, n, 20 - n, 2.0):
                rows += [{**r, 'condition': c, 'voice': 'v'} for c in ('soundman', 'icub')]
        return rows

    write_csv(tmp_path / 'windows.csv', run([17, 18, 17, 18]))
    before = read_windows(tmp_path)
    written = run([17, 18, 17, 18])
    np.testing.assert_equal([r.pop('estimate_deg') for r in before],
                            [r.pop('estimate_deg') for r in written])
    assert before == written
    before = read_windows(tmp_path)
    result = compare(before, run([20, 20, 20, 20]), np.random.default_rng(0))
    icub = result['icub']
    assert math.isclose(icub['acc_grid'], 10 / 80) and icub['mae_40'] == 0.0
    assert 0.0 < icub['acc_ci'][0] <= 10 / 80 <= icub['acc_ci'][1]
    assert 'beyond the interval' in format_comparison(result)
    assert compare(before, before, np.random.default_rng(0))['icub']['acc_ci'] == (0.0, 0.0)
    with pytest.raises(DataFormatError, match='same rooms'):
        compare(before, run([17, 18, 17]), np.random.default_rng(0))
    (tmp_path / 'bad').mkdir()
    (tmp_path / 'bad' / 'windows.csv').write_text('room,trial\nx,1\n')
    with pytest.raises(DataFormatError, match='windows.csv'):
        read_windows(tmp_path / 'bad')


@pytest.mark.parametrize('field, value', [('room_size_range_m', (2.0, 5.0)),
                                          ('room_rt60_range_s', (0.5, 0.3)),
                                          ('distance_range_m', (0.5,)),
                                          ('fan_level_jitter_db', 20.0)])
def test_bad_variety_settings_are_rejected(field, value):
    """Out-of-range lab-variety settings raise ParameterError naming the field."""
    with pytest.raises(ParameterError, match=field):
        TrainingRecipe(**{field: value})


def test_lab_variety_draws_rt60_and_distance_and_defaults_draw_nothing():
    """The variety options draw RT60 and a distance that fits; the one-box recipe none."""
    room = RoomConfig(rt60_s=0.4)
    rng = np.random.default_rng(9)
    assert _drawn_room(room, TrainingRecipe(**ONE_BOX), rng) == (room, 1.6)
    assert rng.random() == np.random.default_rng(9).random()     # nothing was drawn
    recipe = TrainingRecipe(**LAB_VARIETY)
    drawn = [_drawn_room(room, recipe, rng) for _ in range(300)]
    rt60 = np.array([r.rt60_s for r, _ in drawn])
    distance = np.array([d for _, d in drawn])
    assert rt60.min() >= 0.2 and rt60.max() <= 0.9 and np.ptp(rt60) > 0.5
    assert distance.min() >= 0.5 and distance.max() <= 3.0 and np.ptp(distance) > 1.5
    assert all(d <= min(r.size_m[:2]) / 2.0 - 0.5 + 1e-9 or d == 0.5 for r, d in drawn)


def test_a_talker_near_a_wall_stands_0_3_to_1_m_from_the_wall_it_faces():
    """The head moves along the axis the talker faces; the talker ends 0.3-1 m from that wall."""
    room = RoomConfig(rt60_s=0.4, size_m=(8.0, 4.0, 3.0))
    rng = np.random.default_rng(4)
    for world_deg, axis, wall in ((90.0, 1, 4.0), (-100.0, 1, 0.0), (170.0, 0, 0.0),
                                  (30.0, 0, 8.0)):
        moved = _talker_near_wall(room, world_azimuth_deg=world_deg, distance_m=1.5, rng=rng)
        angle = math.radians(world_deg)
        talker = np.array(moved.head_m[:2]) + 1.5 * np.array([math.cos(angle), math.sin(angle)])
        assert 0.3 <= abs(wall - talker[axis]) <= 1.0
        assert moved.head_m[1 - axis] == room.head_m[1 - axis]
    # No room for it (the head would touch the far wall): the room stays as it was.
    small = RoomConfig(rt60_s=0.3, size_m=(3.5, 3.5, 3.0))
    assert _talker_near_wall(small, world_azimuth_deg=0.0, distance_m=2.9, rng=rng) == small


def test_the_variety_pass_adds_renders_to_the_plain_recipe():
    """``room_variety_passes``: the plain recipe's windows unchanged, then posed renders."""
    conditions = ({'name': 'fan', 'rt60_s': 0.4, 'ego_noise_db_spl': 60.0,
                   'speech_db_spl': 80.0},
                  {'name': 'free', 'rt60_s': None, 'ego_noise_db_spl': None,
                   'speech_db_spl': 60.0})
    small = TrainingRecipe(angle_step_deg=90.0, bursts_per_angle=1, utterances_per_angle=0,
                           off_grid_per_condition=0, off_grid_frontal_per_condition=0,
                           regression_span_deg=0.0, conditions=conditions,
                           room_poses_per_angle=1)
    base = simulated_dataset(replace(small, **ONE_BOX))
    more = simulated_dataset(small)
    n = len(base.targets)
    # One more render per angle of the one room condition.
    assert len(more.targets) > n and np.array_equal(more.s_mso[:n], base.s_mso[:n])
    assert np.array_equal(more.targets[:n], base.targets[:n])
    assert more.info['n_windows'] == len(more.targets) == len(more.azimuths_deg)
    two = simulated_dataset(replace(small, room_variety_passes=2))
    assert np.array_equal(two.s_mso[:len(more.targets)], more.s_mso)
    assert len(two.targets) > len(more.targets)


def test_one_room_end_to_end_writes_the_table(tmp_path):
    """One drawn room through the shipped model: every row, interval and file is there."""
    from binaural_ssl.lab.benchmarks.room_benchmark import run_benchmark

    rooms = draw_rooms(1, seed=2018)
    result = run_benchmark(rooms=rooms, model_path=None, utterances=1, off_grid_deg=(23.0,),
                           seed=1, out_dir=tmp_path)
    assert [s['condition'] for s in result['per_room']] == ['soundman', 'icub']
    for figures in result['pooled'].values():
        low, high = figures['acc_ci']
        assert low <= figures['acc_grid'] <= high and figures['n_grid'] > 13
        # A quiet room 1.3-2.2 m from the talker: most windows fall in the right bin.
        assert figures['acc_grid'] > 0.5 and figures['mae_40'] < 20.0
    assert (tmp_path / 'windows.csv').exists() and (tmp_path / 'summary.json').exists()
    assert format_table(result).count('| 1 |') == 2
