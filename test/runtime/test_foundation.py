"""Angle conventions, audio validation and the /audio/stereo conversion (no ROS needed)."""

from binaural_ssl import angles
from binaural_ssl.audio import read_stereo_wav, resample, to_int16, validate_stereo, write_wav
from binaural_ssl.errors import AudioFormatError, ParameterError
import numpy as np
import pytest


def test_paper_theta_maps_to_rep103_azimuth():
    assert angles.azimuth_to_theta_deg(0.0) == 90.0
    assert angles.theta_to_azimuth_deg(0.0) == -90.0   # theta 0 is the right ear
    np.testing.assert_array_equal(angles.PAPER_AZIMUTHS_DEG, np.arange(-90, 91, 15))


@pytest.mark.parametrize('value, wrapped', [(190.0, -170.0), (-180.0, -180.0), (540.0, -180.0)])
def test_wrap_deg(value, wrapped):
    assert angles.wrap_deg(value) == pytest.approx(wrapped)


def test_world_and_head_relative_are_inverse():
    world = angles.world_from_head_rad(0.5, 0.3)
    assert world == pytest.approx(0.8)
    assert angles.head_from_world_rad(world, 0.3) == pytest.approx(0.5)


def test_front_back_mirror():
    assert angles.mirror_front_back_deg(30.0) == pytest.approx(150.0)
    assert angles.mirror_front_back_deg(-30.0) == pytest.approx(-150.0)


@pytest.mark.parametrize('bad, match', [
    (np.zeros(100), r'shape \(frames, 2\)'),
    (np.zeros((100, 3)), '3 channel'),
    (np.zeros((0, 2)), 'empty'),
    (np.full((10, 2), np.nan), 'NaN'),
    ([[0.0, 0.0]], 'numpy array'),
])
def test_validate_stereo_rejects(bad, match):
    with pytest.raises(AudioFormatError, match=match):
        validate_stereo(bad)


def test_int16_round_trip(rng):
    audio = rng.uniform(-0.9, 0.9, size=(500, 2)).astype(np.float32)
    back = validate_stereo(to_int16(audio))
    np.testing.assert_allclose(back, audio, atol=1.0 / 32768)


def test_resample_keeps_a_tone(rng):
    t = np.arange(48000) / 48000
    tone = np.stack([np.sin(2 * np.pi * 440 * t)] * 2, axis=1)
    out = resample(tone, from_rate_hz=48000, to_rate_hz=16000)
    assert out.shape == (16000, 2)
    spectrum = np.abs(np.fft.rfft(out[:, 0]))
    assert np.argmax(spectrum) == 440


def test_read_stereo_wav_errors(tmp_path):
    with pytest.raises(AudioFormatError, match='no such file'):
        read_stereo_wav(tmp_path / 'missing.wav')
    mono = tmp_path / 'mono.wav'
    import soundfile
    soundfile.write(str(mono), np.zeros(1600, np.int16), 16000)
    with pytest.raises(AudioFormatError, match='expected 2 channels'):
        read_stereo_wav(mono)
    junk = tmp_path / 'junk.wav'
    junk.write_bytes(b'not a wav at all')
    with pytest.raises(AudioFormatError, match='not a readable audio file'):
        read_stereo_wav(junk)


def test_read_stereo_wav_round_trip(tmp_path):
    path = tmp_path / 'st.wav'
    audio = np.zeros((800, 2), np.float32)
    audio[:, 0] = 0.5
    write_wav(path, audio, 16000)
    back, rate = read_stereo_wav(path)
    assert rate == 16000 and back.shape == (800, 2)
    assert back[0, 0] == pytest.approx(0.5, abs=1e-4) and back[0, 1] == 0.0


def test_sample_rate_bounds():
    from binaural_ssl.audio import validate_sample_rate
    with pytest.raises(ParameterError, match='between 8000 and 192000 Hz, got 500'):
        validate_sample_rate(500)
