"""``binaural-ssl localize``: JSON lines, resampling, bad files, a closed pipe, clipping."""

import json

from binaural_ssl.audio import write_wav
from binaural_ssl.cli import main
import numpy as np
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
