"""Whisper tiny.en on the shipped utterances, clean and at the ears; the benchmark's workers."""

import json

from binaural_ssl.audio import resample, write_wav
from binaural_ssl.cli import main as cli_main
from binaural_ssl.domain import load_domain
from binaural_ssl.errors import AudioFormatError
from binaural_ssl.lab.sim.render import render_source
from binaural_ssl.lab.sim.tts import load_utterance, shipped_utterances
from binaural_ssl.speech.docks import DocksMatcher
from binaural_ssl.speech.engines import make_engine
from binaural_ssl.speech.pipeline import SpeechConfig, SpeechPipeline
import numpy as np
import pytest

SR = 16000


@pytest.fixture(scope='module')
def engine():
    """Give one shared Whisper tiny.en recognizer (loads in ~0.3 s)."""
    return make_engine('whisper')


def test_shipped_utterances_decode_to_their_sentences(engine):
    """Three voices, clean: the best hypothesis is the sentence; the N-best is distinct."""
    shipped = {(u.voice, u.text): u for u in shipped_utterances()}
    matcher = DocksMatcher(load_domain())
    for key in (('flite_rms', 'bring me the yellow cup'), ('flite_slt', 'pick up the green cup'),
                ('festival_slt_hts', 'the book is on the chair')):
        mono, rate = load_utterance(shipped[key])
        hypotheses = engine.decode(resample(mono, from_rate_hz=rate, to_rate_hz=SR))
        texts = [h.text for h in hypotheses]
        assert 1 <= len(texts) <= 10 and len(set(texts)) == len(texts)
        assert matcher.match(texts).sentence == key[1], (key, texts)
        assert all(np.isfinite(h.score) and h.score <= 0.0 for h in hypotheses)


def test_reading_score_prefers_the_sentence_said(engine):
    """Forced on an utterance, its own sentence fits far better than another; the N-best holds."""
    utterance = next(u for u in shipped_utterances() if u.voice == 'flite_rms')
    mono = _padded(*load_utterance(utterance))
    before = engine.decode(mono)
    own = engine.reading_score(mono, utterance.text)
    other = engine.reading_score(mono, 'the box is under the chair')
    assert own > -1.0 and other < own - 2.0, (own, other)
    assert engine.reading_score(mono, '[Music]') is None
    assert engine.reading_score(mono, 'turn left ' * 300) is None
    assert engine.decode(mono) == before
    with pytest.raises(AudioFormatError):
        engine.reading_score(np.full(1600, np.nan, np.float32), utterance.text)


def _padded(mono, rate):
    mono = resample(mono, from_rate_hz=rate, to_rate_hz=SR)
    pad = np.zeros(int(0.4 * SR), np.float32)
    return np.concatenate([pad, mono, pad])


@pytest.fixture(scope='module')
def pipeline():
    """Give the speech chain with Whisper and its calibrated defaults (pure DOCKS + phones)."""
    return SpeechPipeline(load_domain(), SpeechConfig(grammar_hypothesis=False), engine='whisper')


def test_binaural_domain_sentences_are_accepted_and_others_rejected(pipeline, rng, tmp_path):
    """KEMAR at 45 deg under fan noise: right and accepted; real out-of-domain speech rejected."""
    from binaural_ssl.lab.sim.tts import synthesize

    shipped = {(u.voice, u.text): u for u in shipped_utterances()}
    for key in (('flite_rms', 'bring me the yellow cup'), ('flite_slt', 'pick up the green cup')):
        mono = _padded(*load_utterance(shipped[key]))
        audio = render_source(mono, source_rate_hz=SR, azimuth_deg=45.0, speech_db_spl=65.0,
                              ego_noise_db_spl=30.0, rng=rng)
        result = pipeline.recognize(audio)
        assert result.channel == 'left' and result.sentence == key[1], result.to_dict()
        assert result.normalized_distance <= pipeline.config.reject_threshold
        assert result.nbest_margin >= pipeline.config.min_margin, result.to_dict()
        # Where the time went, stage by stage, in the order the chain ran them.
        assert list(result.stages_s) == ['front_end', 'encode', 'beam', 'phone_loop', 'docks',
                                         'margin']
        # The phone loop ran beside Whisper: the other stages follow one another.
        serial = sum(v for k, v in result.stages_s.items() if k != 'phone_loop')
        assert 0.0 < serial <= result.decode_s
        assert 0.0 < result.stages_s['phone_loop'] <= result.decode_s
        assert result.to_dict()['stages_s']['encode'] > 0.0
    for text in ('what is in the fridge', 'set an alarm for seven'):
        mono = _padded(*synthesize(text, voice='flite_rms', cache_dir=tmp_path))
        result = pipeline.recognize(np.stack([mono, mono], axis=1))
        assert result.sentence is None and 'out of domain' in result.reason, result.to_dict()
        # Whisper heard the words: its best hypothesis is the sentence said, not a domain one.
        assert result.hypotheses[0].text == text


def test_cli_engine_option(tmp_path, capsys):
    """`recognize --engine whisper --pure-docks --json` gives Whisper's hypotheses."""
    mono = _padded(*load_utterance(next(u for u in shipped_utterances()
                                        if u.voice == 'flite_rms')))
    rng = np.random.default_rng(3)
    stereo = np.stack([mono, 0.5 * mono], axis=1) + 1e-3 * rng.standard_normal((mono.size, 2))
    path = tmp_path / 'one.wav'
    write_wav(path, stereo, SR)
    assert cli_main(['recognize', str(path), '--engine', 'whisper', '--pure-docks',
                     '--json']) == 0
    row = json.loads(capsys.readouterr().out.strip().splitlines()[0])
    assert row['sentence'] == 'pick up the red cup' and row['reason'] is None
    assert row['hypotheses'][0] == 'pick up the red cup'
    with pytest.raises(SystemExit):
        cli_main(['recognize', str(path), '--engine', 'google'])
    assert "invalid choice: 'google'" in capsys.readouterr().err


def test_benchmark_workers_decode_with_both_recognizers():
    """The benchmark: the Sp rows' chain is pocketsphinx's whatever the package default."""
    from binaural_ssl.lab.benchmarks import asr_table

    asr_table._init_worker(load_domain(), True)
    assert asr_table._STATE['pipeline'].engine.name == 'pocketsphinx'
    assert asr_table._STATE['pipeline'].config.grammar_hypothesis
    assert asr_table._STATE['whisper'].name == 'whisper'


def test_the_prompt_names_english_and_transcription_for_a_multilingual_model():
    """English-only: start, no timestamps; multilingual: start, <|en|>, transcribe, no stamps."""
    from binaural_ssl.errors import ModelError
    from binaural_ssl.speech.engines.whisper import whisper_prompt

    class Vocabulary:

        def __init__(self, ids):
            self.ids = ids

        def token_to_id(self, token):
            return self.ids.get(token)

    ids = {'<|startoftranscript|>': 1, '<|en|>': 2, '<|transcribe|>': 3, '<|notimestamps|>': 4}
    assert whisper_prompt(Vocabulary(ids), 'm', multilingual=False) == [1, 4]
    assert whisper_prompt(Vocabulary(ids), 'm', multilingual=True) == [1, 2, 3, 4]
    with pytest.raises(ModelError, match='without <|en|>'):
        whisper_prompt(Vocabulary({k: v for k, v in ids.items() if k != '<|en|>'}), 'm',
                       multilingual=True)
    with pytest.raises(ModelError, match='not a Whisper tokenizer'):
        whisper_prompt(Vocabulary({'<|en|>': 2}), 'm', multilingual=False)
