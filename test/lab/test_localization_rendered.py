"""The shipped SSL models on speech the simulator renders at known angles, front and rear."""

from binaural_ssl.audio import write_wav
from binaural_ssl.localization import full_circle_model_path, localize_file, Localizer
import numpy as np
import pytest


@pytest.mark.parametrize('azimuth', [-60.0, 0.0, 45.0])
def test_shipped_model_localizes_rendered_speech(tmp_path, rng, azimuth):
    """Held-out speech rendered at a known angle is localized within 10 degrees."""
    from binaural_ssl.lab.sim import tts
    from binaural_ssl.lab.sim.render import render_source

    utterances = [u for u in tts.shipped_utterances() if u.voice in tts.EVAL_VOICES]
    mono, rate = tts.load_utterance(utterances[int(azimuth) % len(utterances)])
    mono = np.concatenate([np.zeros(rate // 2, np.float32), mono])
    audio = render_source(mono, source_rate_hz=rate, azimuth_deg=azimuth, speech_db_spl=60.0,
                          rng=rng)
    path = tmp_path / 'talker.wav'
    write_wav(path, audio, 16000)
    estimates = [e for e in localize_file(path) if e.active]
    assert len(estimates) >= 2
    assert np.median([e.azimuth_deg for e in estimates]) == pytest.approx(azimuth, abs=10.0)


@pytest.mark.parametrize('azimuth', [150.0, -120.0, 30.0])
def test_full_circle_model_reports_rear_talkers_as_rear(rng, azimuth):
    """The shipped full-circle model puts a talker behind the head behind it, not mirrored."""
    from binaural_ssl.angles import angular_difference_deg
    from binaural_ssl.lab.sim import tts
    from binaural_ssl.lab.sim.render import render_source

    utterances = [u for u in tts.shipped_utterances() if u.voice in tts.EVAL_VOICES]
    mono, rate = tts.load_utterance(utterances[1])
    mono = np.concatenate([np.zeros(rate // 2, np.float32), mono])
    audio = render_source(mono, source_rate_hz=rate, azimuth_deg=azimuth, speech_db_spl=60.0,
                          rng=rng)
    localizer = Localizer.from_file(full_circle_model_path())
    assert localizer.full_circle and localizer.bin_centres_deg.size == 24
    estimates = [e for e in localizer.process(audio) + localizer.flush() if e.active]
    errors = [abs(angular_difference_deg(e.azimuth_deg, azimuth)) for e in estimates]
    assert len(errors) >= 2 and np.median(errors) < 15.0
