"""Tests of the sub-bin regression head: training, the model file and its use by the localizer."""

from dataclasses import replace
import json

from binaural_ssl.errors import ModelError, ParameterError
from binaural_ssl.lab.benchmarks.ssl_benchmark import score_rows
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


def test_benchmark_scores_off_grid_mae_within_40_deg():
    """mae_40_offgrid counts only off-grid talkers within 40 deg that have an estimate."""
    rows = [{'kind': kind, 'truth_deg': truth, 'estimate_deg': est, 'flagged': False}
            for kind, truth, est in [('grid', 0.0, 4.0), ('offgrid', 23.0, 20.0),
                                     ('offgrid', -37.0, -36.0), ('offgrid', 52.0, 40.0),
                                     ('offgrid', 8.0, float('nan'))]]
    s = score_rows(rows)
    assert s['mae_40_offgrid'] == pytest.approx(2.0)
    assert s['n_40_offgrid'] == 2


def test_shipped_model_resolves_off_grid_talkers_below_the_bin_width():
    """Held-out speech between the 15-degree bins, Soundman-like room: ~1 deg with the head."""
    from binaural_ssl.lab.sim import tts
    from binaural_ssl.lab.sim.render import render_source
    from binaural_ssl.lab.sim.room import RoomConfig

    utterances = [u for u in tts.shipped_utterances() if u.voice in tts.EVAL_VOICES]
    model = load_model()
    assert model.regression is not None
    errors = {True: [], False: []}
    for k, azimuth in enumerate((-33.0, -23.0, 8.0, 19.0)):
        mono, rate = tts.load_utterance(utterances[k % len(utterances)])
        mono = np.concatenate([np.zeros(rate // 2, np.float32), mono])
        audio = render_source(mono, source_rate_hz=rate, azimuth_deg=azimuth,
                              room=RoomConfig(rt60_s=0.25), speech_db_spl=60.0,
                              rng=np.random.default_rng(k))
        for use in errors:
            localizer = Localizer(model, config=LocalizerConfig(use_regression=use))
            errors[use] += [abs(e.azimuth_deg - azimuth)
                            for e in localizer.process(audio) + localizer.flush() if e.active]
    assert len(errors[True]) >= 20
    # Measured: 1.1 deg with the head, 1.7 deg interpolating the posterior.
    assert np.mean(errors[True]) < 2.0
    assert np.mean(errors[True]) < np.mean(errors[False])


def _rendered_manifest(folder, azimuths, *, voices):
    """Write KEMAR renderings of shipped utterances at ``azimuths`` and their manifest."""
    from binaural_ssl.audio import write_wav
    from binaural_ssl.lab.sim import tts
    from binaural_ssl.lab.sim.render import render_source

    utterances = [u for u in tts.shipped_utterances() if u.voice in voices]
    rows = ['file,azimuth_deg']
    for k, azimuth in enumerate(azimuths):
        mono, rate = tts.load_utterance(utterances[k % len(utterances)])
        ears = render_source(mono, source_rate_hz=rate, azimuth_deg=azimuth,
                             rng=np.random.default_rng(k))
        write_wav(folder / f'rec{k:02d}.wav', ears / float(np.max(np.abs(ears))), 16000)
        rows.append(f'rec{k:02d}.wav,{azimuth:g}')
    (folder / 'manifest.csv').write_text('\n'.join(rows) + '\n')
    return folder / 'manifest.csv'


def test_a_manifest_with_recordings_between_the_angles_trains_the_head(tmp_path, capsys):
    """`train --manifest`: recordings on the 15-degree grid and between it give a head."""
    from binaural_ssl.cli import main
    from binaural_ssl.lab.sim import tts

    grid = [-45.0, -30.0, -15.0, 0.0, 15.0, 30.0, 45.0]
    between = [-38.0, -22.0, -7.0, 4.0, 11.0, 26.0, 37.0]
    manifest = _rendered_manifest(tmp_path, grid * 2 + between * 2, voices=tts.TRAIN_VOICES)
    out = tmp_path / 'lab.json'
    assert main(['train', '--manifest', str(manifest), '--epochs', '30', '--out', str(out)]) == 0
    model = load_model(out)
    assert model.regression is not None and model.regression.span_deg == 60.0
    assert model.angles_deg.tolist() == grid
    assert 'between trained angles' in capsys.readouterr().err
    figures = model.metadata['training_figures']
    assert figures['n_regression_windows'] == figures['n_windows']     # all within 60 deg
    assert model.metadata['n_off_grid_windows'] > 0.3 * figures['n_windows']
    # The head fits the azimuths between the bins to under half a bin (7.5 deg).
    assert figures['regression_train_mae_deg'] < 7.5, figures
    assert main(['train', '--manifest', str(manifest), '--epochs', '3',
                 '--regression-span-deg', '0', '--out', str(out)]) == 0
    assert load_model(out).regression is None


def test_manifest_angle_errors_are_one_line(tmp_path, capsys):
    """Too few trained angles, recordings beyond them, a bad step: one line each."""
    from binaural_ssl.cli import main
    from binaural_ssl.lab.sim import tts

    out = str(tmp_path / 'm.json')
    cases = [([-7.0, 4.0, 11.0], 'need recordings at two or more trained angles'),
             ([-15.0, 0.0, 22.0], 'recordings at [22.0] deg lie beyond the trained angles')]
    for k, (azimuths, message) in enumerate(cases):
        folder = tmp_path / f'case{k}'
        folder.mkdir()
        manifest = _rendered_manifest(folder, azimuths, voices=tts.TRAIN_VOICES)
        assert main(['train', '--manifest', str(manifest), '--out', out]) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], err
    assert main(['train', '--manifest', str(manifest), '--angle-step-deg', '7',
                 '--out', out]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and '--angle-step-deg must divide 180' in err[0], err
    assert main(['train', '--manifest', str(manifest), '--regression-span-deg', '5',
                 '--out', out]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and '--regression-span-deg must be 0 or between 10' in err[0], err
