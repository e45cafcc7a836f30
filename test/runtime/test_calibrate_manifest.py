"""calibrate's manifest: a text that is not words is an error naming the entry; a BOM is read."""

import json

from binaural_ssl.audio import write_wav
from binaural_ssl.manifests import read_rows
import numpy as np
import pytest
from speech_test_utils import cli_error


@pytest.fixture
def recordings(tmp_path):
    """Two short stereo files, a.wav and b.wav, in ``tmp_path``."""
    for name in ('a.wav', 'b.wav'):
        write_wav(tmp_path / name, np.zeros((1600, 2)), 16000)
    return tmp_path


@pytest.mark.parametrize('name, text, what', [
    ('m.csv', 'file,text\na.wav,turn left\nb.wav,\n', "text '' holds no word"),
    ('m.csv', 'file,text\na.wav,turn left\nb.wav,?!\n', "text '?!' holds no word"),
    ('m.csv', 'file,text\na.wav,turn left\nb.wav\n', 'text is missing'),
    ('m.json', json.dumps([{'file': 'a.wav', 'text': 'turn left'},
                           {'file': 'b.wav', 'text': None}]), 'text is missing'),
    ('m.json', '[{"file": "a.wav", "text": "turn left"}, {"file": "b.wav", "text": NaN}]',
     'text is not a string (nan)'),
    ('m.json', json.dumps([{'file': 'a.wav', 'text': 'turn left'},
                           {'file': 'b.wav', 'text': 42}]), 'text is not a string (42)'),
])
def test_a_text_that_is_not_words_is_one_line_naming_the_entry(recordings, capsys, name, text,
                                                               what):
    """Not the words "none" or "nan" counted out of domain: refused before any recognition."""
    manifest = recordings / name
    manifest.write_text(text, encoding='utf-8')
    err = cli_error(['calibrate', str(manifest)], capsys)
    assert f'{manifest}: entry 2: {what}' in err, err


@pytest.mark.parametrize('name, text', [
    ('m.csv', 'file,text\na.wav,turn left\n'),
    ('m.json', json.dumps([{'file': 'a.wav', 'text': 'turn left'}])),
])
def test_a_manifest_with_a_byte_order_mark_is_read(recordings, name, text):
    """Excel's "CSV UTF-8" starts with a BOM: the header is still file,text."""
    manifest = recordings / name
    manifest.write_text(text, encoding='utf-8-sig')
    rows = read_rows(manifest, ('file', 'text'))
    assert [(n, row['text'], file.name) for n, row, file in rows] == [(1, 'turn left', 'a.wav')]


def test_a_bad_whisper_model_folder_is_one_line(recordings, capsys):
    """--whisper-model: a folder without model.bin, or with another engine, is one line."""
    manifest = recordings / 'm.csv'
    manifest.write_text('file,text\na.wav,turn left\nb.wav,hello there\n')
    assert 'model.bin: Whisper model file missing' in cli_error(
        ['calibrate', str(manifest), '--whisper-model', str(recordings)], capsys)
    assert '--whisper-model needs --engine whisper' in cli_error(
        ['calibrate', str(manifest), '--engine', 'pocketsphinx', '--whisper-model',
         str(recordings)], capsys)
