"""Tests of the TTS voices, the disk cache, the shipped utterances and corpus_audio."""

from binaural_ssl.domain import load_domain
from binaural_ssl.errors import DataFormatError, ParameterError
from binaural_ssl.lab.sim import tts
import numpy as np
import pytest
import soundfile


def test_voices_are_distinct_male_and_female():
    """There are at least 6 distinct voices, both genders, from several engines."""
    assert len(tts.VOICES) >= 6 and len(set(tts.VOICES)) == len(tts.VOICES)
    genders = {tts.VOICE_INFO[v].gender for v in tts.VOICES}
    assert genders == {'male', 'female'}
    assert {tts.VOICE_INFO[v].engine for v in tts.VOICES} >= {'flite', 'festival'}
    assert set(tts.TRAIN_VOICES).isdisjoint(tts.EVAL_VOICES)
    assert set(tts.TRAIN_VOICES) | set(tts.EVAL_VOICES) == set(tts.VOICES)


def test_shipped_utterances_cover_voices_and_splits():
    """The shipped set: 30-40 16 kHz mono flac, >= 4 voices, < 2 MB, held-out voices apart."""
    shipped = tts.shipped_utterances()
    assert 30 <= len(shipped) <= 40
    assert len({u.voice for u in shipped}) >= 4
    assert sum(u.path.stat().st_size for u in shipped) < 2e6
    domain = load_domain()
    train_sentences, eval_sentences = tts.sentence_split(domain)
    for utterance in shipped:
        info = soundfile.info(str(utterance.path))
        assert info.samplerate == 16000 and info.channels == 1
        assert 0.5 < info.duration < 4.0
        assert utterance.text in domain
        assert utterance.split == tts.VOICE_SPLIT[utterance.voice]
        expected = eval_sentences if utterance.split == 'eval' else train_sentences
        assert utterance.text in expected
    assert {'train', 'eval'} == {u.split for u in shipped}
    manifest = tts.load_manifest()
    assert all(manifest['voices'][u.voice]['split'] == u.split for u in shipped)


def test_sentence_split_is_deterministic_and_disjoint():
    """Every 5th sentence is held out; the parts are disjoint and cover the domain."""
    domain = load_domain()
    train, held_out = tts.sentence_split(domain)
    assert held_out[:2] == [domain[0], domain[5]]
    assert set(train).isdisjoint(held_out) and len(train) + len(held_out) == len(domain)


def test_corpus_audio_uses_shipped_files_without_tts(monkeypatch):
    """Shipped pairs load even when no synthesizer works."""
    def broken(*args, **kwargs):
        raise tts.TTSUnavailableError('no TTS in this test')

    monkeypatch.setattr(tts, 'synthesize', broken)
    shipped = tts.shipped_utterances()[:3]
    items = list(tts.corpus_audio([u.text for u in shipped], [shipped[0].voice],
                                  skip_missing=True))
    assert items and items[0][0] == shipped[0].text and items[0][3] == 16000
    assert items[0][2].ndim == 1 and np.max(np.abs(items[0][2])) == pytest.approx(0.5, abs=0.01)
    with pytest.raises(tts.TTSUnavailableError):
        list(tts.corpus_audio(['turn around', 'hello robot'], ['espeak_en_us_f3']))


@pytest.mark.skipif(not tts.voice_available('flite_slt'), reason='flite is not installed')
def test_synthesize_caches_on_disk(tmp_path, monkeypatch):
    """A synthesis is written to the cache and read back without running the synthesizer."""
    mono, rate = tts.synthesize('Hello, robot!', voice='flite_slt', cache_dir=tmp_path)
    assert rate == 16000 and mono.dtype == np.float32 and 0.3 < mono.size / rate < 3.0
    cached = tts.cache_path('hello robot', voice='flite_slt', cache_dir=tmp_path)
    assert cached.is_file()

    def no_process(*args, **kwargs):
        raise AssertionError('the cache should have answered')

    monkeypatch.setattr(tts.subprocess, 'run', no_process)
    again, _ = tts.synthesize('hello robot', voice='flite_slt', cache_dir=tmp_path)
    np.testing.assert_allclose(again, mono, atol=1e-4)


@pytest.mark.parametrize('voice', tts.VOICES)
def test_every_voice_speaks(voice, tmp_path):
    """Each installed voice synthesizes a short sentence (skipped where not installed)."""
    if not tts.voice_available(voice):
        pytest.skip(f'{voice} is not installed')
    mono, rate = tts.synthesize('turn left', voice=voice, cache_dir=tmp_path)
    assert 8000 <= rate <= 48000 and 0.2 < mono.size / rate < 3.0
    assert np.sqrt(np.mean(mono ** 2)) > 0.01


def test_bad_tts_inputs(tmp_path, monkeypatch):
    """Unknown voices, empty text, missing engines and broken manifests give clear errors."""
    with pytest.raises(ParameterError, match='unknown voice'):
        tts.synthesize('hello', voice='hal9000')
    with pytest.raises(ParameterError, match='no words'):
        tts.synthesize(' ?! ', voice='flite_kal')
    monkeypatch.setattr(tts, 'voice_available', lambda voice: False)
    with pytest.raises(tts.TTSUnavailableError, match='not installed'):
        tts.synthesize('hello', voice='flite_kal', cache_dir=tmp_path)
    with pytest.raises(DataFormatError, match='no manifest'):
        tts.shipped_utterances(tmp_path)
    (tmp_path / 'manifest.json').write_text('{"utterances": [{"file": "a.flac"}]}')
    with pytest.raises(DataFormatError, match='malformed manifest'):
        tts.shipped_utterances(tmp_path)
