"""Tests of ``binaural-ssl simulate`` and ``binaural-ssl synthesize`` (via cli.main)."""

import json

from binaural_ssl.cli import main
from binaural_ssl.lab.sim import tts
import numpy as np
import pytest
import soundfile


def shipped_pair(index=0):
    """Return a (text, voice) pair that ships with the package."""
    utterance = tts.shipped_utterances()[index]
    return utterance.text, utterance.voice


def test_simulate_one_utterance(tmp_path, capsys):
    """One utterance: a 16-bit stereo wav and a JSON ground truth with text, times, azimuth."""
    text, voice = shipped_pair(4)
    out = tmp_path / 'one.wav'
    rc = main(['simulate', '--text', text, '--voice', voice, '--azimuth-deg', '-60',
               '--rt60-s', '0.25', '--ego-noise-db-spl', '60', '--speech-db-spl', '80',
               '--sample-rate-hz', '22050', '-o', str(out)])
    assert rc == 0
    assert 'wrote' in capsys.readouterr().out
    info = soundfile.info(str(out))
    assert info.channels == 2 and info.samplerate == 22050 and info.subtype == 'PCM_16'
    truth = json.loads(out.with_suffix('.json').read_text())
    assert truth['segments'][0]['text'] == text and truth['segments'][0]['voice'] == voice
    assert truth['segments'][0]['world_azimuth_deg'] == -60.0
    assert truth['segments'][0]['start_s'] == 0.25
    active = [row for row in truth['timeline'] if row['active']]
    assert active and all(row['head_relative_azimuth_deg'] == -60.0 for row in active)
    audio, _ = soundfile.read(str(out))
    assert np.sum(audio[:, 1] ** 2) > np.sum(audio[:, 0] ** 2)     # right ear louder


def test_simulate_wav_and_scene(tmp_path, repo_root, rng):
    """A recording at an azimuth, and a scene file, both render with their ground truth."""
    wav = tmp_path / 'noise.wav'
    soundfile.write(str(wav), 0.05 * rng.standard_normal(8000), 16000)
    assert main(['simulate', '--wav', str(wav), '--azimuth-deg', '90', '--rt60-s', '0',
                 '-o', str(tmp_path / 'wav.wav'), '--truth', str(tmp_path / 't.json')]) == 0
    assert json.loads((tmp_path / 't.json').read_text())['segments'][0]['text'] == ''
    scene = repo_root / 'config' / 'scenes' / 'turning_head.yaml'
    assert main(['simulate', '--scene', str(scene), '-o', str(tmp_path / 'scene.wav')]) == 0
    truth = json.loads((tmp_path / 'scene.json').read_text())
    assert len(truth['segments']) == 3
    assert max(row['head_yaw_deg'] for row in truth['timeline']) == 60.0


@pytest.mark.parametrize('argv, match', [
    (['--text', 'hello robot', '--voice', 'hal'], 'unknown voice'),
    (['--text', 'hello robot', '--voice', 'flite_kal', '--azimuth-deg', '400'],
     'azimuth_deg must be between -180 and 180'),
    (['--text', 'hello robot', '--rt60-s', '9'], '--rt60-s must be 0'),
    (['--text', 'hello robot', '--sample-rate-hz', '100'], 'sample rate'),
    (['--text', 'hello robot', '--speech-db-spl', '140'], 'speech_db_spl'),
    (['--wav', 'missing.wav'], 'no such file'),
    (['--scene', 'missing.yaml'], 'no such scene file'),
    (['--scene', 'x.yaml', '--text', 'hi'], 'cannot be combined with --scene'),
    ([], 'give --text'),
])
def test_simulate_bad_inputs(tmp_path, capsys, argv, match):
    """Bad inputs: exit 1 with one line on stderr naming the problem."""
    rc = main(['simulate', *argv, '-o', str(tmp_path / 'out.wav')])
    err = capsys.readouterr().err.strip()
    assert rc == 1
    assert len(err.splitlines()) == 1 and match in err
    assert not (tmp_path / 'out.wav').exists()


def test_simulate_refuses_clipping_and_bad_outputs(tmp_path, capsys):
    """Levels that would clip, a missing output folder and a non-wav output are refused."""
    text, voice = shipped_pair(1)
    base = ['simulate', '--text', text, '--voice', voice, '--rt60-s', '0']
    assert main([*base, '--speech-db-spl', '100', '--azimuth-deg', '90',
                 '-o', str(tmp_path / 'loud.wav')]) == 1
    assert 'clip' in capsys.readouterr().err
    assert main([*base, '-o', str(tmp_path / 'no' / 'out.wav')]) == 1
    assert 'no such folder' in capsys.readouterr().err
    assert main([*base, '-o', str(tmp_path / 'out.mp3')]) == 1
    assert '.wav' in capsys.readouterr().err


@pytest.mark.skipif(not tts.voice_available('flite_kal'), reason='flite is not installed')
def test_synthesize_fills_the_cache(tmp_path, capsys):
    """Synthesize two sentences with one voice into a fresh cache, then hit the cache."""
    argv = ['synthesize', '--voices', 'flite_kal', '--limit', '2', '--cache-dir', str(tmp_path)]
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert '2 utterances (2 synthesized, 0 cached)' in captured.out
    assert '[    1/2] flite_kal' in captured.err
    assert len(list((tmp_path / 'flite_kal').glob('*.flac'))) == 2
    assert main(argv) == 0
    assert '(0 synthesized, 2 cached)' in capsys.readouterr().out


def test_synthesize_bad_inputs(tmp_path, capsys, monkeypatch):
    """Unknown voices, bad domains, a bad limit and missing engines exit 1 with one line."""
    for argv, match in ((['--voices', 'hal'], 'unknown voice'),
                        (['--domain', str(tmp_path / 'none.txt')], 'no such domain file'),
                        (['--limit', '0'], '--limit must be at least 1')):
        assert main(['synthesize', *argv, '--cache-dir', str(tmp_path)]) == 1
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and match in err
    monkeypatch.setattr(tts, 'voice_available', lambda voice: False)
    assert main(['synthesize', '--voices', 'flite_kal', '--cache-dir', str(tmp_path)]) == 1
    assert 'not installed' in capsys.readouterr().err
    assert main(['synthesize', '--list']) == 0
    assert 'missing (flite)' in capsys.readouterr().out
