"""The model files: the shipped models, round trips, bad and hostile files; the bin tracker."""

import json

from binaural_ssl.errors import ModelError
from binaural_ssl.localization import default_model_path, load_model
from binaural_ssl.localization.tracking import BinTracker
import numpy as np
import pytest


@pytest.fixture(scope='module')
def model():
    """Load the shipped default model once."""
    return load_model()


def test_shipped_model_is_small_and_described(model):
    """The default model: KEMAR, 16 kHz, the 13 paper angles, < 3 MB, no pickle."""
    json_path = default_model_path()
    npz_path = json_path.with_suffix('.npz')
    assert json_path.stat().st_size + npz_path.stat().st_size < 3e6
    meta = json.loads(json_path.read_text())
    assert meta['sample_rate_hz'] == 16000
    assert meta['feature_spec']['filterbank'] == {'n_channels': 20, 'low_hz': 200.0,
                                                  'high_hz': 4000.0}
    np.testing.assert_allclose(model.angles_deg, np.arange(-90, 91, 15))
    assert 'seed' in meta['metadata']
    with np.load(npz_path, allow_pickle=False) as data:
        assert all(data[name].dtype != object for name in data.files)


def test_save_load_round_trip(model, tmp_path):
    """Saving and loading keeps every array and the metadata."""
    json_path, npz_path = model.save(tmp_path / 'copy.json')
    again = load_model(json_path)
    np.testing.assert_array_equal(again.ic.e_mso, model.ic.e_mso.astype(np.float32))
    np.testing.assert_array_equal(again.mlp.w1, model.mlp.w1)
    assert again.spec == model.spec and again.metadata == model.metadata
    assert load_model(npz_path).angles_deg.tolist() == model.angles_deg.tolist()


def test_bad_model_files_give_model_error(model, tmp_path):
    """Missing, corrupt, foreign and pickled model files raise ModelError."""
    with pytest.raises(ModelError, match='no such model file'):
        load_model(tmp_path / 'absent.json')
    (tmp_path / 'junk.json').write_text('{not json')
    with pytest.raises(ModelError, match='not a model file'):
        load_model(tmp_path / 'junk.json')
    (tmp_path / 'other.json').write_text('{"format": "something else"}')
    with pytest.raises(ModelError, match='not a binaural_ssl SSL model'):
        load_model(tmp_path / 'other.json')
    json_path, npz_path = model.save(tmp_path / 'evil.json')
    np.savez(npz_path, angles_deg=np.array([object()], dtype=object))
    with pytest.raises(ModelError, match='corrupt'):
        load_model(json_path)
    npz_path.unlink()
    with pytest.raises(ModelError, match='arrays file is missing'):
        load_model(json_path)


def test_tracker_follows_a_jump_and_smooths_noise():
    """The bin filter keeps a steady source and moves to a new one within a few windows."""
    centres = np.arange(-90.0, 91.0, 15.0)
    tracker = BinTracker(centres, full_circle=False, speed_deg_s=30.0, hop_s=0.25,
                         jump_probability=0.05)
    at = np.full(13, 0.02)
    at[5] = 1.0
    for _ in range(5):
        belief = tracker.update(at / at.sum())
    assert np.argmax(belief) == 5
    noisy = np.full(13, 1 / 13)
    assert np.argmax(tracker.update(noisy)) == 5
    moved = np.full(13, 0.02)
    moved[10] = 1.0
    for _ in range(4):
        belief = tracker.update(moved / moved.sum())
    assert np.argmax(belief) == 10


def test_the_numpy_mlp_matches_torch():
    """The CPU path computes the MLP in numpy; torch on the same weights agrees."""
    import torch

    from binaural_ssl.localization.mlp import MLPClassifier

    weights = load_model().mlp
    inputs = np.random.default_rng(3).random((64, weights.w1.shape[1]))
    x = torch.from_numpy(((inputs - weights.input_mean) / weights.input_std).astype(np.float32))
    hidden = torch.tanh(x @ torch.from_numpy(weights.w1).T + torch.from_numpy(weights.b1))
    logits = hidden @ torch.from_numpy(weights.w2).T + torch.from_numpy(weights.b2)
    expected = torch.softmax(logits, dim=1).numpy()
    got = MLPClassifier(weights).posterior(inputs)
    assert np.allclose(got, expected, atol=1e-5)
    assert np.array_equal(got.argmax(axis=1), expected.argmax(axis=1))


def test_crafted_model_files_are_refused_before_allocation(model, tmp_path):
    """A huge declared shape, NaN numbers, arrays elsewhere, or mismatched angles: one line."""
    import zipfile

    json_path, npz_path = model.save(tmp_path / 'm.json')
    meta = json.loads(json_path.read_text())
    with zipfile.ZipFile(npz_path, 'a') as archive:     # an unused member declaring 8 TB
        header = np.lib.format.header_data_from_array_1_0(np.zeros(1))
        header['shape'] = (1 << 40,)
        with archive.open('huge.npy', 'w') as stream:
            np.lib.format.write_array_header_1_0(stream, header)
    with pytest.raises(ModelError, match=r'huge\.npy makes them larger than 256 MiB'):
        load_model(json_path)
    model.save(json_path)
    for key, value, message in [('softmax_gain', float('nan'), 'softmax_gain must be a positive'),
                                ('arrays', '../m.npz', "'arrays' must name a file beside"),
                                ('angles_deg', meta['angles_deg'][:5],
                                 r'the 5 angles of the \.json do not match the 13')]:
        json_path.write_text(json.dumps(dict(meta, **{key: value})))
        with pytest.raises(ModelError, match=message):
            load_model(json_path)


@pytest.mark.parametrize('text, kind', [('[' * 100000 + ']' * 100000, 'RecursionError'),
                                        ('{"format_version": ' + '9' * 5000 + '}', 'ValueError')])
def test_hostile_model_json_is_one_model_error(tmp_path, text, kind):
    """Deep nesting and a 5000-digit number: a ModelError naming the cause, no traceback."""
    from binaural_ssl.errors import ModelError
    from binaural_ssl.localization.model import load_model

    path = tmp_path / 'model.json'
    path.write_text(text, encoding='utf-8')
    with pytest.raises(ModelError, match=f'not a model file \\({kind}'):
        load_model(path)


@pytest.mark.parametrize('path, value, message', [
    (('regression', 'scale_deg'), float('nan'), r'regression scale_deg must be in \(0, 360\]'),
    (('regression', 'scale_deg'), -60.0, r'regression scale_deg must be in \(0, 360\]'),
    (('regression', 'span_deg'), 0.0, r'regression span_deg must be in \(0, 180\]'),
    (('regression', 'within_deg'), float('nan'), r'regression within_deg must be in'),
    (('regression', 'within_deg'), 1e9, r'regression within_deg must be in'),
    (('full_circle',), 'false', "'full_circle' must be true or false, got 'false'"),
])
def test_model_fields_that_change_estimates_are_validated(tmp_path, path, value, message):
    """
    A crafted copy of the shipped model (issue 35): the fields that change estimates.

    The regression head's scale multiplies and its ``within_deg`` gates every frontal
    estimate, and ``full_circle`` ('false' read as true) mirrors the posterior; NaN, negative
    or absurd values loaded without a word.
    """
    import shutil

    shipped = default_model_path()
    shutil.copy(shipped.with_suffix('.npz'), tmp_path / shipped.with_suffix('.npz').name)
    meta = json.loads(shipped.read_text())
    target = meta
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    json_path = tmp_path / shipped.name
    json_path.write_text(json.dumps(meta))
    with pytest.raises(ModelError, match=message):
        load_model(json_path)
