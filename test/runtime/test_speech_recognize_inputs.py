"""pocketsphinx's search modes and the recognize command's and library's bad-input errors."""

from binaural_ssl.audio import write_wav
from binaural_ssl.errors import AudioFormatError, ModelError, ParameterError
from binaural_ssl.speech.engines import make_engine
from binaural_ssl.speech.engines.pocketsphinx import (PocketSphinxConfig, PocketSphinxEngine,
                                                      sentences_jsgf, unigram_arpa)
from binaural_ssl.speech.pipeline import iter_recognize_file, SpeechConfig
import numpy as np
import pytest
from speech_test_utils import cli_error

SR = 16000


def test_cli_bad_inputs_give_one_line_errors(tmp_path, capsys, rng):
    """Mono file, silence, noise only, empty and non-UTF-8 domains: exit 1, one line."""
    mono_path = tmp_path / 'mono.wav'
    write_wav(mono_path, 0.1 * rng.standard_normal(SR), SR)
    assert 'expected 2 channels' in cli_error(['recognize', str(mono_path)], capsys)
    silent = tmp_path / 'silent.wav'
    write_wav(silent, np.zeros((SR, 2)), SR)
    assert 'only silence' in cli_error(['recognize', str(silent)], capsys)
    noise = tmp_path / 'noise.wav'
    write_wav(noise, 0.01 * rng.standard_normal((2 * SR, 2)), SR)
    assert 'no utterance detected' in cli_error(['recognize', str(noise)], capsys)
    stereo = tmp_path / 'stereo.wav'
    write_wav(stereo, 0.01 * rng.standard_normal((SR, 2)), SR)
    empty = tmp_path / 'empty.txt'
    empty.write_text('# comment only\n\n', encoding='utf-8')
    assert 'no sentences' in cli_error(['recognize', str(stereo), '--domain', str(empty)],
                                       capsys)
    latin = tmp_path / 'latin.txt'
    latin.write_bytes('caf\xe9 au lait\n'.encode('latin-1'))
    assert 'not UTF-8' in cli_error(['recognize', str(stereo), '--domain', str(latin)],
                                    capsys)
    assert 'no such file' in cli_error(['recognize', str(tmp_path / 'missing.wav')], capsys)


def test_recognize_file_errors(tmp_path):
    """The library entry point raises the package's errors."""
    silent = tmp_path / 'silent.wav'
    write_wav(silent, np.zeros((SR, 2)), SR)
    with pytest.raises(AudioFormatError, match='only silence'):
        list(iter_recognize_file(silent, domain=['turn left']))
    with pytest.raises(ParameterError, match='channel policy must be one of'):
        SpeechConfig(channel='nose')


def test_engine_modes_and_inputs(tmp_path):
    """Grammar and word-list searches build from the domain; bad audio and grammars fail."""
    domain = ['turn left', 'turn right', 'hello zorbly']  # zorbly: not in the dictionary
    fsg = make_engine('pocketsphinx', config=PocketSphinxConfig(mode='jsgf', nbest=1),
                      domain=domain)
    assert isinstance(fsg, PocketSphinxEngine)
    rng = np.random.default_rng(3)
    heard = fsg.decode((0.01 * rng.standard_normal(SR)).astype(np.float32))
    assert all(h.text in domain for h in heard)  # the grammar only allows domain sentences
    with pytest.raises(AudioFormatError, match='mono'):
        fsg.decode(np.zeros((10, 2), np.float32))
    with pytest.raises(AudioFormatError, match='NaN'):
        fsg.decode(np.full(100, np.nan, np.float32))
    with pytest.raises(ParameterError, match='needs the domain'):
        PocketSphinxEngine(PocketSphinxConfig(mode='words'))
    with pytest.raises(ModelError, match='cannot read the JSGF'):
        PocketSphinxEngine(PocketSphinxConfig(mode='jsgf', jsgf_path=str(tmp_path / 'x')),
                           domain=domain)
    with pytest.raises(ParameterError, match='unknown recognizer engine'):
        make_engine('google')
    with pytest.raises(ParameterError, match='at most 10000 sentences, got 200000'):
        PocketSphinxEngine(PocketSphinxConfig(mode='jsgf'),      # refused before it is built
                           domain=[f'turn left {k}' for k in range(200000)])
    assert 'public <sentence> = turn left' in sentences_jsgf(domain)
    arpa = unigram_arpa(['turn', 'left'])
    assert 'ngram 1=4' in arpa and ' left ' in arpa
