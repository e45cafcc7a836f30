"""train --manifest's reading of recordings: one-line errors naming the file or the field."""

import json

from binaural_ssl.audio import write_wav
from binaural_ssl.errors import DataFormatError
from binaural_ssl.localization import training
import numpy as np
import pytest


def _recordings(tmp_path, rng, audio_of=None):
    """Write rec0.wav at -30 deg and rec1.wav at +30 deg (1 s at 16 kHz) and their CSV."""
    for k in range(2):
        audio = 0.05 * rng.standard_normal((16000, 2)) if audio_of is None else audio_of(k)
        write_wav(tmp_path / f'rec{k}.wav', audio, 16000)
    manifest = tmp_path / 'manifest.csv'
    manifest.write_text('file,azimuth_deg\nrec0.wav,-30\nrec1.wav,30\n', encoding='utf-8')
    return manifest


def test_a_json_true_azimuth_is_refused_naming_the_field(tmp_path, rng):
    """``azimuth_deg: true`` is not the angle 1 deg."""
    write_wav(tmp_path / 'rec0.wav', 0.05 * rng.standard_normal((1600, 2)), 16000)
    manifest = tmp_path / 'manifest.json'
    manifest.write_text(json.dumps([{'file': 'rec0.wav', 'azimuth_deg': True}]))
    with pytest.raises(DataFormatError, match=r'entry 1: azimuth_deg True is not a number'):
        training.read_manifest(manifest)


def test_a_silent_recording_is_refused_naming_the_file(tmp_path, rng):
    """A file of zeros holds nothing to train on: one line naming it, not a silent model."""
    manifest = _recordings(tmp_path, rng, lambda k: (np.zeros((16000, 2)) if k == 1 else
                                                     0.05 * rng.standard_normal((16000, 2))))
    with pytest.raises(DataFormatError, match=r'entry 2: .*rec1\.wav is silent') as error:
        training.manifest_dataset(manifest)
    assert '\n' not in str(error.value)


def test_a_recording_over_the_bound_is_refused_unread(tmp_path, rng, monkeypatch):
    """The length comes from the header: a file too long to filter whole is never read."""
    manifest = _recordings(tmp_path, rng)
    monkeypatch.setattr(training, 'MAX_RECORDING_S', 0.5)

    def never(*args, **kwargs):
        raise AssertionError('a file was read')
    monkeypatch.setattr(training, 'read_stereo_wav', never)
    too_long = r'entry 1: .*rec0\.wav lasts 1 s, more than the 0 s a recording may \(split it'
    with pytest.raises(DataFormatError, match=too_long):
        training.manifest_dataset(manifest)


def test_a_two_gigabyte_wav_is_refused_from_its_header(tmp_path, rng, monkeypatch):
    """A sparse 2 GB WAV (its header says 9.3 hours at 16 kHz) is refused, never read."""
    manifest = _recordings(tmp_path, rng)
    big = tmp_path / 'rec1.wav'
    data_bytes = 2 * 1024 ** 3 - 44
    header = (b'RIFF' + (36 + data_bytes).to_bytes(4, 'little') + b'WAVEfmt '
              + (16).to_bytes(4, 'little') + (1).to_bytes(2, 'little') + (2).to_bytes(2, 'little')
              + (16000).to_bytes(4, 'little') + (64000).to_bytes(4, 'little')
              + (4).to_bytes(2, 'little') + (16).to_bytes(2, 'little')
              + b'data' + data_bytes.to_bytes(4, 'little'))
    with big.open('wb') as handle:
        handle.write(header)
        handle.truncate(len(header) + data_bytes)     # sparse: no disk, no memory
    monkeypatch.setattr(training, 'read_stereo_wav', lambda *a: pytest.fail('a file was read'))
    with pytest.raises(DataFormatError, match=r'entry 2: .*rec1\.wav lasts 33554 s'):
        training.manifest_dataset(manifest)
