"""binaural-ssl train (the lab's command): recordings and a manifest, pose flags, evaluation."""

import json

from binaural_ssl.audio import write_wav
from binaural_ssl.cli import main
from binaural_ssl.localization import load_model
import numpy as np
import pytest


def _talker(rng, n=16000, delay=3):
    x = rng.standard_normal(n + 8) * 0.05
    audio = np.stack([x[4:4 + n], x[4 - delay:4 - delay + n]], axis=1)
    return np.concatenate([np.zeros((4000, 2)), audio]).astype(np.float32)


def test_train_from_a_manifest(tmp_path, rng, capsys):
    """A lab's recordings plus a CSV manifest train a model at the manifest's angles."""
    rows = ['file,azimuth_deg']
    for k, (azimuth, delay) in enumerate([(-30, -4), (30, 4), (-30, -4), (30, 4)]):
        name = f'rec{k}.wav'
        write_wav(tmp_path / name, _talker(rng, delay=delay), 16000)
        rows.append(f'{name},{azimuth}')
    (tmp_path / 'manifest.csv').write_text('\n'.join(rows) + '\n')
    out = tmp_path / 'lab.json'
    assert main(['train', '--manifest', str(tmp_path / 'manifest.csv'), '--epochs', '3',
                 '--out', str(out)]) == 0
    model = load_model(out)
    assert model.angles_deg.tolist() == [-30.0, 30.0]
    assert model.metadata['source'] == 'recordings'
    assert 'wrote' in capsys.readouterr().err
    (tmp_path / 'bad.csv').write_text('file,angle\nrec0.wav,3\n')
    assert main(['train', '--manifest', str(tmp_path / 'bad.csv'), '--out', str(out)]) == 1
    assert 'azimuth_deg' in capsys.readouterr().err


def test_cuda_without_a_gpu_is_a_clear_error(tmp_path, capsys):
    """--device cuda on a machine without CUDA fails at once with one line."""
    import torch

    if torch.cuda.is_available():
        pytest.skip('this machine has CUDA')
    assert main(['train', '--device', 'cuda', '--quick', '--out', str(tmp_path / 'm.json')]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'CUDA is not available' in err[0]


def _train_args(argv):
    import argparse

    from binaural_ssl.lab.cli import train

    parser = argparse.ArgumentParser()
    train.add_arguments(parser)
    return parser.parse_args(argv)


def test_train_pose_flags_reach_the_recipe():
    """The --room-* options set the recipe's pose fields; absent ones keep the defaults."""
    from binaural_ssl.lab.cli.train import _recipe
    from binaural_ssl.lab.recipe import TrainingRecipe

    recipe = _recipe(_train_args(['--full-circle', '--room-yaw-range-deg', '180',
                                  '--room-position-jitter-m', '0.8',
                                  '--room-poses-per-angle', '6',
                                  '--room-default-pose-fraction', '0.25',
                                  '--room-size-jitter', '0.2',
                                  '--no-room-keep-default-pose']))
    assert recipe.full_circle
    assert (recipe.room_yaw_range_deg, recipe.room_position_jitter_m) == (180.0, 0.8)
    assert (recipe.room_poses_per_angle, recipe.room_default_pose_fraction) == (6, 0.25)
    assert recipe.room_keep_default_pose is False and recipe.room_size_jitter == 0.2
    assert _recipe(_train_args([])) == TrainingRecipe()
    assert _recipe(_train_args(['--room-keep-default-pose'])) == TrainingRecipe()
    varied = _recipe(_train_args(['--variety-passes', '2', '--wall-talker-fraction', '0.25']))
    assert varied.room_variety_passes == 2 and varied.wall_talker_fraction == 0.25
    assert varied.room_rt60_range_s == (0.2, 0.9) and varied.room_yaw_range_deg == 90.0
    one_box = _recipe(_train_args(['--one-box']))
    assert one_box.room_variety_passes == 0 and one_box.room_size_range_m == ()
    assert one_box.mlp_weight_decay == 3e-3 and not TrainingRecipe().room_variety_passes == 0


@pytest.mark.parametrize('flag, value', [('--room-yaw-range-deg', '200'),
                                         ('--room-position-jitter-m', '-1'),
                                         ('--room-poses-per-angle', '0'),
                                         ('--room-default-pose-fraction', '1.5'),
                                         ('--wall-talker-fraction', '2'),
                                         ('--variety-passes', '11')])
def test_train_bad_pose_flag_is_a_one_line_error(tmp_path, capsys, flag, value):
    """An out-of-range --room-* value fails before any rendering with one line naming it."""
    out = tmp_path / 'm.json'
    assert main(['train', flag, value, '--out', str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and flag in err[0] and 'between' in err[0], err
    assert not out.exists()


def test_a_model_is_evaluated_on_recordings_at_known_azimuths(tmp_path, capsys):
    """--evaluate-model --eval-manifest: the shipped model on KEMAR talkers at -30 and +45 deg."""
    from binaural_ssl.lab.sim.render import render_source
    from binaural_ssl.lab.sim.tts import load_utterance, shipped_utterances
    from binaural_ssl.localization import default_model_path

    mono, rate = load_utterance(shipped_utterances()[1])
    rows = ['file,azimuth_deg']
    for azimuth in (-30.0, 45.0):
        ears = render_source(mono, source_rate_hz=rate, azimuth_deg=azimuth,
                             rng=np.random.default_rng(1))
        write_wav(tmp_path / f'at_{azimuth:g}.wav', ears / float(np.max(np.abs(ears))), 16000)
        rows.append(f'at_{azimuth:g}.wav,{azimuth:g}')
    manifest = tmp_path / 'held_out.csv'
    manifest.write_text('\n'.join(rows) + '\n', encoding='utf-8')
    assert main(['train', '--evaluate-model', str(default_model_path()), '--eval-manifest',
                 str(manifest)]) == 0
    figures = json.loads(capsys.readouterr().out)
    assert figures['bin_accuracy'] > 0.8 and figures['mae_deg'] < 10.0, figures
    assert set(figures['per_azimuth']) == {'-30', '45'}
    assert main(['train', '--evaluate-model', str(default_model_path()), '--eval-manifest',
                 str(manifest), '--no-eval-regression']) == 0
    interpolated = json.loads(capsys.readouterr().out)     # the same windows, without the head
    assert interpolated['windows'] == figures['windows']
    assert interpolated['per_azimuth']['-30'] != figures['per_azimuth']['-30']
