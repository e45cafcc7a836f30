"""Utterance detection and the louder-ear policy under the simulator's fan noise."""

from binaural_ssl.lab.sim.noise import fan_noise
from binaural_ssl.speech.channels import select_channel
from binaural_ssl.speech.detector import detect_utterances, DetectorConfig, UtteranceDetector
import numpy as np
import pytest
from speech_test_utils import speech_like, stereo

SR = 16000


@pytest.mark.parametrize('louder', ['left', 'right'])
def test_louder_policy_picks_the_ear_with_more_speech(rng, louder):
    """The ear with 10 dB more speech wins; the noise is the same in both ears."""
    speech = speech_like(1.0, rng)
    gains = (0.3, 0.095) if louder == 'left' else (0.095, 0.3)
    noise = fan_noise(speech.size, sample_rate_hz=SR, level_db_spl=55.0, rng=rng)
    audio = stereo(speech, *gains) + noise
    mono, channel = select_channel(audio, 'louder')
    assert channel == louder
    np.testing.assert_array_equal(mono, audio[:, 0 if louder == 'left' else 1])


def _scene_with_pauses(rng, noise_db=55.0):
    """Return 7 s: fan noise, two utterances with short inner pauses, a long pause between."""
    total = np.zeros(int(7.0 * SR), dtype=np.float32)
    truth = []
    for start_s, parts in ((1.0, (0.6, 0.7)), (4.0, (0.5, 0.4, 0.6))):
        t = start_s
        begin = t
        for k, part in enumerate(parts):
            seg = speech_like(part, rng)
            i = int(t * SR)
            total[i:i + seg.size] += 0.05 * seg
            t += part + (0.2 if k < len(parts) - 1 else 0.0)  # 0.2 s pause inside
        truth.append((begin, t))
    noise = fan_noise(total.size, sample_rate_hz=SR, level_db_spl=noise_db, rng=rng)
    audio = stereo(total, 1.0, 0.5) + noise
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


def _noise_grows_during_speech(rng):
    """Return 12 s: fan noise; at 2 s one utterance, and the left ear's noise grows 10 dB."""
    total = np.zeros(12 * SR, dtype=np.float32)
    total[2 * SR:2 * SR + int(1.2 * SR)] = 0.05 * speech_like(1.2, rng)
    noise = fan_noise(total.size, sample_rate_hz=SR, level_db_spl=50.0, rng=rng)
    noise[2 * SR:, 0] *= 10.0 ** (10.0 / 20.0)   # a head turning that ear to a noise source
    return stereo(total, 1.0, 0.5) + noise


def test_a_noise_that_grows_during_an_utterance_does_not_hold_it_open(rng):
    """The floor rises to the grown noise inside speech: the utterance ends, none follows."""
    audio = _noise_grows_during_speech(rng)
    found = detect_utterances(audio, sample_rate_hz=SR)
    assert len(found) == 1
    assert found[0].start_s == pytest.approx(2.0, abs=0.35)
    assert found[0].end_s < 6.0
    # A floor frozen during speech (the tracker alone) holds it open to the end.
    frozen = detect_utterances(audio, sample_rate_hz=SR,
                               config=DetectorConfig(floor_window_s=0.0))
    assert frozen[0].end_s > 8.0
