"""The sub-bin regression head on rendered talkers: the score, the shipped model, --manifest."""

from binaural_ssl.lab.benchmarks.ssl_benchmark import score_rows
from binaural_ssl.localization import load_model, Localizer, LocalizerConfig
import numpy as np
import pytest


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
