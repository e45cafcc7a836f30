"""The Whisper tiny.en engine: the mel front end, text cleaning, bad input, its window."""

from binaural_ssl.errors import AudioFormatError, ModelError, ParameterError
from binaural_ssl.model_files import whisper_model_dir
from binaural_ssl.speech.engines import make_engine
from binaural_ssl.speech.engines.whisper import (clean_text, log_mel_spectrogram,
                                                 MAX_UTTERANCE_S, mel_filterbank, WhisperConfig,
                                                 WhisperEngine)
from binaural_ssl.speech.worker import default_pipeline_factory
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


def test_a_model_folder_of_ones_own_reaches_the_engine():
    """The bridge's whisper_model_path (here tiny.en's folder, named) is the engine's model."""
    folder = str(whisper_model_dir())
    kwargs = {'domain': ['turn left', 'turn right'], 'sample_rate_hz': SR, 'channel': 'louder',
              'nbest': 10, 'whisper_model_path': folder}
    pipeline = default_pipeline_factory(**kwargs)
    assert pipeline.engine.config.model_path == folder
    assert pipeline.engine.config.beam_size == 10
    with pytest.raises(ParameterError, match="needs engine whisper, got 'pocketsphinx'"):
        default_pipeline_factory(**kwargs, engine='pocketsphinx')


def test_window_grows_with_a_long_utterance():
    """15 s by default; a longer utterance gets the next second above it (+0.5 s), <= 30 s."""
    config = WhisperConfig()
    assert config.window_frames(3.0) == 1500
    assert config.window_frames(20.2) == 2100
    assert config.window_frames(29.9) == 3000
