"""The Whisper tiny.en engine: front end, N-best, bad input, the speech chain and CLI with it."""

import json

from binaural_ssl.audio import resample, write_wav
from binaural_ssl.cli import main as cli_main
from binaural_ssl.domain import load_domain
from binaural_ssl.errors import AudioFormatError, ModelError, ParameterError
from binaural_ssl.lab.sim.render import render_source
from binaural_ssl.lab.sim.tts import load_utterance, shipped_utterances
from binaural_ssl.speech.docks import DocksMatcher
from binaural_ssl.speech.engines import make_engine
from binaural_ssl.speech.engines.whisper import (clean_text, log_mel_spectrogram,
                                                 MAX_UTTERANCE_S, mel_filterbank, WhisperConfig,
                                                 WhisperEngine)
from binaural_ssl.speech.pipeline import SpeechConfig, SpeechPipeline
import numpy as np
import pytest

SR = 16000


@pytest.fixture(scope='module')
def engine():
    """Give one shared Whisper tiny.en recognizer (loads in ~0.3 s)."""
    return make_engine('whisper')


def test_mel_filters_are_slaney_triangles_of_unit_area():
    """80 triangles on a mel scale, linear below 1 kHz; each integrates to 1 over Hz."""
    filters = mel_filterbank()
    assert filters.shape == (80, 201) and np.all(filters >= 0.0)
    bin_hz = SR / 400
    peaks_hz = np.argmax(filters, axis=1) * bin_hz
    assert np.all(np.diff(peaks_hz) >= 0.0) and peaks_hz[-1] > 7000.0
    # Above 1 kHz the bands are log-spaced: their centroids have a constant ratio, one mel
    # step (mel(8 kHz) / 81 = 0.5586) times Slaney's ln(6.4) / 27 per mel: exp(0.0384).
    bins_hz = np.arange(201) * bin_hz
    centroids = (filters @ bins_hz) / filters.sum(axis=1)
    ratios = centroids[41:] / centroids[40:-1]
    assert np.ptp(ratios) < 0.01 and ratios.mean() == pytest.approx(1.0392, abs=0.001)
    # Area normalisation: each triangle integrates to 1 over Hz (sampled at 40 Hz bins).
    areas = filters[40:].sum(axis=1) * bin_hz
    assert np.allclose(areas, 1.0, atol=0.08) and areas.mean() == pytest.approx(1.0, abs=0.01)


def test_log_mel_of_a_tone_peaks_in_its_band_and_is_clipped_8_decades_down():
    """A 1 kHz tone lights the band around 1 kHz; the floor is 8 decades (2.0) below the peak."""
    t = np.arange(SR) / SR
    features = log_mel_spectrogram((0.3 * np.sin(2 * np.pi * 1000.0 * t)).astype(np.float32))
    assert features.shape == (80, 3000) and features.dtype == np.float32
    band = int(np.argmax(features[:, 50]))
    assert abs(np.argmax(mel_filterbank()[band]) * SR / 400 - 1000.0) <= 60.0
    assert features.min() == pytest.approx(features.max() - 2.0, abs=1e-5)
    # After the tone (1 s) the padding is silence: at the floor.
    assert np.all(features[:, 200:] == pytest.approx(features.min(), abs=1e-5))


def test_clean_text_removes_tags_and_normalises():
    """Whisper's casing, punctuation and non-speech tags go; apostrophes stay."""
    assert clean_text(' [Music] Pick up the red cup!') == 'pick up the red cup'
    assert clean_text("(upbeat music) I'm  very hungry...") == "i'm very hungry"
    assert clean_text('*cough*') == ''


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


def test_bad_input_and_configuration(engine, tmp_path):
    """Too long, stereo, NaN audio and a missing model give clear errors."""
    with pytest.raises(AudioFormatError, match='up to 30 s'):
        engine.decode(np.zeros(int((MAX_UTTERANCE_S + 1) * SR), np.float32))
    with pytest.raises(AudioFormatError, match='mono'):
        engine.decode(np.zeros((SR, 2), np.float32))
    with pytest.raises(AudioFormatError, match='NaN'):
        engine.decode(np.full(SR, np.nan, np.float32))
    with pytest.raises(ModelError, match='model.bin: Whisper model file missing'):
        WhisperEngine(WhisperConfig(model_path=str(tmp_path)))
    with pytest.raises(ParameterError, match='nbest must be between 1 and beam_size'):
        WhisperConfig(nbest=12, beam_size=10)
    with pytest.raises(ParameterError, match='beam_size'):
        WhisperConfig(beam_size=0)
    with pytest.raises(ParameterError, match='window_s must be between 1 and 30 s'):
        WhisperConfig(window_s=40.0)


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


def test_window_grows_with_a_long_utterance():
    """15 s by default; a longer utterance gets the next second above it (+0.5 s), <= 30 s."""
    config = WhisperConfig()
    assert config.window_frames(3.0) == 1500
    assert config.window_frames(20.2) == 2100
    assert config.window_frames(29.9) == 3000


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
