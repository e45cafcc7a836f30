"""Tests of the block-wise renderer: equal to one-shot rendering, head-relative, smooth."""

from binaural_ssl.errors import AudioFormatError, ParameterError
from binaural_ssl.lab.sim.levels import level_db_spl
from binaural_ssl.lab.sim.render import render_source, white_noise_burst
from binaural_ssl.lab.sim.room import RoomConfig
from binaural_ssl.lab.sim.streaming import StreamingRenderer
from binaural_ssl.lab.sim.tts import load_utterance, shipped_utterances
import numpy as np
import pytest

RATE = 16000


def drain(renderer, block, yaw=0.0, turn_deg_s=0.0):
    """Render until the renderer is idle; return the audio and the yaw of every block."""
    blocks, yaws = [], []
    while renderer.busy:
        yaws.append(yaw)
        blocks.append(renderer.render(block, head_yaw_deg=yaw))
        yaw += turn_deg_s * block / RATE
    return np.concatenate(blocks), yaws


@pytest.mark.parametrize('room', [None, RoomConfig(rt60_s=0.3)])
def test_fixed_head_equals_one_shot_rendering(room):
    """With a still head, block-wise output equals render_source (and busy ends after it)."""
    mono, rate = load_utterance(shipped_utterances()[2])
    reference = render_source(mono, source_rate_hz=rate, azimuth_deg=40.0, room=room,
                              rng=np.random.default_rng(9))
    renderer = StreamingRenderer(None, sample_rate_hz=RATE, room=room,
                                 rng=np.random.default_rng(9))
    assert not renderer.busy
    renderer.play(mono, source_rate_hz=rate, world_azimuth_deg=40.0, speech_db_spl=60.0)
    assert renderer.busy
    audio, _ = drain(renderer, 700)
    assert reference.shape[0] <= audio.shape[0] < reference.shape[0] + 700
    np.testing.assert_allclose(audio[:reference.shape[0]], reference, atol=1e-6)
    assert not renderer.busy


def test_rendered_relative_to_the_head_yaw(rng):
    """A source at world +60 deg sounds in front when the head yaw is +60, left when it is -30."""
    burst = white_noise_burst(0.3, sample_rate_hz=RATE, rng=rng)
    ild = {}
    for yaw in (60.0, -30.0):
        renderer = StreamingRenderer(None, sample_rate_hz=RATE, rng=rng)
        renderer.play(burst, source_rate_hz=RATE, world_azimuth_deg=60.0)
        audio, _ = drain(renderer, 512, yaw=yaw)
        expected = render_source(burst, source_rate_hz=RATE, azimuth_deg=60.0 - yaw, rng=rng)
        np.testing.assert_allclose(audio[:expected.shape[0]], expected, atol=1e-6)
        ild[yaw] = 10 * np.log10(np.sum(audio[:, 0] ** 2) / np.sum(audio[:, 1] ** 2))
    assert abs(ild[60.0]) < 0.5 and ild[-30.0] > 5.0


def max_step_excess(audio, block, frequency_hz):
    """Return the largest block-boundary step relative to what a smooth tone allows."""
    worst = 0.0
    slope = 2.0 * np.sin(np.pi * frequency_hz / RATE)
    for b in range(block - 1, audio.shape[0] - 41, block):
        if b < 40:
            continue
        local = np.abs(audio[b - 40:b + 41]).max(axis=0)
        step = np.abs(audio[b + 1] - audio[b])
        worst = max(worst, float(np.max(step / (slope * local + 1e-12))))
    return worst


@pytest.mark.parametrize('room', [None, RoomConfig(rt60_s=0.3)])
def test_turning_head_is_smooth_across_blocks(room):
    """A 400 Hz tone while the head turns 15 deg per block shows no steps at block joins."""
    t = np.arange(int(1.0 * RATE)) / RATE
    tone = 0.1 * np.sin(2 * np.pi * 400.0 * t)
    renderer = StreamingRenderer(None, sample_rate_hz=RATE, room=room,
                                 rng=np.random.default_rng(1))
    renderer.play(tone, source_rate_hz=RATE, world_azimuth_deg=0.0)
    block = 1024
    audio, yaws = drain(renderer, block, yaw=-60.0, turn_deg_s=240.0)
    assert yaws[-1] > 150.0
    steady = audio[:RATE].astype(np.float64)
    assert max_step_excess(steady, block, 400.0) < 1.1
    if room is None:
        # Turning left moves the source from the left ear to the right ear.
        first, last = audio[:block], audio[8 * block:9 * block]
        assert np.sum(first[:, 0] ** 2) > 2 * np.sum(first[:, 1] ** 2)
        assert np.sum(last[:, 1] ** 2) > 2 * np.sum(last[:, 0] ** 2)


def test_moving_talker_crosses_from_left_to_right(rng):
    """A source moving from +70 to -70 deg is louder left first, right at the end."""
    burst = white_noise_burst(1.0, sample_rate_hz=RATE, rng=rng)
    renderer = StreamingRenderer(None, sample_rate_hz=RATE, room=RoomConfig(rt60_s=0.25),
                                 rng=rng)
    renderer.play(burst, source_rate_hz=RATE,
                  world_azimuth_deg=lambda t_s: 70.0 - 140.0 * min(t_s, 1.0))
    audio, _ = drain(renderer, 512)
    first, last = audio[:int(0.2 * RATE)], audio[int(0.8 * RATE):int(1.0 * RATE)]
    assert np.sum(first[:, 0] ** 2) > 2 * np.sum(first[:, 1] ** 2)
    assert np.sum(last[:, 1] ** 2) > 2 * np.sum(last[:, 0] ** 2)


def test_ego_noise_without_sources():
    """With no source playing, the renderer still gives the fan noise at its level."""
    renderer = StreamingRenderer(None, sample_rate_hz=RATE, ego_noise_db_spl=60.0,
                                 rng=np.random.default_rng(2))
    audio = np.concatenate([renderer.render(1024, head_yaw_deg=0.0) for _ in range(48)])
    assert not renderer.busy
    assert level_db_spl(audio) == pytest.approx(60.0, abs=0.5)
    assert renderer.time_s == pytest.approx(48 * 1024 / RATE)


def test_stop_and_bad_inputs(rng):
    """Stopping ends a source at once; bad blocks, yaws, sources and rngs are refused."""
    renderer = StreamingRenderer(None, sample_rate_hz=RATE, rng=rng)
    ident = renderer.play(white_noise_burst(1.0, sample_rate_hz=RATE, rng=rng),
                          source_rate_hz=RATE, world_azimuth_deg=0.0)
    renderer.stop(ident)
    assert not renderer.busy
    with pytest.raises(ParameterError, match='n_frames'):
        renderer.render(0, head_yaw_deg=0.0)
    with pytest.raises(ParameterError, match='finite'):
        renderer.render(10, head_yaw_deg=float('nan'))
    with pytest.raises(AudioFormatError, match='mono'):
        renderer.play(np.zeros((10, 2)), source_rate_hz=RATE, world_azimuth_deg=0.0)
    with pytest.raises(AudioFormatError, match='silent'):
        renderer.play(np.zeros(10), source_rate_hz=RATE, world_azimuth_deg=0.0)
    with pytest.raises(ParameterError, match='speech_db_spl'):
        renderer.play(np.ones(10), source_rate_hz=RATE, world_azimuth_deg=0.0,
                      speech_db_spl=300)
    with pytest.raises(ParameterError, match='Generator'):
        StreamingRenderer(None, sample_rate_hz=RATE, rng=1)


@pytest.mark.parametrize('room', [None, RoomConfig(rt60_s=0.3)])
def test_looping_noise_source_is_steady_world_fixed_and_not_busy(room):
    """A looping noise on the left: louder at the left ear, for ever, even once faced."""
    from binaural_ssl.lab.sim.noise import speech_shaped_noise

    mono, rate = load_utterance(shipped_utterances()[0])
    noise = speech_shaped_noise(RATE, reference=mono, sample_rate_hz=RATE,
                                rng=np.random.default_rng(4))
    renderer = StreamingRenderer(None, sample_rate_hz=RATE, room=room,
                                 rng=np.random.default_rng(5))
    renderer.play(noise, source_rate_hz=RATE, world_azimuth_deg=90.0, speech_db_spl=60.0,
                  distance_m=2.0, loop=True)
    assert not renderer.busy                       # a steady source never ends a playlist
    still = np.concatenate([renderer.render(1024, head_yaw_deg=0.0) for _ in range(40)])
    power = np.mean(still[RATE // 2:].astype(np.float64) ** 2, axis=0)
    assert 10 * np.log10(power[0] / power[1]) > 2.0     # the left ear nearer the source
    assert abs(level_db_spl(still[RATE // 2:]) - 60.0) < 6.0
    faced = np.concatenate([renderer.render(1024, head_yaw_deg=90.0) for _ in range(20)])
    power = np.mean(faced[RATE // 2:].astype(np.float64) ** 2, axis=0)
    assert abs(10 * np.log10(power[0] / power[1])) < 1.5    # now in front of the nose
    # Seamless: with the head still, the output repeats with the signal's 1-s period.
    np.testing.assert_allclose(still[4000:4000 + RATE], still[4000 + RATE:4000 + 2 * RATE],
                               atol=1e-6)
