"""Tests of YAML scenes: timing, loudspeakers, head-relative rendering, ground truth, errors."""

from binaural_ssl.errors import DataFormatError, ParameterError
from binaural_ssl.lab.sim.scene import load_scene, render_scene
from binaural_ssl.lab.sim.tts import shipped_utterances
import numpy as np
import pytest
import scipy.signal
import soundfile

RATE = 16000


def first_shipped(index=0):
    """Return a (text, voice) pair that ships with the package."""
    utterance = shipped_utterances()[index]
    return utterance.text, utterance.voice


def itd_ms(audio):
    """Return the interaural lag (ms, positive = left ear leads) of the 200-1500 Hz band."""
    sos = scipy.signal.butter(4, [200.0, 1500.0], btype='bandpass', fs=RATE, output='sos')
    left = scipy.signal.sosfilt(sos, audio[:, 0].astype(float))
    right = scipy.signal.sosfilt(sos, audio[:, 1].astype(float))
    corr = scipy.signal.correlate(right, left, mode='full', method='fft')
    max_lag = int(0.001 * RATE)
    centre = left.size - 1
    window = corr[centre - max_lag:centre + max_lag + 1]
    return 1000.0 * (int(np.argmax(window)) - max_lag) / RATE


def ild_db(audio):
    """Return the broadband ILD (dB, positive = left louder)."""
    return 10 * np.log10(np.sum(audio[:, 0].astype(float) ** 2)
                         / np.sum(audio[:, 1].astype(float) ** 2))


def test_example_scene_loudspeakers_pauses_and_levels(repo_root):
    """The loudspeaker-change example: 3 utterances, 1 s pauses, loudspeakers 9/3/6."""
    rendered = render_scene(repo_root / 'config' / 'scenes' / 'loudspeaker_change.yaml')
    segments = rendered.segments
    assert [s.world_azimuth_deg for s in segments] == [45.0, -45.0, 0.0]
    assert segments[0].start_s == 0.5
    for before, after in zip(segments, segments[1:]):
        assert after.start_s == pytest.approx(before.end_s + 1.0)
    assert rendered.duration_s == pytest.approx(segments[-1].end_s + 1.0, abs=1e-3)
    audio = rendered.audio
    assert audio.shape[1] == 2 and audio.dtype == np.float32
    assert np.abs(audio).max() < 1.0

    def level(a, b):
        return 10 * np.log10(np.mean(audio[int(a * RATE):int(b * RATE)].astype(float) ** 2))

    speech = level(segments[0].start_s, segments[0].end_s)
    pause = level(segments[0].end_s + 0.5, segments[1].start_s)
    assert speech > pause + 10.0
    # Ego noise alone (before the first utterance) is at ~60 dB SPL.
    assert 100 + level(0.0, 0.45) == pytest.approx(60.0, abs=1.0)
    first = audio[int(segments[0].start_s * RATE):int(segments[0].end_s * RATE)]
    second = audio[int(segments[1].start_s * RATE):int(segments[1].end_s * RATE)]
    third = audio[int(segments[2].start_s * RATE):int(segments[2].end_s * RATE)]
    assert itd_ms(first) > 0.25 and itd_ms(second) < -0.25 and abs(itd_ms(third)) < 0.07


def test_rendered_relative_to_the_head_yaw():
    """A talker at world +60 deg is to the left with yaw 0 and ahead with yaw +60."""
    text, voice = first_shipped()
    ilds = {}
    for yaw in (0.0, 60.0):
        rendered = render_scene({'head_yaw_deg': yaw, 'tail_s': 0.2, 'utterances': [
            {'text': text, 'voice': voice, 'azimuth_deg': 60.0}]})
        ilds[yaw] = (itd_ms(rendered.audio), ild_db(rendered.audio))
        truth = rendered.ground_truth(step_s=0.25)
        active = [row for row in truth['timeline'] if row['active']]
        assert active and all(row['head_relative_azimuth_deg'] == pytest.approx(60.0 - yaw)
                              for row in active)
    assert ilds[0.0][0] > 0.4 and ilds[0.0][1] > 3.0
    assert abs(ilds[60.0][0]) < 0.07 and abs(ilds[60.0][1]) < 1.0


def test_turning_head_scene_and_moving_talker(repo_root):
    """The turning-head example: yaw follows its keyframes; the walking talker moves."""
    scene = load_scene(repo_root / 'config' / 'scenes' / 'turning_head.yaml')
    assert scene.head_yaw_deg(1.5) == pytest.approx(30.0)
    assert scene.head_yaw_deg(100.0) == pytest.approx(-30.0)
    rendered = render_scene(scene)
    walking = rendered.segments[1]
    middle = 0.5 * (walking.start_s + walking.end_s)
    assert walking.world_azimuth_at(middle) == pytest.approx(15.0)
    # While the head faces +60 deg, the walking talker ends up on the right.
    end = rendered.audio[int((walking.end_s - 0.3) * RATE):int(walking.end_s * RATE)]
    start = rendered.audio[int(walking.start_s * RATE):int((walking.start_s + 0.15) * RATE)]
    assert itd_ms(end) < -0.4 and abs(itd_ms(start)) < 0.15
    truth = rendered.ground_truth()
    assert truth['segments'][1]['end_world_azimuth_deg'] == -30.0
    assert len(truth['timeline']) == int(rendered.duration_s / 0.1) + 1


def test_wav_utterance_relative_to_the_yaml(tmp_path, rng):
    """A scene may play a recording given relative to its YAML file."""
    soundfile.write(str(tmp_path / 'noise.wav'), 0.1 * rng.standard_normal(8000), 16000)
    (tmp_path / 'scene.yaml').write_text(
        'utterances:\n  - {wav: noise.wav, text: hello robot, loudspeaker: 12}\n')
    rendered = render_scene(tmp_path / 'scene.yaml')
    assert rendered.segments[0].voice == 'wav:noise.wav'
    assert rendered.segments[0].world_azimuth_deg == 90.0
    assert rendered.segments[0].end_s == pytest.approx(1.0)


@pytest.mark.parametrize('scene, error, match', [
    ({}, DataFormatError, 'utterances must be a non-empty list'),
    ({'utterances': [], 'colour': 1}, DataFormatError, 'unknown key'),
    ({'utterances': [{'text': 'hi', 'voice': 'flite_kal', 'loudspeaker': 13}]},
     ParameterError, 'loudspeaker must be a whole number between 0 and 12, got 13'),
    ({'utterances': [{'text': 'hi', 'voice': 'flite_kal', 'loudspeaker': 1,
                      'azimuth_deg': 3}]}, DataFormatError, 'exactly one of'),
    ({'utterances': [{'text': 'hi', 'voice': 'hal', 'azimuth_deg': 3}]},
     ParameterError, r'utterances\[0\].voice: unknown voice'),
    ({'utterances': [{'text': 'hi', 'azimuth_deg': 3}]}, DataFormatError, 'needs a voice'),
    ({'utterances': [{'text': 'hi', 'voice': 'flite_kal', 'azimuth_deg': 'left'}]},
     DataFormatError, r'azimuth_deg must be a number'),
    ({'utterances': [{'text': 'hi', 'voice': 'flite_kal', 'azimuth_deg': 0}],
      'head_yaw_deg': [[1, 0], [0, 5]]}, DataFormatError, 'must increase'),
    ({'utterances': [{'text': 'hi', 'voice': 'flite_kal', 'azimuth_deg': 0}],
      'room': {'rt60_s': 9}}, ParameterError, 'room: rt60_s must be between'),
    ({'utterances': [{'text': 'hi', 'voice': 'flite_kal', 'azimuth_deg': 0}],
      'sample_rate_hz': 100}, ParameterError, 'sample_rate_hz'),
])
def test_bad_scenes(scene, error, match):
    """Bad scenes name the key and the bound."""
    with pytest.raises(error, match=match):
        load_scene(scene)


def test_bad_scene_files(tmp_path):
    """A missing file, broken YAML, a missing wav and a non-mapping give clear errors."""
    with pytest.raises(DataFormatError, match='no such scene file'):
        load_scene(tmp_path / 'missing.yaml')
    (tmp_path / 'bad.yaml').write_text('utterances: [\n')
    with pytest.raises(DataFormatError, match='not valid YAML'):
        load_scene(tmp_path / 'bad.yaml')
    (tmp_path / 'list.yaml').write_text('- 1\n')
    with pytest.raises(DataFormatError, match='must be a mapping'):
        load_scene(tmp_path / 'list.yaml')
    (tmp_path / 'wav.yaml').write_text(
        'utterances:\n  - {wav: gone.wav, text: hi, azimuth_deg: 0}\n')
    with pytest.raises(DataFormatError, match='no such file'):
        load_scene(tmp_path / 'wav.yaml')
