"""Tests of ``binaural-ssl localize`` and ``binaural-ssl train`` (bad input, JSON lines)."""

import json

from binaural_ssl.audio import write_wav
from binaural_ssl.cli import main
from binaural_ssl.localization import load_model
import numpy as np
import pytest
import soundfile


def _talker(rng, n=16000, delay=3):
    x = rng.standard_normal(n + 8) * 0.05
    audio = np.stack([x[4:4 + n], x[4 - delay:4 - delay + n]], axis=1)
    return np.concatenate([np.zeros((4000, 2)), audio]).astype(np.float32)


def test_localize_json_lines(tmp_path, rng, capsys):
    """--json prints one object per window with exactly the docs/interfaces.md keys."""
    path = tmp_path / 'a.wav'
    write_wav(path, _talker(rng), 16000)
    assert main(['localize', str(path), '--json']) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 4
    for line in lines:
        obj = json.loads(line)
        assert set(obj) == {'t_s', 'azimuth_deg', 'confidence', 'active'}
        assert isinstance(obj['active'], bool)
        assert obj['azimuth_deg'] is None or -90 <= obj['azimuth_deg'] <= 90
    assert any(json.loads(line)['active'] for line in lines)


def test_other_rate_is_resampled_with_a_note(tmp_path, rng, capsys):
    """A 48 kHz file is resampled to the model's 16 kHz, saying so on stderr."""
    path = tmp_path / 'b.wav'
    audio = np.repeat(_talker(rng), 3, axis=0)
    write_wav(path, audio, 48000)
    assert main(['localize', str(path)]) == 0
    captured = capsys.readouterr()
    assert 'resampling 48000 Hz -> 16000 Hz' in captured.err
    assert 't=' in captured.out


def test_bad_files_give_one_line_errors(tmp_path, capsys):
    """Mono, empty, NaN and missing files, and a missing model: exit 1, one stderr line."""
    mono = tmp_path / 'mono.wav'
    soundfile.write(str(mono), np.zeros(1600, np.int16), 16000)
    empty = tmp_path / 'empty.wav'
    soundfile.write(str(empty), np.zeros((0, 2), np.int16), 16000)
    nan = tmp_path / 'nan.wav'
    soundfile.write(str(nan), np.full((1600, 2), np.nan, np.float32), 16000, subtype='FLOAT')
    cases = [([str(mono)], '2 channels'), ([str(empty)], 'no audio'), ([str(nan)], 'NaN'),
             ([str(tmp_path / 'none.wav')], 'no such file'),
             ([str(mono), '--model', str(tmp_path / 'x.json')], 'no such model file')]
    for args, message in cases:
        assert main(['localize'] + args) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], (args, err)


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


def test_a_closed_pipe_ends_quietly(tmp_path, rng):
    """``localize --json | head -1``: no BrokenPipe traceback when the reader has gone."""
    import os
    import subprocess
    import sys

    path = tmp_path / 'a.wav'
    write_wav(path, _talker(rng), 16000)
    read_end, write_end = os.pipe()
    os.close(read_end)                      # the reader is gone before the first line
    try:
        result = subprocess.run(
            [sys.executable, '-c', 'import sys; from binaural_ssl.cli import main; '
             f'sys.exit(main(["localize", {str(path)!r}, "--json"]))'],
            stdout=write_end, stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        os.close(write_end)
    assert result.returncode == 1
    assert result.stderr == '', result.stderr


def test_clipped_audio_is_localized_with_a_note(tmp_path, rng, capsys):
    """Audio at full scale in more than 1 % of its samples: estimates, and one note on stderr."""
    path = tmp_path / 'loud.wav'
    write_wav(path, np.clip(3.0 * rng.standard_normal((16000, 2)), -1.0, 1.0), 16000)
    assert main(['localize', str(path)]) == 0
    captured = capsys.readouterr()
    assert captured.out and captured.err.count('\n') == 1 and 'the audio clips' in captured.err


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
