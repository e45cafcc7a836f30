"""
Training: build spike-count data sets (simulated or recorded) and fit the IC weights and MLP.

Two sources of training data:

- ``binaural_ssl.lab.training.simulated_dataset`` (the lab): the simulator renders bursts and
  TTS speech at the trained and off-grid angles in the conditions of a ``TrainingRecipe``.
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
from dataclasses import asdict, dataclass, field
import math
from pathlib import Path

from binaural_ssl.audio import read_stereo_wav, resample, SAMPLE_RATE
from binaural_ssl.errors import DataFormatError, ParameterError
from binaural_ssl.localization.features import clip_features, FeatureSpec
from binaural_ssl.localization.ic import (
    channel_softmax, fit_ic, ic_posterior, ic_response, ICConfig)
from binaural_ssl.localization.mlp import (
    MLPClassifier, regression_features, Regressor, train_mlp, train_regressor)
from binaural_ssl.localization.model import SSLModel
from binaural_ssl.manifests import read_rows
from binaural_ssl.ranges import check_ranges, Range
import numpy as np
import numpy.typing as npt

Progress = Callable[[str], None]


def quiet(_: str) -> None:
    """Discard a progress line (the default ``Progress``)."""


def default_conditions() -> tuple[dict, ...]:
    """Return the training conditions of the default recipe (room, ego noise, levels)."""
    return (
        {'name': 'anechoic', 'rt60_s': None, 'ego_noise_db_spl': None, 'speech_db_spl': 60.0},
        {'name': 'room025', 'rt60_s': 0.25, 'ego_noise_db_spl': None, 'speech_db_spl': 60.0},
        {'name': 'room04', 'rt60_s': 0.4, 'ego_noise_db_spl': None, 'speech_db_spl': 60.0},
        {'name': 'fan_room04', 'rt60_s': 0.4, 'ego_noise_db_spl': 60.0, 'speech_db_spl': 80.0},
        {'name': 'fan_room05', 'rt60_s': 0.5, 'ego_noise_db_spl': 60.0, 'speech_db_spl': 72.0},
        {'name': 'fan_room03_snr6', 'rt60_s': 0.3, 'ego_noise_db_spl': 60.0,
         'speech_db_spl': 66.0},
    )


# TrainingRecipe's bounds (``binaural_ssl.ranges``); the angle step must also divide 180 deg
# and a regression span be 0 (none) or at least 10 deg.
RECIPE_RANGES = {
    'sample_rate_hz': SAMPLE_RATE,
    'angle_step_deg': Range(1.0, 90.0, 'deg', 'spacing of the trained angles'),
    'bursts_per_angle': Range(0, 1000, '', 'noise bursts rendered per angle'),
    'utterances_per_angle': Range(0, 1000, '', 'utterances rendered per angle'),
    'off_grid_per_condition': Range(0, 1000, '', 'off-grid renderings per condition'),
    'off_grid_frontal_per_condition': Range(0, 1000, '', 'frontal off-grid renderings'),
    'epochs': Range(1, 10000, '', 'MLP training epochs'),
    'mlp_weight_decay': Range(0.0, 0.1, '', 'MLP weight decay'),
    'regression_span_deg': Range(0.0, 90.0, 'deg', 'span of the regression heads'),
    'regression_heads': Range(1, 20, '', 'regression heads'),
    'regression_epochs': Range(1, 10000, '', 'regression training epochs'),
    'room_poses_per_angle': Range(1, 20, '', 'room head poses per angle'),
    'room_yaw_range_deg': Range(0.0, 180.0, 'deg', 'head yaw range of the room poses'),
    'room_default_pose_fraction': Range(0.0, 1.0, '', 'renders at the default pose'),
    'room_size_jitter': Range(0.0, 0.5, '', 'relative room size jitter'),
    'room_position_jitter_m': Range(0.0, 3.0, 'm', 'head position jitter'),
    'fan_level_jitter_db': Range(0.0, 12.0, 'dB', 'fan level jitter'),
    'wall_talker_fraction': Range(0.0, 1.0, '', 'posed renders with the talker near a wall'),
    'room_variety_passes': Range(0, 10, '', 'extra posed passes in drawn rooms'),
}
TRAINING_MAX_ASPECT = 1.6
"""A drawn training room is at most this many times longer than wide (the unseen-room
benchmark holds out the longer rooms)."""
VARIETY_BOUNDS = {'room_size_range_m': (3.0, 12.0), 'room_rt60_range_s': (0.2, 0.9),
                  'distance_range_m': (0.5, 3.0)}
"""Where the drawn ranges of a ``TrainingRecipe`` may lie."""
LAB_VARIETY = {'room_size_range_m': (3.5, 10.0), 'room_rt60_range_s': (0.2, 0.9),
               'distance_range_m': (0.5, 3.0), 'fan_level_jitter_db': 6.0,
               'room_position_jitter_m': 3.0, 'room_yaw_range_deg': 180.0,
               'wall_talker_fraction': 0.0, 'room_variety_passes': 0, 'mlp_weight_decay': 3e-3}
"""The recipe fields of ``binaural-ssl train --lab-variety``: the rooms a lab meets, spread over
the posed renders instead of added to them (measured, not shipped)."""
ONE_BOX = {'room_size_range_m': (), 'room_rt60_range_s': (), 'distance_range_m': (),
           'fan_level_jitter_db': 0.0, 'wall_talker_fraction': 0.0, 'room_variety_passes': 0,
           'mlp_weight_decay': 3e-3}
"""The recipe fields of ``binaural-ssl train --one-box``: the recipe before the variety pass
(one room box; ``kemar_16k_full`` and the earlier ``kemar_16k``)."""


@dataclass(frozen=True)
class TrainingRecipe:
    """
    How the default simulated training set is built (stored in the model metadata).

    Attributes
    ----------
    sample_rate_hz : int
        Rate of the model.
    head : str
        Simulator head name or path (``'kemar'``).
    full_circle : bool
        Train angles over 360 deg (else the paper's frontal -90..90 deg).
    angle_step_deg : float
        Spacing of the trained angles (15 deg in the paper).
    window_s, hop_s : float
        Analysis windows cut from each rendered clip.
    bursts_per_angle : int
        White-noise bursts per angle and condition (Fig. 6).
    burst_s : float
        Length of a burst.
    utterances_per_angle : int
        Speech utterances per angle and condition.
    off_grid_per_condition : int
        Extra sources at random off-grid azimuths per condition (soft targets).
    off_grid_frontal_per_condition : int
        Further off-grid sources per condition within the regression head's span of the
        nose (``regression_span_deg``, or 60 deg without a head): the head's continuous
        targets, and soft targets for the MLP where the paper reports its finest resolution.
    conditions : tuple of dict
        Each with ``name, rt60_s, ego_noise_db_spl, speech_db_spl``.
    room_poses_per_angle : int
        In a room, the sources of one trained angle are split into this many renders, each
        with its own head pose (1..20).
    room_yaw_range_deg : float
        In a room, each render turns the head (and the source with it, so the head-relative
        azimuth stays the target) to a random yaw uniform in +-this (0..180 deg; 0 = the
        head always faces the room's x axis): the model must not learn one orientation's
        reflection pattern.
    room_position_jitter_m : float
        In a room, each render moves the head centre by up to +-this along x and y from the
        room's default position (0..3 m), clipped so the source stays 0.2 m from the walls.
    room_default_pose_fraction : float
        Probability (0..1) that a posed room render keeps the default pose instead (yaw 0,
        the room's default head position).
    room_size_jitter : float
        In a room, each posed render also scales the room's length and width by a factor
        uniform in 1 +- this (0..0.5; 0 = the default box only; never narrower than twice the
        source distance plus 1 m), so that the model hears other rooms than one box.
    room_keep_default_pose : bool
        With random poses, render each room condition twice: once entirely at the default
        pose (the data of a recipe without poses), once with the random poses.
    room_size_range_m : tuple of float
        ``(lo, hi)``: each posed render (of the variety passes, if any) draws the room's
        length and width uniform in this range (3..12 m), rejecting boxes longer than
        ``TRAINING_MAX_ASPECT`` times their width, and the height in 2.6..3.4 m; () = the
        condition's box (``room_size_jitter``).
    room_rt60_range_s : tuple of float
        ``(lo, hi)``: each posed render draws its RT60 uniform in this range (0.2..0.9 s)
        instead of the condition's; () = the condition's.
    distance_range_m : tuple of float
        ``(lo, hi)``: each posed render draws the talker distance uniform in this range
        (0.5..3 m; capped so the talker fits in the drawn room); () = 1.6 m.
    fan_level_jitter_db : float
        Each render of a condition with ego noise moves the fan level by up to +-this
        (0..12 dB) while the speech level stays: the SNR varies with it.
    wall_talker_fraction : float
        Probability (0..1) that a posed render moves the head so that the talker stands
        0.3-1 m from the wall it faces (a strong early reflection close behind the direct
        sound, as at the side of a narrow room).
    room_variety_passes : int
        0..10: keep the renders of the recipe without ``room_size_range_m``,
        ``room_rt60_range_s``, ``distance_range_m``, ``fan_level_jitter_db`` and
        ``wall_talker_fraction``, and render every room condition this many times more, posed
        in drawn rooms with those settings (any head yaw, the head anywhere the talker fits,
        pass ``n`` from seed ``seed + 10 n``): more data, not the same data spread over more
        rooms. 0 = the settings apply to the posed renders themselves.
    epochs : int
        MLP training epochs.
    mlp_weight_decay : float
        Adam weight decay of the MLP (0..0.1). On one room box 3e-3 instead of 1e-4 lifted
        held-out iCub-like bin accuracy by about 2 points: the rendered windows of one source
        are correlated and a weakly regularized MLP learned them by heart. With the variety
        pass (more and more varied windows) 1e-3 fits better.
    regression_span_deg : float
        Train the sub-bin regression head on the windows with ``|azimuth|`` up to this
        (10..90 deg; 0 = no head). It spans more than the localizer's
        ``regression_within_deg`` (45 deg) so that the head is not biased at the edges.
    regression_epochs : int
        Training epochs of the regression head.
    regression_heads : int
        Regression heads trained from consecutive seeds and averaged (1..20; stored as one
        wider head). Five instead of one, with ``LocalizerConfig.regression_min_confidence``
        0.6, lowered the iCub-like off-grid error within 40 deg from 2.55 to 2.2 deg on the
        benchmark's full set and from 2.33 to 2.26 deg on a second rendering (seed 7):
        single heads from different seeds scatter by about 0.1 deg there.
    seed : int
        Seed of every random choice (rendering, initialization, batch order).

    """

    sample_rate_hz: int = 16000
    head: str = 'kemar'
    full_circle: bool = False
    angle_step_deg: float = 15.0
    window_s: float = 0.5
    hop_s: float = 0.25
    bursts_per_angle: int = 2
    burst_s: float = 1.0
    utterances_per_angle: int = 18
    off_grid_per_condition: int = 120
    off_grid_frontal_per_condition: int = 120
    conditions: tuple = field(default_factory=default_conditions)
    room_poses_per_angle: int = 4
    room_yaw_range_deg: float = 90.0
    room_position_jitter_m: float = 0.5
    room_default_pose_fraction: float = 0.0
    room_size_jitter: float = 0.0
    room_keep_default_pose: bool = True
    room_size_range_m: tuple = (3.5, 10.0)
    room_rt60_range_s: tuple = (0.2, 0.9)
    distance_range_m: tuple = (0.5, 3.0)
    fan_level_jitter_db: float = 6.0
    wall_talker_fraction: float = 0.5
    room_variety_passes: int = 1
    epochs: int = 80
    mlp_weight_decay: float = 1e-3
    regression_span_deg: float = 60.0
    regression_epochs: int = 40
    regression_heads: int = 5
    seed: int = 2018

    def __post_init__(self) -> None:
        """Validate the values."""
        check_ranges(self, RECIPE_RANGES)
        if 180.0 % self.angle_step_deg:
            raise ParameterError('angle_step_deg must divide 180 and be between 1 and 90 deg, '
                                 f'got {self.angle_step_deg}')
        if self.bursts_per_angle + self.utterances_per_angle == 0:
            raise ParameterError('need at least one burst or utterance per angle')
        if not (self.regression_span_deg == 0.0 or self.regression_span_deg >= 10.0):
            raise ParameterError(f'regression_span_deg must be 0 or between 10 and 90 deg, '
                                 f'got {self.regression_span_deg}')
        if not self.conditions:
            raise ParameterError('need at least one training condition')
        for name, (low, high) in VARIETY_BOUNDS.items():
            value = getattr(self, name)
            if value in ((), None):
                object.__setattr__(self, name, ())
                continue
            try:
                pair = tuple(float(v) for v in value)
            except (TypeError, ValueError):
                pair = ()
            if len(pair) != 2 or not low <= pair[0] <= pair[1] <= high:
                raise ParameterError(f'{name} must be () or (lo, hi) with {low} <= lo <= hi '
                                     f'<= {high}, got {value!r}')
            object.__setattr__(self, name, pair)

    @property
    def randomizes_room_pose(self) -> bool:
        """Return whether room renders draw a head yaw and position."""
        return (self.room_default_pose_fraction < 1.0
                and (self.room_yaw_range_deg > 0.0 or self.room_position_jitter_m > 0.0
                     or self.room_size_jitter > 0.0 or bool(self.room_size_range_m)
                     or bool(self.room_rt60_range_s) or bool(self.distance_range_m)
                     or self.wall_talker_fraction > 0.0))

    def angles_deg(self) -> npt.NDArray[np.float64]:
        """Return the trained azimuths (deg), ascending."""
        step = self.angle_step_deg
        if self.full_circle:
            return np.arange(-180.0, 180.0 - step / 2, step)
        return np.arange(-90.0, 90.0 + step / 2, step)

    def to_dict(self) -> dict:
        """Return a JSON-ready description."""
        data = asdict(self)
        data['conditions'] = [dict(c) for c in self.conditions]
        return data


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
    at another rate are resampled to ``sample_rate_hz``.
    """
    entries = read_manifest(manifest)
    RECIPE_RANGES['angle_step_deg'].check('angle_step_deg', angle_step_deg)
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
    spec = FeatureSpec(sample_rate_hz=sample_rate_hz, interaural_distance_m=interaural_distance_m)
    mso, lso, targets, azimuths, on_grid = [], [], [], [], []
    for n, (file, azimuth) in enumerate(entries, start=1):
        audio, rate = read_stereo_wav(file)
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
        The regression head (see ``TrainingRecipe``); it is trained only when the data hold
        windows of off-grid sources within the span (``regression_data``), else the model
        has none and the localizer interpolates the posterior.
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
