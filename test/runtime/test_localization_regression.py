"""Tests of the sub-bin regression head: training, the model file and its use by the localizer."""

from dataclasses import replace
import json

from binaural_ssl.errors import ModelError, ParameterError
from binaural_ssl.localization import load_model, localize_array, Localizer, LocalizerConfig
from binaural_ssl.localization.features import FeatureSpec
from binaural_ssl.localization.mlp import (
    regression_features, RegressionWeights, Regressor, train_regressor)
from binaural_ssl.localization.training import Dataset, regression_data
import numpy as np
import pytest


def _constant_head(model, azimuth_deg):
    """Return a regression head that answers ``azimuth_deg`` for every window."""
    n_in = model.spec.n_channels * model.angles_deg.size + model.angles_deg.size
    return RegressionWeights(
        input_mean=np.zeros(n_in, np.float32), input_std=np.ones(n_in, np.float32),
        w1=np.zeros((4, n_in), np.float32), b1=np.zeros(4, np.float32),
        w2=np.zeros((1, 4), np.float32), b2=np.array([azimuth_deg / 60.0], np.float32),
        scale_deg=60.0, span_deg=60.0)


def test_regressor_learns_a_continuous_azimuth():
    """On features that encode the azimuth smoothly the head recovers it to a fraction of a bin."""
    rng = np.random.default_rng(3)
    azimuth = rng.uniform(-60.0, 60.0, 3000)
    centres = np.arange(-90.0, 91.0, 15.0)
    bumps = np.exp(-0.5 * ((azimuth[:, None] - centres[None]) / 12.0) ** 2)
    features = (bumps + 0.02 * rng.standard_normal(bumps.shape)).astype(np.float32)
    weights = train_regressor(features, azimuth, seed=0, span_deg=60.0, epochs=30)
    test = rng.uniform(-40.0, 40.0, 200)
    test_features = np.exp(-0.5 * ((test[:, None] - centres[None]) / 12.0) ** 2)
    error = np.abs(Regressor(weights).azimuth_deg(test_features) - test)
    assert np.mean(error) < 2.0          # a 15-degree grid, resolved to under 2 degrees
    assert weights.span_deg == 60.0 and weights.w1.shape == (64, 13)


def test_averaged_heads_are_one_wider_head():
    """Three heads from seeds 5, 6, 7 stored as one: its answer is the mean of theirs."""
    rng = np.random.default_rng(4)
    azimuth = rng.uniform(-60.0, 60.0, 400)
    features = np.stack([np.sin(np.radians(azimuth)), np.cos(np.radians(azimuth)),
                         rng.standard_normal(400)], axis=1).astype(np.float32)
    merged = train_regressor(features, azimuth, seed=5, span_deg=60.0, epochs=3, n_hidden=8,
                             n_heads=3)
    singles = [train_regressor(features, azimuth, seed=seed, span_deg=60.0, epochs=3,
                               n_hidden=8) for seed in (5, 6, 7)]
    assert merged.w1.shape == (24, 3) and merged.w2.shape == (1, 24) and merged.b2.shape == (1,)
    mean = np.mean([Regressor(w).azimuth_deg(features) for w in singles], axis=0)
    np.testing.assert_allclose(Regressor(merged).azimuth_deg(features), mean, atol=1e-3)
    assert np.ptp([Regressor(w).azimuth_deg(features[:1])[0] for w in singles]) > 1e-3
    with pytest.raises(ParameterError, match='n_heads must be between 1 and 20'):
        train_regressor(features, azimuth, seed=5, span_deg=60.0, n_heads=0)


def test_regression_features_join_the_input_and_the_posterior():
    """The head reads the flattened Eq. (9) input followed by the posterior."""
    inputs = np.arange(2 * 3 * 4, dtype=float).reshape(2, 3, 4)
    posterior = np.full((2, 4), 0.25)
    out = regression_features(inputs, posterior)
    assert out.shape == (2, 16)
    np.testing.assert_array_equal(out[1, :12], inputs[1].ravel())
    np.testing.assert_array_equal(out[:, 12:], posterior)


def test_regression_data_needs_off_grid_windows():
    """Recordings at the trained angles only (a lab's manifest) get no head; simulated data do."""
    spec = FeatureSpec()
    n = 40
    azimuths = np.tile([-30.0, 30.0, 75.0, -12.0], 10)
    s = np.zeros((n, spec.n_channels, spec.n_neurons))
    data = Dataset(s_mso=s, s_lso=s, targets=np.ones((n, 1)), on_grid=np.ones(n, bool),
                   angles_deg=np.array([0.0]), spec=spec, window_s=0.5, full_circle=False,
                   azimuths_deg=azimuths)
    assert regression_data(data, span_deg=60.0) is None
    data.on_grid = np.abs(azimuths) == 30.0
    mask = regression_data(data, span_deg=60.0)
    np.testing.assert_array_equal(mask, np.abs(azimuths) <= 60.0)
    assert regression_data(data, span_deg=0.0) is None
    data.azimuths_deg = None
    assert regression_data(data, span_deg=60.0) is None


def test_localizer_uses_the_head_only_for_confident_frontal_windows():
    """Frontal confident posterior near the head's answer: the head; elsewhere: interpolation."""
    model = load_model()
    model = replace(model, regression=_constant_head(model, 3.0))
    localizer = Localizer(model)
    inputs = np.zeros((model.spec.n_channels, model.angles_deg.size))
    at_zero = np.full(13, 0.01)
    at_zero[6] = 0.88
    assert localizer._refine(0.0, inputs, at_zero) == pytest.approx(3.0, abs=1e-5)
    flat = np.full(13, 1 / 13)
    assert localizer._refine(0.0, inputs, flat) == 0.0                 # not confident
    assert localizer._refine(60.0, inputs, at_zero) == 60.0            # not frontal
    far = replace(model, regression=_constant_head(model, 12.0))
    assert Localizer(far)._refine(0.0, inputs, at_zero) == 0.0         # beyond half a bin
    off = Localizer(model, config=LocalizerConfig(use_regression=False))
    assert off._refine(0.0, inputs, at_zero) == 0.0
    no_mlp = Localizer(model, config=LocalizerConfig(use_mlp=False))
    assert no_mlp._refine(0.0, None, at_zero) == 0.0


def test_head_round_trips_and_files_without_one_still_load(tmp_path):
    """The head is saved as plain arrays and reloaded; a model file without one loads too."""
    model = load_model()
    with_head = replace(model, regression=_constant_head(model, 3.0),
                        regression_within_deg=40.0)
    json_path, npz_path = with_head.save(tmp_path / 'head.json')
    again = load_model(json_path)
    np.testing.assert_array_equal(again.regression.b2, with_head.regression.b2)
    assert again.regression_within_deg == 40.0 and again.regression.span_deg == 60.0
    with np.load(npz_path, allow_pickle=False) as data:
        assert 'reg_w1' in data.files
    old_json, _ = replace(model, regression=None).save(tmp_path / 'old.json')
    assert 'regression' not in json.loads(old_json.read_text())
    old = load_model(old_json)
    assert old.regression is None
    audio = np.random.default_rng(0).standard_normal((32000, 2)).astype(np.float32) * 0.1
    audio[:16000] *= 1e-3           # a quiet second, then a source: the gate opens
    estimates = localize_array(audio, sample_rate_hz=16000, model=old)
    assert any(e.active and np.isfinite(e.azimuth_deg) for e in estimates)
    bad = replace(with_head, regression=replace(with_head.regression,
                                                w1=np.zeros((4, 7), np.float32)))
    bad_json, _ = bad.save(tmp_path / 'bad.json')
    with pytest.raises(ModelError, match='regression head shapes'):
        load_model(bad_json)
