"""Speech core without decoding: phonemes, DOCKS matching, channel policies, detector settings."""

from binaural_ssl.errors import AudioFormatError, DataFormatError, ParameterError
from binaural_ssl.speech.channels import select_channel, speech_energy
from binaural_ssl.speech.detector import DetectorConfig, UtteranceDetector
from binaural_ssl.speech.docks import DocksConfig, DocksMatcher
from binaural_ssl.speech.phonemes import (default_dictionary, letter_to_sound, PHONE_CHARS,
                                          PHONE_TO_CHAR, PHONES)
import numpy as np
import pytest
from speech_test_utils import speech_like, stereo

SR = 16000
DOMAIN = ['bring me the red cup', 'bring me the blue ball', 'put the book on the shelf',
          'go to the kitchen', 'turn left', 'turn right', 'hello robot']


def test_phone_alphabet_is_one_char_per_phone():
    """Each of the 39 ARPAbet phones has its own character."""
    assert len(PHONES) == 39 and len(set(PHONE_CHARS)) == 39
    assert set(PHONE_TO_CHAR) == set(PHONES)


@pytest.mark.parametrize('word, phones', [
    ('cup', ('K', 'AH', 'P')),
    ('shelf', ('SH', 'EH', 'L', 'F')),
    ('kitchen', ('K', 'IH', 'CH', 'AH', 'N')),
    ('robot', ('R', 'OW', 'B', 'AA', 'T')),
])
def test_known_words_come_from_the_cmu_dictionary(word, phones):
    """Dictionary words get their CMU pronunciation (stress marks removed)."""
    dictionary = default_dictionary()
    assert word in dictionary
    assert dictionary.word_phones(word) == phones
    assert dictionary.word_phones(word.upper()) == phones


def test_unknown_word_gets_letter_to_sound_phones():
    """An out-of-dictionary word is converted by rules, never dropped, and is recorded."""
    dictionary = default_dictionary()
    assert 'blorptik' not in dictionary
    phones = dictionary.word_phones('blorptik')
    assert phones[:2] == ('B', 'L') and phones[-1] == 'K'
    assert all(p in PHONE_TO_CHAR for p in phones)
    assert 'blorptik' in dictionary.fallback_words
    sentence = dictionary.sentence_phones('pick up the blorptik')
    assert sentence[-len(phones):] == phones
    assert len(dictionary.encode('pick up the blorptik')) == len(sentence)


@pytest.mark.parametrize('word, expected', [
    ('cake', ('K', 'EY', 'K')), ('ship', ('SH', 'IH', 'P')), ('city', ('S', 'IH', 'T', 'IY')),
    ('r2', ('R', 'T', 'W', 'AA')), ("'", ()), ('', ()),
])
def test_letter_to_sound_rules(word, expected):
    """The rules handle magic e, digraphs, soft c, final y, digits and empty input."""
    assert letter_to_sound(word) == expected


def test_docks_picks_the_closest_sentence_over_the_nbest():
    """The sentence nearest to any hypothesis wins; the distance is in phonemes."""
    matcher = DocksMatcher(DOMAIN, config=DocksConfig(reject_threshold=0.4))
    match = matcher.match(['bring me the red tap', 'bring me the rent cup'])
    assert match.sentence == 'bring me the red cup' and match.accepted
    # tap -> cup: T AE P vs K AH P (2 substitutions); rent cup -> red cup: N T vs D (2 edits)
    assert match.distance == 2
    exact = matcher.match(['gold to the kitten', 'go to the kitchen'])
    assert exact.sentence == 'go to the kitchen' and exact.distance == 0
    assert exact.hypothesis_index == 1 and exact.confidence > 0.9


def test_docks_uses_only_the_configured_nbest():
    """With nbest=1 only the first hypothesis counts (DOCKS on the 1-best)."""
    matcher = DocksMatcher(DOMAIN, config=DocksConfig(nbest=1, reject_threshold=1.0))
    match = matcher.match(['hello robert', 'turn left'])
    assert match.sentence == 'hello robot' and match.hypothesis_index == 0


def test_docks_rejects_out_of_domain_and_empty_hypotheses():
    """Far hypotheses are rejected with a reason; an empty list is rejected too."""
    matcher = DocksMatcher(DOMAIN)
    far = matcher.match(['the weather in paris was lovely yesterday afternoon'])
    assert not far.accepted and 'out of domain' in far.reason
    assert far.normalized_distance > matcher.config.reject_threshold
    none = matcher.match([])
    assert not none.accepted and none.sentence is None and none.confidence == 0.0
    assert not matcher.match(['   ']).accepted


def test_docks_distance_matrix_against_many_sentences(rng):
    """Every hypothesis is compared with every one of 1000 sentences."""
    words = ['red', 'blue', 'cup', 'ball', 'table', 'kitchen', 'go', 'put', 'the', 'on']
    domain = [' '.join(rng.choice(words, size=5)) for _ in range(3000)]
    matcher = DocksMatcher(domain)
    assert len(matcher.sentences) >= 1000
    dist = matcher.distances(['put the red cup on the table'] * 10)
    assert dist.shape == (10, len(matcher.sentences)) and dist.min() >= 0
    target = matcher.sentences[123]
    assert matcher.match(['zzz', target]).sentence == target


def test_docks_config_and_domain_validation():
    """Out-of-range settings and an empty domain raise clear errors."""
    with pytest.raises(ParameterError, match='reject_threshold must be between 0 and 1'):
        DocksConfig(reject_threshold=1.5)
    with pytest.raises(ParameterError, match='nbest must be between 1 and 100'):
        DocksConfig(nbest=0)
    with pytest.raises(DataFormatError, match='no sentences'):
        DocksMatcher(['', '  '])


def test_louder_policy_compensates_the_noise_floor(rng):
    """A noisier ear is not chosen only because it holds more noise energy."""
    speech = speech_like(1.0, rng)
    noise = 0.002 * rng.standard_normal((speech.size, 2))
    noise[:, 1] *= 8.0  # right ear: 18 dB more noise, less speech
    audio = (stereo(speech, 0.02, 0.014) + noise).astype(np.float32)
    floor = np.mean(noise ** 2, axis=0) * 0.75  # about the in-band share of white noise
    raw = np.mean(audio.astype(np.float64) ** 2, axis=0)
    assert raw[1] > raw[0]
    assert select_channel(audio, 'louder', noise_floor=floor)[1] == 'left'
    energy = speech_energy(audio, sample_rate_hz=SR, noise_floor=floor)
    assert energy[0] > energy[1]


def test_fixed_mix_and_ssl_policies(rng):
    """left/right/mix are the paper's LCh/RCh/LRCh; ssl follows the azimuth's side."""
    audio = rng.standard_normal((1600, 2)).astype(np.float32) * 0.1
    assert select_channel(audio, 'left')[1] == 'left'
    np.testing.assert_array_equal(select_channel(audio, 'right')[0], audio[:, 1])
    mono, channel = select_channel(audio, 'mix')
    assert channel == 'mix'
    np.testing.assert_allclose(mono, 0.5 * (audio[:, 0] + audio[:, 1]), rtol=1e-6)
    assert select_channel(audio, 'ssl', azimuth_deg=40.0)[1] == 'left'
    assert select_channel(audio, 'ssl', azimuth_deg=-120.0)[1] == 'right'
    assert select_channel(audio, 'ssl', azimuth_deg=400.0)[1] == 'left'  # wraps to 40
    assert select_channel(audio, 'ssl', azimuth_deg=0.0)[1] in ('left', 'right')


def test_channel_policy_errors(rng):
    """Unknown policies, a missing azimuth and mono audio raise clear errors."""
    audio = rng.standard_normal((1600, 2)).astype(np.float32) * 0.1
    with pytest.raises(ParameterError, match='channel policy must be one of'):
        select_channel(audio, 'best')
    with pytest.raises(ParameterError, match="'ssl' needs a finite azimuth_deg"):
        select_channel(audio, 'ssl')
    with pytest.raises(AudioFormatError, match=r'shape \(frames, 2\)'):
        select_channel(audio[:, 0], 'left')
    with pytest.raises(ParameterError, match='noise_floor must be two'):
        select_channel(audio, 'louder', noise_floor=[1.0])


def test_detector_config_validation():
    """Out-of-range detector settings name the bound."""
    with pytest.raises(ParameterError, match='end_silence_s must be between 0.1 and 5 s, got 9'):
        DetectorConfig(end_silence_s=9)
    with pytest.raises(ParameterError, match='unknown detector parameter'):
        UtteranceDetector(sample_rate_hz=SR, bogus=1)
    with pytest.raises(ParameterError, match='sample rate must be between'):
        UtteranceDetector(sample_rate_hz=100)
    with pytest.raises(AudioFormatError):
        UtteranceDetector(sample_rate_hz=SR).push(np.full((10, 2), np.nan, np.float32))
