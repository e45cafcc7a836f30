"""Tests of the streaming Localizer: chunked == batch, gate, tracking, configuration errors."""

from dataclasses import replace

from binaural_ssl.errors import AudioFormatError, ModelError, ParameterError
from binaural_ssl.localization import load_model, Localizer, LocalizerConfig
from binaural_ssl.localization.features import FeatureSpec
import numpy as np
import pytest


@pytest.fixture(scope='module')
def model():
    """Load the shipped default model once."""
    return load_model()


def _source(rng, n: int, delay: int = 3, gap: tuple[int, int] | None = None):
    x = rng.standard_normal(n + 16) * 0.05
    audio = np.stack([x[8:8 + n], 0.8 * x[8 - delay:8 - delay + n]], axis=1)
    if gap is not None:
        audio[gap[0]:gap[1]] *= 1e-3
    return audio.astype(np.float32)


def _run_chunks(localizer, audio, cuts):
    out = []
    for a, b in zip(cuts[:-1], cuts[1:]):
        out += localizer.process(audio[a:b])
    return out + localizer.flush()


@pytest.mark.parametrize('tracking', [False, True])
def test_streaming_equals_batch(model, rng, tracking):
    """Any chunking gives the same windows, azimuths, posteriors and gate decisions."""
    audio = _source(rng, 16000 * 3, gap=(16000, 24000))
    config = LocalizerConfig(tracking=tracking)
    batch = Localizer(model, config=config)
    whole = batch.process(audio) + batch.flush()
    stream = Localizer(model, config=config)
    cuts = np.unique(np.concatenate([[0, audio.shape[0]],
                                     rng.integers(0, audio.shape[0], 40), [1, 2, 8000]]))
    pieces = _run_chunks(stream, audio, cuts)
    assert [e.t_end_s for e in pieces] == [e.t_end_s for e in whole]
    assert len(whole) == 11
    for a, b in zip(whole, pieces):
        assert a.active == b.active
        if a.active:
            assert a.azimuth_deg == pytest.approx(b.azimuth_deg, abs=1e-6)
            np.testing.assert_allclose(a.posterior, b.posterior, atol=1e-6)


def test_estimates_carry_posterior_confidence_variance(model, rng):
    """Active estimates: posterior over the bins summing to 1, confidence = its max."""
    localizer = Localizer(model)
    audio = np.concatenate([np.zeros((8000, 2), np.float32), _source(rng, 16000)])
    estimates = localizer.process(audio)
    active = [e for e in estimates if e.active]
    assert active
    for est in active:
        assert est.posterior.shape == localizer.bin_centres_deg.shape
        assert est.posterior.sum() == pytest.approx(1.0)
        assert est.confidence == pytest.approx(est.posterior.max())
        assert 0.0 < est.confidence <= 1.0 and est.variance_deg2 >= 1.0
        assert -90.0 <= est.azimuth_deg <= 90.0


def test_silence_and_steady_noise_give_no_estimate(model, rng):
    """Digital silence and steady noise are inactive windows without an azimuth."""
    localizer = Localizer(model)
    silent = localizer.process(np.zeros((16000 * 2, 2), np.int16))
    assert silent and not any(e.active for e in silent)
    assert all(np.isnan(e.azimuth_deg) for e in silent)
    localizer.reset()
    steady = (rng.standard_normal((16000 * 6, 2)) * 0.01).astype(np.float32)
    estimates = localizer.process(steady)
    assert sum(e.active for e in estimates) <= 1


def test_short_stream_gets_one_estimate_on_flush(model, rng):
    """A stream shorter than a window is completed with silence by flush()."""
    localizer = Localizer(model)
    assert localizer.process(_source(rng, 3000)) == []
    out = localizer.flush()
    assert len(out) == 1 and out[0].t_end_s == pytest.approx(0.5)


def test_model_for_another_rate_is_refused(model):
    """The API refuses a model for another sample rate with ModelError."""
    other = replace(model, spec=replace(model.spec, sample_rate_hz=48000))
    with pytest.raises(ModelError, match='48000 Hz'):
        Localizer(other, config=LocalizerConfig(sample_rate_hz=16000))
    with pytest.raises(ModelError, match='16000 Hz'):
        Localizer(model, config=LocalizerConfig(sample_rate_hz=48000))
    assert FeatureSpec(sample_rate_hz=48000).n_neurons > model.spec.n_neurons


def test_bad_chunks_and_config_are_rejected(model):
    """Mono, NaN and wrong types raise AudioFormatError; bad config ParameterError."""
    localizer = Localizer(model)
    with pytest.raises(AudioFormatError, match='shape'):
        localizer.process(np.zeros(100, np.float32))
    with pytest.raises(AudioFormatError, match='NaN'):
        localizer.process(np.full((100, 2), np.nan, np.float32))
    with pytest.raises(AudioFormatError, match='numpy'):
        localizer.process([[0.0, 0.0]])
    with pytest.raises(ParameterError, match='window_s must be between 0.05 and 2'):
        LocalizerConfig(window_s=3.0)
    with pytest.raises(ParameterError, match='hop_s'):
        LocalizerConfig(window_s=0.5, hop_s=0.8)
