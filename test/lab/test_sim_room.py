"""Tests of the room: RT60 tolerance, reflections from their own directions, SPL calibration."""

from binaural_ssl.errors import AudioFormatError, ParameterError
from binaural_ssl.lab.sim.head import load_head
from binaural_ssl.lab.sim.levels import active_rms, level_db_spl, rms_to_db_spl
from binaural_ssl.lab.sim.render import render_source
from binaural_ssl.lab.sim.room import (binaural_room_ir, measure_rt60_s, room_ir_parts,
                                       RoomConfig)
from binaural_ssl.lab.sim.tts import load_utterance, shipped_utterances
import numpy as np
import pytest

RATE = 16000


@pytest.fixture(scope='module')
def kemar():
    """Load the KEMAR once."""
    return load_head('kemar')


def test_measure_rt60_on_a_known_decay(rng):
    """Schroeder/T20 gives the decay time of synthetic exponentially decaying noise."""
    t = np.arange(int(1.0 * RATE)) / RATE
    ir = rng.standard_normal(t.size) * np.exp(-3.0 * np.log(10.0) * t / 0.4)
    assert measure_rt60_s(ir, sample_rate_hz=RATE) == pytest.approx(0.4, rel=0.03)


@pytest.mark.parametrize('rt60_s', [0.25, 0.3, 0.5, 0.8])
@pytest.mark.parametrize('azimuth_deg', [0.0, -60.0])
def test_rt60_of_the_rendered_ir_within_20_percent(kemar, rt60_s, azimuth_deg):
    """The RT60 measured on a rendered binaural room IR is within 20 % of the request."""
    ir = binaural_room_ir(kemar, azimuth_deg=azimuth_deg, room=RoomConfig(rt60_s=rt60_s),
                          sample_rate_hz=RATE, rng=np.random.default_rng(1))
    assert ir.shape[1] == 2 and ir.dtype == np.float32
    assert measure_rt60_s(ir, sample_rate_hz=RATE) == pytest.approx(rt60_s, rel=0.2)


def test_room_keeps_the_direct_sound_cues(kemar):
    """In the room, the direct sound of a source at +90 deg still reaches the left ear first."""
    direct, reverberant = room_ir_parts(kemar, azimuth_deg=90.0, room=RoomConfig(),
                                        sample_rate_hz=RATE, rng=np.random.default_rng(2))
    onset = [int(np.argmax(np.abs(direct[:, ear]) > 0.2 * np.abs(direct).max()))
             for ear in (0, 1)]
    assert onset[0] < onset[1]
    assert np.sum(direct[:, 0] ** 2) > 3.0 * np.sum(direct[:, 1] ** 2)
    assert np.sum(reverberant ** 2) > 0.1 * np.sum(direct ** 2)


def test_early_reflection_arrives_from_the_near_wall(kemar):
    """Near the right-hand wall, the first reflections of a frontal source come from the right."""
    room = RoomConfig(rt60_s=0.3, head_position_m=(3.0, 0.6, 1.5))
    direct, reverberant = room_ir_parts(kemar, azimuth_deg=0.0, room=room, sample_rate_hz=RATE,
                                        rng=np.random.default_rng(3))
    start = int(np.argmax(np.abs(direct).max(axis=1) > 0))
    early = reverberant[start:start + int(0.004 * RATE)]
    assert abs(10 * np.log10(np.sum(direct[:, 0] ** 2) / np.sum(direct[:, 1] ** 2))) < 0.5
    assert np.sum(early[:, 1] ** 2) > 2.0 * np.sum(early[:, 0] ** 2)


def test_room_ir_level_reference(kemar):
    """Averaged over directions and ears the BRIR has unit energy (within 1 dB)."""
    energies = [np.sum(binaural_room_ir(kemar, azimuth_deg=a, room=RoomConfig(rt60_s=0.4),
                                        sample_rate_hz=RATE,
                                        rng=np.random.default_rng(4)).astype(float) ** 2) / 2
                for a in range(-180, 180, 45)]
    assert 10 * np.log10(np.mean(energies)) == pytest.approx(0.0, abs=1.0)


@pytest.mark.parametrize('speech_db_spl', [60.0, 80.0])
def test_speech_level_at_the_ears(speech_db_spl):
    """Speech at 60/80 dB SPL gives 60/80 dB SPL at the ears, averaged over directions (1 dB)."""
    utterance = shipped_utterances()[0]
    mono, rate = load_utterance(utterance)
    powers = [active_rms(render_source(mono, source_rate_hz=rate, azimuth_deg=a,
                                       speech_db_spl=speech_db_spl,
                                       rng=np.random.default_rng(5)),
                         sample_rate_hz=RATE) ** 2 for a in range(-180, 180, 30)]
    assert rms_to_db_spl(np.sqrt(np.mean(powers))) == pytest.approx(speech_db_spl, abs=1.0)


def test_ego_noise_level_at_the_ears():
    """Ego noise at 60 dB SPL adds 60 dB SPL (within 0.5 dB) to the rendered speech."""
    mono, rate = load_utterance(shipped_utterances()[1])
    room = RoomConfig(rt60_s=0.3)
    clean = render_source(mono, source_rate_hz=rate, azimuth_deg=30.0, room=room,
                          speech_db_spl=80.0, rng=np.random.default_rng(6))
    noisy = render_source(mono, source_rate_hz=rate, azimuth_deg=30.0, room=room,
                          speech_db_spl=80.0, ego_noise_db_spl=60.0,
                          rng=np.random.default_rng(6))
    assert noisy.shape == clean.shape
    assert level_db_spl(noisy - clean) == pytest.approx(60.0, abs=0.5)


def test_bad_room_inputs(kemar):
    """Out-of-range rooms, heads outside, sources beyond the walls and short IRs are refused."""
    with pytest.raises(ParameterError, match='rt60_s must be between 0.1 and 2.0 s, got 5'):
        RoomConfig(rt60_s=5)
    with pytest.raises(ParameterError, match='between 2 and 50 m'):
        RoomConfig(size_m=(1.0, 5.0, 3.0))
    with pytest.raises(ParameterError, match='inside the room'):
        RoomConfig(head_position_m=(7.0, 1.0, 1.0))
    with pytest.raises(ParameterError, match='three numbers'):
        RoomConfig(size_m='big')
    with pytest.raises(ParameterError, match='outside the room'):
        binaural_room_ir(kemar, azimuth_deg=0.0, distance_m=5.0, room=RoomConfig(),
                         sample_rate_hz=RATE, rng=np.random.default_rng(0))
    with pytest.raises(AudioFormatError, match='T20 needs'):
        measure_rt60_s(np.ones(100), sample_rate_hz=RATE)
