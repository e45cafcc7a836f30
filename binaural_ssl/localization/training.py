"""
Training: build spike-count data sets (simulated or recorded) and fit the IC weights and MLP.

Two sources of training data:

- ``binaural_ssl.lab.training.simulated_dataset`` (the lab): the simulator renders bursts and
  TTS speech at the trained and off-grid angles in the conditions of a ``TrainingRecipe``
  (``binaural_ssl.lab.recipe``, with the simulator's constants).
- ``manifest_dataset``: a folder of a lab's own stereo recordings plus a manifest (CSV with
  columns ``file, azimuth_deg``, or a JSON list of such objects): how a lab calibrates the
  package to its robot head, as the paper trained on iCub recordings. Recordings between the
  trained angles are its off-grid sources.

``fit_model`` then fits Eqs. (2)-(8) on the windows at the trained angles and the MLP on all
windows (off-grid windows with targets split between the two neighbouring angles, which makes
the posterior interpolation of the localizer meaningful between bins), and, where the data
hold off-grid sources, the regression head on the continuous azimuth of the windows within
``regression_span_deg`` of the nose (sub-bin resolution; the paper's future work).
"""

from collections.abc import Callable
from dataclasses import dataclass, field
import math
from pathlib import Path

from binaural_ssl.audio import read_stereo_wav, resample
from binaural_ssl.errors import DataFormatError
from binaural_ssl.localization.features import clip_features, FeatureSpec
from binaural_ssl.localization.ic import (
    channel_softmax, fit_ic, ic_posterior, ic_response, ICConfig)
from binaural_ssl.localization.mlp import (
    MLPClassifier, regression_features, Regressor, train_mlp, train_regressor)
from binaural_ssl.localization.model import SSLModel
from binaural_ssl.manifests import read_rows
from binaural_ssl.ranges import Range
import numpy as np
import numpy.typing as npt

Progress = Callable[[str], None]


def quiet(_: str) -> None:
    """Discard a progress line (the default ``Progress``)."""


ANGLE_STEP = Range(1.0, 90.0, 'deg', 'spacing of the trained angles')
"""The bounds of a training set's angle step (the recipe's, and ``manifest_dataset``'s)."""


@dataclass
class Dataset:
    """
    Spike counts of training windows with their targets.

    Attributes
    ----------
    s_mso, s_lso : np.ndarray, shape (N, I, J)
        Spike counts.
    targets : np.ndarray, shape (N, K)
        Target distribution over the angles.
    on_grid : np.ndarray, shape (N,), bool
        Windows whose source sits on a trained angle (used for the IC fit).
    angles_deg : np.ndarray, shape (K,)
        Trained azimuths.
    spec : FeatureSpec
        Front end used.
    window_s : float
        Window length.
    info : dict
        What went in (voices, sentences, counts), for the model metadata.
    azimuths_deg : np.ndarray, shape (N,), optional
        True azimuth of each window's source (deg): the regression head's target.

    """

    s_mso: npt.NDArray[np.float64]
    s_lso: npt.NDArray[np.float64]
    targets: npt.NDArray[np.float64]
    on_grid: npt.NDArray[np.bool_]
    angles_deg: npt.NDArray[np.float64]
    spec: FeatureSpec
    window_s: float
    full_circle: bool
    info: dict = field(default_factory=dict)
    azimuths_deg: npt.NDArray[np.float64] | None = None


def soft_target(azimuth_deg: float, angles_deg: npt.NDArray[np.float64], *,
                full_circle: bool) -> npt.NDArray[np.float64]:
    """
    Return the target over the angles for a source at ``azimuth_deg``, shape (K,).

    On a trained angle it is one-hot; between two neighbours it is split linearly between
    them (so the posterior's centroid recovers the azimuth).
    """
    angles = np.asarray(angles_deg, dtype=np.float64)
    n = angles.size
    target = np.zeros(n)
    if full_circle:
        step = 360.0 / n
        pos = ((azimuth_deg - angles[0]) % 360.0) / step
        lo = int(math.floor(pos)) % n
        frac = pos - math.floor(pos)
        target[lo] += 1.0 - frac
        target[(lo + 1) % n] += frac
        return target
    pos = float(np.interp(azimuth_deg, angles, np.arange(n)))
    lo = min(int(math.floor(pos)), n - 1)
    frac = pos - lo
    target[lo] += 1.0 - frac
    if frac > 0:
        target[lo + 1] += frac
    return target


def loud_windows(energy: npt.NDArray[np.float64], *, keep_db: float = 10.0
                 ) -> npt.NDArray[np.bool_]:
    """Return the windows within ``keep_db`` of the loudest (``energy``: windows x bands)."""
    total = energy.sum(axis=1)
    return total >= total.max() * 10.0 ** (-keep_db / 10.0)


def read_manifest(path: str | Path) -> list[tuple[Path, float]]:
    """
    Read a recordings manifest: CSV (header with ``file`` and ``azimuth_deg``) or JSON.

    The JSON form is a list of ``{"file": ..., "azimuth_deg": ...}`` objects. File paths are
    relative to the manifest's folder. Raises ``DataFormatError`` with one line.
    """
    out = []
    for n, row, file in read_rows(path, ('file', 'azimuth_deg')):
        try:
            if isinstance(row['azimuth_deg'], bool):     # JSON true is no angle (float() takes it)
                raise TypeError
            azimuth = float(row['azimuth_deg'])
        except (TypeError, ValueError):
            raise DataFormatError(
                f'{path}: entry {n}: azimuth_deg {row["azimuth_deg"]!r} is not a number'
            ) from None
        if not math.isfinite(azimuth) or not -180.0 <= azimuth <= 180.0:
            raise DataFormatError(f'{path}: entry {n}: azimuth_deg must be in -180..180, '
                                  f'got {azimuth}')
        out.append((file, azimuth))
    return out


MAX_RECORDING_S = 300.0
"""Longest recording ``manifest_dataset`` reads (5 min): a file is filtered whole, at about
3 MB of memory per second at 16 kHz, so a longer one is refused before it is read (split it
into several rows at the same azimuth)."""
SILENT_PEAK = 1.0 / 32768.0
"""A recording whose peak stays below one 16-bit step holds no sound to train on."""


def check_recording_lengths(entries: list[tuple[Path, float]], manifest: str | Path) -> None:
    """Refuse, from the files' headers alone, a recording longer than ``MAX_RECORDING_S``."""
    import soundfile

    for n, (file, _) in enumerate(entries, start=1):
        try:
            info = soundfile.info(str(file))
        except (RuntimeError, soundfile.LibsndfileError) as exc:
            raise DataFormatError(f'{manifest}: entry {n}: {file} is not a readable audio file '
                                  f'({exc})') from None
        duration_s = info.frames / info.samplerate
        if duration_s > MAX_RECORDING_S:
            raise DataFormatError(
                f'{manifest}: entry {n}: {file} lasts {duration_s:.0f} s, more than the '
                f'{MAX_RECORDING_S:.0f} s a recording may (split it into several rows)')


def trained_angles(azimuths_deg: npt.ArrayLike, step_deg: float) -> npt.NDArray[np.float64]:
    """Return the distinct azimuths on multiples of ``step_deg`` (trained angles), ascending."""
    azimuths = np.unique(np.asarray(azimuths_deg, dtype=np.float64))
    steps = azimuths / step_deg
    return azimuths[np.abs(steps - np.round(steps)) < 1e-6]


def manifest_dataset(manifest: str | Path, *, sample_rate_hz: int = 16000,
                     interaural_distance_m: float = 0.18, window_s: float = 0.5,
                     hop_s: float = 0.25, angle_step_deg: float = 15.0,
                     progress: Progress = quiet) -> Dataset:
    """
    Build a data set from recordings at known azimuths.

    The trained angles are the recorded azimuths on multiples of ``angle_step_deg`` (the
    paper's 15 deg). Recordings between them are off-grid sources, as in the simulated set:
    their windows' targets are split between the two neighbouring angles (``soft_target``)
    and, within the regression span, they train the regression head (``fit_model``). Files
    at another rate are resampled to ``sample_rate_hz``. A recording longer than
    ``MAX_RECORDING_S`` (checked from the headers, before any file is read) or silent is a
    one-line ``DataFormatError`` naming the entry.
    """
    entries = read_manifest(manifest)
    ANGLE_STEP.check('angle_step_deg', angle_step_deg)
    recorded = np.unique(np.array([az for _, az in entries]))
    angles = trained_angles(recorded, angle_step_deg)
    if angles.size < 2:
        raise DataFormatError(f'{manifest}: need recordings at two or more trained angles '
                              f'(multiples of {angle_step_deg:g} deg), got {recorded.tolist()}')
    full_circle = bool(recorded.min() < -90.0 or recorded.max() > 90.0)
    between = recorded[~np.isin(recorded, angles)]
    if full_circle and between.size and not np.allclose(np.diff(angles), 360.0 / angles.size):
        raise DataFormatError(f'{manifest}: recordings between the trained angles over the full '
                              f'circle need a recording at every {angle_step_deg:g} deg')
    outside = between[(between < angles.min()) | (between > angles.max())]
    if not full_circle and outside.size:
        raise DataFormatError(f'{manifest}: recordings at {outside.tolist()} deg lie beyond the '
                              f'trained angles {angles.min():g}..{angles.max():g} deg')
    check_recording_lengths(entries, manifest)
    spec = FeatureSpec(sample_rate_hz=sample_rate_hz, interaural_distance_m=interaural_distance_m)
    mso, lso, targets, azimuths, on_grid = [], [], [], [], []
    for n, (file, azimuth) in enumerate(entries, start=1):
        audio, rate = read_stereo_wav(file)
        if float(np.max(np.abs(audio))) < SILENT_PEAK:
            raise DataFormatError(f'{manifest}: entry {n}: {file} is silent (no sample reaches '
                                  'one 16-bit step): a recording at a known azimuth needs sound')
        if rate != sample_rate_hz:
            audio = resample(audio, from_rate_hz=rate, to_rate_hz=sample_rate_hz)
        a, b, energy = clip_features(audio, spec=spec, window_s=window_s, hop_s=hop_s)
        keep = loud_windows(energy)
        count = int(keep.sum())
        mso.append(a[keep])
        lso.append(b[keep])
        target = soft_target(azimuth, angles, full_circle=full_circle)
        targets.append(np.repeat(target[None], count, axis=0))
        azimuths.append(np.full(count, azimuth))
        on_grid.append(np.full(count, azimuth in angles))
        progress(f'recording {n}/{len(entries)}: {file.name} at {azimuth:g} deg'
                 f'{"" if azimuth in angles else " (between trained angles)"}, {count} windows')
    targets_all, grid = np.concatenate(targets), np.concatenate(on_grid)
    return Dataset(s_mso=np.concatenate(mso), s_lso=np.concatenate(lso), targets=targets_all,
                   on_grid=grid, angles_deg=angles,
                   spec=spec, window_s=window_s, full_circle=full_circle,
                   info={'manifest': str(manifest), 'n_files': len(entries),
                         'n_windows': int(len(targets_all)), 'angle_step_deg': angle_step_deg,
                         'n_off_grid_windows': int((~grid).sum())},
                   azimuths_deg=np.concatenate(azimuths))


def _fit_ic_gain(s_ic: npt.NDArray[np.float64], labels: npt.NDArray[np.intp]) -> float:
    """Return the gain of the IC-only posterior maximizing the training log-likelihood."""
    best, best_ll = 1.0, -np.inf
    for gain in np.geomspace(0.1, 300.0, 60):
        post = ic_posterior(s_ic, gain=gain)
        ll = float(np.mean(np.log(post[np.arange(len(labels)), labels] + 1e-12)))
        if ll > best_ll:
            best, best_ll = float(gain), ll
    return best


def fit_model(data: Dataset, *, ic_config: ICConfig | None = None, softmax_gain: float = 1.0,
              epochs: int = 80, seed: int = 2018, device: str = 'cpu',
              mlp_weight_decay: float = 3e-3, regression_span_deg: float = 60.0,
              regression_epochs: int = 40, regression_heads: int = 5,
              metadata: dict | None = None, progress: Progress = quiet) -> SSLModel:
    """
    Fit the IC weights (Eqs. 2-8), the MLP (Eqs. 9-10) and the regression head; return the model.

    Parameters
    ----------
    data : Dataset
        Training windows.
    ic_config : ICConfig, optional
        Pruning thresholds (defaults of ``ICConfig``).
    softmax_gain : float
        Gain inside Eq. (9).
    epochs, seed, device, mlp_weight_decay : optional
        MLP training.
    regression_span_deg, regression_epochs, regression_heads : optional
        The regression head (as ``binaural_ssl.lab.recipe.TrainingRecipe``'s); it is
        trained only when the data hold windows of off-grid sources within the span
        (``regression_data``), else the model has none and the localizer interpolates the
        posterior.
    metadata : dict, optional
        Extra metadata for the model file (recipe ...).
    progress : callable
        Receives progress lines.

    """
    ic_config = ICConfig() if ic_config is None else ic_config
    n_angles = data.angles_deg.size
    grid = data.on_grid & (data.targets.max(axis=1) > 0.999)
    labels = np.argmax(data.targets, axis=1)
    centres = data.spec.filterbank.centres_hz()
    n_slots = int(round(data.window_s * data.spec.sample_rate_hz))
    progress(f'IC: fitting Eqs. (2)-(8) on {int(grid.sum())} windows at {n_angles} angles')
    weights = fit_ic(data.s_mso[grid], data.s_lso[grid], labels[grid], n_angles=n_angles,
                     n_slots=n_slots, centres_hz=centres, config=ic_config)
    s_ic = ic_response(data.s_mso, data.s_lso, weights)
    ic_gain = _fit_ic_gain(s_ic[grid], labels[grid])
    ic_acc = float(np.mean(np.argmax(s_ic[grid].sum(axis=1), axis=1) == labels[grid]))
    progress(f'IC only: training bin accuracy {100 * ic_acc:.1f} % (gain {ic_gain:.3g})')
    inputs = channel_softmax(s_ic, gain=softmax_gain)
    mlp = train_mlp(inputs, data.targets, seed=seed, epochs=epochs, device=device,
                    weight_decay=mlp_weight_decay, progress=progress)
    post = MLPClassifier(mlp).posterior(inputs)
    mlp_acc = float(np.mean(np.argmax(post[grid], axis=1) == labels[grid]))
    progress(f'MLP: training bin accuracy {100 * mlp_acc:.1f} % on the trained angles')
    regression, reg_figures = None, {}
    chosen = regression_data(data, span_deg=regression_span_deg)
    if chosen is None and regression_span_deg > 0.0:
        progress(f'no regression head: too few windows of sources between the trained angles '
                 f'within {regression_span_deg:g} deg of the nose')
    if chosen is not None:
        progress(f'regression head: {int(chosen.sum())} windows within '
                 f'{regression_span_deg:g} deg of the nose')
        features = regression_features(inputs[chosen], post[chosen])
        regression = train_regressor(features, data.azimuths_deg[chosen], seed=seed,
                                     span_deg=regression_span_deg, epochs=regression_epochs,
                                     n_heads=regression_heads, device=device,
                                     progress=progress)
        fitted = Regressor(regression).azimuth_deg(features)
        reg_figures = {'regression_train_mae_deg': float(np.mean(
            np.abs(fitted - data.azimuths_deg[chosen]))),
            'n_regression_windows': int(chosen.sum())}
    meta = dict(metadata or {})
    meta.update(data.info)
    meta['training_figures'] = {'ic_train_accuracy': ic_acc, 'mlp_train_accuracy': mlp_acc,
                                'n_windows': int(len(data.targets)),
                                'n_on_grid_windows': int(grid.sum()), **reg_figures}
    return SSLModel(spec=data.spec, angles_deg=np.asarray(data.angles_deg, dtype=np.float64),
                    full_circle=data.full_circle, window_s=data.window_s, ic_config=ic_config,
                    ic=weights, softmax_gain=float(softmax_gain), ic_gain=ic_gain, mlp=mlp,
                    metadata=meta, regression=regression)


def regression_data(data: Dataset, *, span_deg: float,
                    min_off_grid_fraction: float = 0.2) -> npt.NDArray[np.bool_] | None:
    """
    Return the mask of the windows to train the regression head on, or None for no head.

    The windows whose source lies within ``span_deg`` of the nose; None when ``span_deg`` is
    0, the data carry no azimuths, or fewer than ``min_off_grid_fraction`` of those windows
    come from off-grid sources (on the trained angles alone a regression learns the grid,
    not the azimuth in between: e.g. a lab's recordings at its trained angles).
    """
    if span_deg <= 0.0 or data.azimuths_deg is None:
        return None
    within = np.abs(data.azimuths_deg) <= span_deg
    if not within.any() or np.mean(~data.on_grid[within]) < min_off_grid_fraction:
        return None
    return within


def manifest_evaluation(model: SSLModel, manifest: str | Path, *,
                        config=None) -> dict:
    """
    Return how ``model`` localizes recordings at known azimuths (a held-out manifest).

    Every window that holds sound counts: ``bin_accuracy`` is the share within half the
    model's angle spacing of the recording's azimuth, ``mae_deg`` the mean absolute error,
    ``coverage`` the share of windows that hold sound; also per azimuth.
    """
    from binaural_ssl.angles import angular_difference_deg
    from binaural_ssl.localization.localizer import iter_localize_file

    half_bin = float(np.min(np.diff(np.asarray(model.angles_deg)))) / 2.0
    per_angle: dict[float, list[float]] = {}
    windows = active = 0
    for file, azimuth in read_manifest(manifest):
        for estimate in iter_localize_file(file, model=model, config=config):
            windows += 1
            if estimate.active and math.isfinite(estimate.azimuth_deg):
                active += 1
                per_angle.setdefault(azimuth, []).append(
                    abs(angular_difference_deg(estimate.azimuth_deg, azimuth)))
    errors = np.array([e for values in per_angle.values() for e in values])
    if errors.size == 0:
        raise DataFormatError(f'{manifest}: no window of the recordings holds sound')
    return {'recordings': str(manifest), 'windows': windows,
            'coverage': round(active / max(windows, 1), 4),
            'bin_accuracy': round(float(np.mean(errors < half_bin)), 4),
            'mae_deg': round(float(np.mean(errors)), 3),
            'per_azimuth': {f'{az:g}': {'windows': len(v), 'mae_deg': round(float(np.mean(v)), 3)}
                            for az, v in sorted(per_angle.items())}}
