"""Recognition with pocketsphinx on the shipped utterances, clean and at the ears, and its CLI."""

import json

from binaural_ssl.audio import resample, write_wav
from binaural_ssl.cli import main as cli_main
from binaural_ssl.domain import load_domain
from binaural_ssl.errors import AudioFormatError
from binaural_ssl.lab.sim.render import render_source
from binaural_ssl.lab.sim.tts import load_utterance, shipped_utterances
from binaural_ssl.speech.pipeline import SpeechPipeline
import numpy as np
import pytest
from speech_test_utils import cli_error

SR = 16000
# Shipped utterances by voices pocketsphinx's en-US model understands well (the diphone and
# espeak voices are much harder; see docs/results.md, Table I per voice).
CHOSEN = (('flite_slt', 'pick up the green cup'), ('flite_awb', 'show me the red box'),
          ('flite_rms', 'bring me the yellow cup'))


@pytest.fixture(scope='module')
def pipeline():
    """Give one shared pocketsphinx speech chain for the module (loads in ~0.5 s)."""
    return SpeechPipeline(load_domain(), engine='pocketsphinx')


@pytest.fixture(scope='module')
def utterances():
    """Give the three CHOSEN shipped utterances."""
    shipped = {(u.voice, u.text): u for u in shipped_utterances()}
    missing = [key for key in CHOSEN if key not in shipped]
    assert not missing, f'shipped utterances missing: {missing}'
    return [shipped[key] for key in CHOSEN]


def _padded(mono, rate):
    mono = resample(mono, from_rate_hz=rate, to_rate_hz=SR)
    pad = np.zeros(int(0.4 * SR), np.float32)
    return np.concatenate([pad, mono, pad])


def test_shipped_utterances_are_recognized_clean(pipeline, utterances, rng):
    """Headset-like utterances map to their sentence; >= 2 of 3 pass the verification."""
    accepted = 0
    for utterance in utterances:
        mono = _padded(*load_utterance(utterance))
        audio = np.stack([mono, mono], axis=1) + 1e-3 * rng.standard_normal((mono.size, 2))
        result = pipeline.recognize(audio, start_s=1.0)
        # DOCKS's closest sentence is right; the default verification threshold (calibrated
        # for FAR, docs/results.md) may still reject a correct match.
        assert result.candidate == utterance.text, (utterance.voice, result.to_dict())
        assert result.sentence in (utterance.text, None)
        accepted += result.sentence == utterance.text
        assert result.confidence > 0.2 and result.start_s == 1.0
        assert 1 <= len(result.hypotheses) <= 10
        assert result.end_s == pytest.approx(1.0 + audio.shape[0] / SR)
    assert accepted >= 2


def test_shipped_utterances_are_recognized_binaurally(pipeline, utterances, rng):
    """KEMAR renderings at 45 deg (left) under fan noise: left ear, >= 2 of 3 right."""
    correct = 0
    for utterance in utterances:
        mono = _padded(*load_utterance(utterance))
        audio = render_source(mono, source_rate_hz=SR, azimuth_deg=45.0, speech_db_spl=65.0,
                              ego_noise_db_spl=30.0, rng=rng)
        result = pipeline.recognize(audio)
        assert result.channel == 'left'  # the talker is on the left
        correct += result.candidate == utterance.text
    assert correct >= 2


def test_reversed_speech_is_rejected(pipeline, utterances):
    """Time-reversed speech (speech-like, no domain sentence) is rejected, not forced."""
    mono, rate = load_utterance(utterances[0])
    reversed_speech = _padded(mono[::-1].copy(), rate)
    result = pipeline.recognize(np.stack([reversed_speech, reversed_speech], axis=1))
    assert result.sentence is None, result.to_dict()
    assert 'out of domain' in result.reason
    assert result.candidate is not None and result.to_dict()['sentence'] is None


def test_out_of_domain_sentences_are_rejected(pipeline, tmp_path):
    """Real out-of-domain speech (flite) is rejected: one reuses the domain's phrasing."""
    from binaural_ssl.lab.sim.tts import synthesize

    for text in ('what is in the fridge', 'set an alarm for seven'):
        mono = _padded(*synthesize(text, voice='flite_rms', cache_dir=tmp_path))
        result = pipeline.recognize(np.stack([mono, mono], axis=1))
        assert result.sentence is None, result.to_dict()
        assert 'out of domain' in result.reason


def test_verification_gap_separates_domain_from_reversed_speech(pipeline, utterances):
    """The grammar fits a domain sentence far better than reversed speech."""
    mono = _padded(*load_utterance(utterances[0]))
    inside = pipeline.verifier.verify(mono)
    outside = pipeline.verifier.verify(mono[::-1].copy())
    assert inside.grammar_sentence == utterances[0].text
    assert inside.gap > outside.gap + 2.0


def test_cli_json_on_a_file_with_two_utterances(tmp_path, utterances, capsys):
    """`binaural-ssl recognize --json` prints one object per utterance with the keys."""
    pieces = []
    for utterance in utterances[:2]:
        mono, rate = load_utterance(utterance)
        pieces.append(_padded(mono, rate))
        pieces.append(np.zeros(SR, np.float32))
    mono = 0.5 * np.concatenate(pieces)
    rng = np.random.default_rng(1)
    stereo = np.stack([mono, 0.5 * mono], axis=1) + 0.001 * rng.standard_normal(
        (mono.size, 2))
    path = tmp_path / 'two.wav'
    write_wav(path, resample(stereo, from_rate_hz=SR, to_rate_hz=22050), 22050)
    assert cli_main(['recognize', str(path), '--json']) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == min(2, len(utterances))
    rows = [json.loads(line) for line in lines]
    for row, utterance in zip(rows, utterances):
        assert {'start_s', 'end_s', 'sentence', 'channel', 'hypotheses',
                'distance'} <= set(row)
        assert row['candidate'] == utterance.text and row['channel'] == 'left'
        assert row['sentence'] in (utterance.text, None)
    assert rows[0]['end_s'] <= rows[-1]['start_s']


def test_cli_ssl_channel_follows_the_localized_talker(tmp_path, utterances, capsys, rng):
    """`--channel ssl` localizes the utterance and takes the ear facing the talker."""
    mono = _padded(*load_utterance(utterances[1]))
    for azimuth, ear in ((-50.0, 'right'), (50.0, 'left')):
        stereo = render_source(mono, source_rate_hz=SR, azimuth_deg=azimuth,
                               speech_db_spl=65.0, ego_noise_db_spl=30.0, rng=rng)
        path = tmp_path / f'talker_{azimuth:+.0f}.wav'
        write_wav(path, stereo, SR)
        assert cli_main(['recognize', str(path), '--channel', 'ssl', '--json']) == 0
        row = json.loads(capsys.readouterr().out.strip().splitlines()[0])
        assert row['channel'] == ear, row
        # A given azimuth overrides the localization.
        assert cli_main(['recognize', str(path), '--channel', 'ssl', '--azimuth-deg',
                         str(-azimuth), '--json']) == 0
        row = json.loads(capsys.readouterr().out.strip().splitlines()[0])
        assert row['channel'] == ('left' if ear == 'right' else 'right'), row
    assert '--channel ssl' in cli_error(['recognize', str(path), '--azimuth-deg', '10'],
                                        capsys)


def test_best_path_scores_given_sentences_and_restores_the_search(pipeline, utterances):
    """The engine finds the said sentence among given ones; its own N-best is unchanged after."""
    mono = pipeline.prepare(_padded(*load_utterance(utterances[0])))
    engine = pipeline.engine
    before = [h.text for h in engine.decode(mono)]
    said = utterances[0].text
    path = engine.best_path(mono, ['turn around please', said, 'what a lovely day'])
    assert path is not None and path.text == said
    assert np.isfinite(path.score) and path.score < 0.0 and path.frames > 100
    # Only near misses: the best of them fits worse than the said one.
    assert said == 'pick up the green cup'
    wrong = engine.best_path(mono, ['pick up the green cap', 'kick up the queen cup'])
    assert wrong is not None and wrong.score < path.score
    assert engine.best_path(mono, ['zzqxv blorft']) is None  # not in the dictionary
    assert engine.best_path(mono, []) is None
    with pytest.raises(AudioFormatError, match='NaN'):
        engine.best_path(np.full(1600, np.nan, np.float32), [said])
    assert [h.text for h in engine.decode(mono)] == before


def test_nbest_margin_of_a_domain_sentence_and_a_near_miss(pipeline, utterances, tmp_path):
    """A domain sentence beats its N-best misreadings; "stop the music" loses to its own."""
    from binaural_ssl.lab.sim.tts import synthesize

    results = {}
    for name, audio in (('domain', _padded(*load_utterance(utterances[0]))),
                        ('near miss', _padded(*synthesize('stop the music', voice='flite_rms',
                                                          cache_dir=tmp_path)))):
        results[name] = pipeline.recognize(np.stack([audio, audio], axis=1))
    inside, outside = results['domain'], results['near miss']
    assert inside.accepted and inside.nbest_margin >= pipeline.config.min_margin, (
        inside.to_dict())
    assert outside.nbest_margin is not None and outside.nbest_margin < inside.nbest_margin, (
        outside.to_dict())
    assert outside.nbest_alternative and (
        outside.to_dict()['nbest_alternative'] == outside.nbest_alternative)
