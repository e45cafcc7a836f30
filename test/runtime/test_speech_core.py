"""Speech core without decoding: phonemes, DOCKS matching, channel policies, detection."""

from binaural_ssl.errors import AudioFormatError, DataFormatError, ParameterError
from binaural_ssl.lab.sim.noise import fan_noise
from binaural_ssl.speech.channels import select_channel, speech_energy
from binaural_ssl.speech.detector import detect_utterances, DetectorConfig, UtteranceDetector
from binaural_ssl.speech.docks import DocksConfig, DocksMatcher
from binaural_ssl.speech.phonemes import (default_dictionary, letter_to_sound, PHONE_CHARS,
                                          PHONE_TO_CHAR, PHONES)
import numpy as np
import pytest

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


def _speech_like(duration_s, rng, *, syllable_hz=4.0):
    """Return a harmonic complex with a syllabic envelope (a stand-in for speech)."""
    t = np.arange(int(duration_s * SR)) / SR
    f0 = 140.0 + 20.0 * np.sin(2 * np.pi * 0.7 * t)
    phase = 2 * np.pi * np.cumsum(f0) / SR
    voiced = sum(np.sin(k * phase) / k for k in range(1, 25))
    envelope = np.clip(np.sin(np.pi * syllable_hz * t), 0, None) ** 0.5
    return (voiced * envelope + 0.05 * rng.standard_normal(t.size)).astype(np.float32)


def _stereo(mono, left_gain, right_gain):
    return np.stack([mono * left_gain, mono * right_gain], axis=1).astype(np.float32)


@pytest.mark.parametrize('louder', ['left', 'right'])
def test_louder_policy_picks_the_ear_with_more_speech(rng, louder):
    """The ear with 10 dB more speech wins; the noise is the same in both ears."""
    speech = _speech_like(1.0, rng)
    gains = (0.3, 0.095) if louder == 'left' else (0.095, 0.3)
    noise = fan_noise(speech.size, sample_rate_hz=SR, level_db_spl=55.0, rng=rng)
    audio = _stereo(speech, *gains) + noise
    mono, channel = select_channel(audio, 'louder')
    assert channel == louder
    np.testing.assert_array_equal(mono, audio[:, 0 if louder == 'left' else 1])


def test_louder_policy_compensates_the_noise_floor(rng):
    """A noisier ear is not chosen only because it holds more noise energy."""
    speech = _speech_like(1.0, rng)
    noise = 0.002 * rng.standard_normal((speech.size, 2))
    noise[:, 1] *= 8.0  # right ear: 18 dB more noise, less speech
    audio = (_stereo(speech, 0.02, 0.014) + noise).astype(np.float32)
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


def _scene_with_pauses(rng, noise_db=55.0):
    """Return 7 s: fan noise, two utterances with short inner pauses, a long pause between."""
    total = np.zeros(int(7.0 * SR), dtype=np.float32)
    truth = []
    for start_s, parts in ((1.0, (0.6, 0.7)), (4.0, (0.5, 0.4, 0.6))):
        t = start_s
        begin = t
        for k, part in enumerate(parts):
            seg = _speech_like(part, rng)
            i = int(t * SR)
            total[i:i + seg.size] += 0.05 * seg
            t += part + (0.2 if k < len(parts) - 1 else 0.0)  # 0.2 s pause inside
        truth.append((begin, t))
    noise = fan_noise(total.size, sample_rate_hz=SR, level_db_spl=noise_db, rng=rng)
    audio = _stereo(total, 1.0, 0.5) + noise
    return audio, truth


def test_detector_finds_utterances_with_pauses_under_fan_noise(rng):
    """Two utterances (inner 0.2 s pauses, 1.8 s between) under fan noise, padded times."""
    audio, truth = _scene_with_pauses(rng)
    found = detect_utterances(audio, sample_rate_hz=SR)
    config = DetectorConfig()
    assert len(found) == 2
    for utterance, (start, end) in zip(found, truth):
        # The utterance covers the speech (+-0.1 s) and at most the padding (+0.15 s) beyond.
        assert start - config.pre_roll_s - 0.15 <= utterance.start_s <= start + 0.1
        assert end - 0.1 <= utterance.end_s <= end + config.post_roll_s + 0.15
        assert utterance.audio.shape == (int(round((utterance.end_s - utterance.start_s) * SR)),
                                         2)
        assert utterance.noise_floor.shape == (2,) and np.all(utterance.noise_floor > 0)


def test_detector_streaming_equals_batch(rng):
    """Pushing odd-sized chunks gives the same utterances as one call."""
    audio, _ = _scene_with_pauses(rng)
    batch = detect_utterances(audio, sample_rate_hz=SR)
    detector = UtteranceDetector(sample_rate_hz=SR)
    streamed = []
    for i in range(0, audio.shape[0], 997):
        streamed += detector.push(audio[i:i + 997])
    streamed += detector.flush()
    assert [(u.start_s, u.end_s) for u in streamed] == [(u.start_s, u.end_s) for u in batch]
    for a, b in zip(streamed, batch):
        np.testing.assert_array_equal(a.audio, b.audio)


def test_detector_ignores_steady_noise_and_silence(rng):
    """Fan noise alone and digital silence give no utterance."""
    noise = fan_noise(5 * SR, sample_rate_hz=SR, level_db_spl=60.0, rng=rng)
    assert detect_utterances(noise, sample_rate_hz=SR) == []
    assert detect_utterances(np.zeros((SR, 2), np.float32), sample_rate_hz=SR) == []


def test_detector_flush_returns_an_open_utterance_and_int16_works(rng):
    """Speech running to the end of the stream comes out on flush; int16 chunks are fine."""
    audio, _ = _scene_with_pauses(rng)
    cut = audio[:int(4.6 * SR)]
    pcm = np.clip(cut * 32768, -32768, 32767).astype(np.int16)
    detector = UtteranceDetector(sample_rate_hz=SR)
    first = detector.push(pcm)
    last = detector.flush()
    assert len(first) == 1 and len(last) == 1
    assert last[0].end_s == pytest.approx(cut.shape[0] / SR, abs=0.03)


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


def test_detector_hears_speech_as_loud_as_the_fan(rng):
    """At 0 dB SNR the formant bands still rise: the score over the best half finds speech."""
    audio, truth = _scene_with_pauses(rng, noise_db=66.0)
    found = detect_utterances(audio, sample_rate_hz=SR)
    for start, end in truth:
        covered = sum(max(0.0, min(end, u.end_s) - max(start, u.start_s)) for u in found)
        assert covered >= 0.8 * (end - start)
    assert sum(u.end_s - u.start_s for u in found) <= sum(e - s for s, e in truth) + 2.0
    # The mean over every band (the score before) drowns the formants: nothing is found.
    assert detect_utterances(audio, sample_rate_hz=SR,
                             config=DetectorConfig(score_fraction=1.0)) == []


def test_estimated_snr_follows_the_fan_level(rng):
    """``speech_to_noise_db``: 10 dB more fan, about 10 dB less estimated SNR."""
    from binaural_ssl.speech.channels import speech_to_noise_db

    estimates = []
    for noise_db in (50.0, 60.0):
        audio, _ = _scene_with_pauses(rng, noise_db=noise_db)
        floor = detect_utterances(audio, sample_rate_hz=SR)[0].noise_floor
        estimates.append(speech_to_noise_db(audio[int(0.8 * SR):int(2.8 * SR)],
                                            sample_rate_hz=SR, noise_floor=floor))
    assert estimates[0] - estimates[1] == pytest.approx(10.0, abs=2.0)
