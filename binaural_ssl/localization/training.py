"""
Training: build spike-count data sets (simulated or recorded) and fit the IC weights and MLP.

Two sources of training data:

- ``simulated_dataset``: the simulator (``binaural_ssl.sim``) renders white-noise bursts (as
  Fig. 6) and TTS speech at the trained angles and at random off-grid angles, in several
  conditions (free field, rooms, fan ego noise). Voices and sentences come from the
  simulator's training split (``tts.TRAIN_VOICES`` and ``tts.sentence_split``); the held-out
  voices and sentences are left for evaluation, and the model metadata lists what was used.
- ``manifest_dataset``: a folder of a lab's own stereo recordings plus a manifest (CSV with
  columns ``file, azimuth_deg``, or a JSON list of such objects): how a lab calibrates the
  package to its robot head, as the paper trained on iCub recordings.

``fit_model`` then fits Eqs. (2)-(8) on the windows at the trained angles and the MLP on all
windows (off-grid windows with targets split between the two neighbouring angles, which makes
the posterior interpolation of the localizer meaningful between bins), and, where the data
hold off-grid sources, the regression head on the continuous azimuth of the windows within
``regression_span_deg`` of the nose (sub-bin resolution; the paper's future work).
"""

from collections.abc import Callable
import csv
from dataclasses import asdict, dataclass, field
import json
import math
from pathlib import Path
import time

from binaural_ssl.audio import read_stereo_wav, resample
from binaural_ssl.errors import DataFormatError, ParameterError
from binaural_ssl.localization.features import clip_features, FeatureSpec
from binaural_ssl.localization.ic import (
    channel_softmax, fit_ic, ic_posterior, ic_response, ICConfig)
from binaural_ssl.localization.mlp import (
    MLPClassifier, regression_features, Regressor, train_mlp, train_regressor)
from binaural_ssl.localization.model import SSLModel
import numpy as np
import numpy.typing as npt

Progress = Callable[[str], None]


def _quiet(_: str) -> None:
    pass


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
    epochs : int
        MLP training epochs.
    mlp_weight_decay : float
        Adam weight decay of the MLP (0..0.1). 3e-3 instead of 1e-4 lifted held-out iCub-like
        bin accuracy by about 2 points: the rendered windows of one source are correlated and
        a weakly regularized MLP learned them by heart.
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
    epochs: int = 80
    mlp_weight_decay: float = 3e-3
    regression_span_deg: float = 60.0
    regression_epochs: int = 40
    regression_heads: int = 5
    seed: int = 2018

    def __post_init__(self) -> None:
        """Validate the values."""
        if not 8000 <= self.sample_rate_hz <= 192000:
            raise ParameterError(
                f'sample_rate_hz must be between 8000 and 192000 Hz, got {self.sample_rate_hz}')
        if not 1.0 <= self.angle_step_deg <= 90.0 or 180.0 % self.angle_step_deg:
            raise ParameterError('angle_step_deg must divide 180 and be between 1 and 90 deg, '
                                 f'got {self.angle_step_deg}')
        for name in ('bursts_per_angle', 'utterances_per_angle', 'off_grid_per_condition',
                     'off_grid_frontal_per_condition'):
            if not 0 <= getattr(self, name) <= 1000:
                raise ParameterError(f'{name} must be between 0 and 1000, got '
                                     f'{getattr(self, name)}')
        if self.bursts_per_angle + self.utterances_per_angle == 0:
            raise ParameterError('need at least one burst or utterance per angle')
        if not 1 <= self.epochs <= 10000:
            raise ParameterError(f'epochs must be between 1 and 10000, got {self.epochs}')
        if not 0.0 <= self.mlp_weight_decay <= 0.1:
            raise ParameterError(f'mlp_weight_decay must be between 0 and 0.1, got '
                                 f'{self.mlp_weight_decay}')
        if not (self.regression_span_deg == 0.0 or 10.0 <= self.regression_span_deg <= 90.0):
            raise ParameterError(f'regression_span_deg must be 0 or between 10 and 90 deg, '
                                 f'got {self.regression_span_deg}')
        if not 1 <= self.regression_heads <= 20:
            raise ParameterError(f'regression_heads must be between 1 and 20, got '
                                 f'{self.regression_heads}')
        if not 1 <= self.regression_epochs <= 10000:
            raise ParameterError(f'regression_epochs must be between 1 and 10000, got '
                                 f'{self.regression_epochs}')
        if not self.conditions:
            raise ParameterError('need at least one training condition')
        if not 1 <= self.room_poses_per_angle <= 20:
            raise ParameterError(f'room_poses_per_angle must be between 1 and 20, got '
                                 f'{self.room_poses_per_angle}')
        if not 0.0 <= self.room_yaw_range_deg <= 180.0:
            raise ParameterError(f'room_yaw_range_deg must be between 0 and 180 deg, got '
                                 f'{self.room_yaw_range_deg}')
        if not 0.0 <= self.room_default_pose_fraction <= 1.0:
            raise ParameterError(f'room_default_pose_fraction must be between 0 and 1, got '
                                 f'{self.room_default_pose_fraction}')
        if not 0.0 <= self.room_size_jitter <= 0.5:
            raise ParameterError(f'room_size_jitter must be between 0 and 0.5, got '
                                 f'{self.room_size_jitter}')
        if not 0.0 <= self.room_position_jitter_m <= 3.0:
            raise ParameterError(f'room_position_jitter_m must be between 0 and 3 m, got '
                                 f'{self.room_position_jitter_m}')

    @property
    def randomizes_room_pose(self) -> bool:
        """Return whether room renders draw a head yaw and position."""
        return (self.room_default_pose_fraction < 1.0
                and (self.room_yaw_range_deg > 0.0 or self.room_position_jitter_m > 0.0
                     or self.room_size_jitter > 0.0))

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


def _loud_windows(energy: npt.NDArray[np.float64], *, keep_db: float = 10.0
                  ) -> npt.NDArray[np.bool_]:
    total = energy.sum(axis=1)
    return total >= total.max() * 10.0 ** (-keep_db / 10.0)


def _speech_material(recipe: TrainingRecipe, progress: Progress, n_needed: int
                     ) -> tuple[list[tuple[str, str, np.ndarray, int]], dict]:
    """Return up to ``n_needed`` training utterances (text, voice, mono, rate) and their info."""
    if n_needed == 0:
        return [], {'train_voices': [], 'train_sentences': []}
    from binaural_ssl.domain import load_domain
    from binaural_ssl.sim import tts

    train_voices, eval_voices = list(tts.TRAIN_VOICES), list(tts.EVAL_VOICES)
    train_sentences, _ = tts.sentence_split(load_domain())
    rng = np.random.default_rng(recipe.seed + 1)
    order = rng.permutation(len(train_sentences))
    # Sentence i of the shuffled list, voice i (mod voices); on later passes over the
    # sentences the voices shift, so every (sentence, voice) pair is new.
    n_sent, n_voice = len(train_sentences), len(train_voices)
    pairs_text = [train_sentences[order[i % n_sent]] for i in range(n_needed)]
    pairs_voice = [train_voices[(i + i // n_sent) % n_voice] for i in range(n_needed)]
    material = []
    for text, voice in zip(pairs_text, pairs_voice):
        for item in tts.corpus_audio([text], [voice], skip_missing=True):
            material.append(item)
    progress(f'speech material: {len(material)} utterances, voices {train_voices}')
    info = {'train_voices': train_voices, 'eval_voices': eval_voices,
            'train_sentences': sorted({m[0] for m in material})}
    return material, info


def _room_pose(room, recipe: TrainingRecipe, *, distance_m: float,
               rng: np.random.Generator):
    """
    Return ``(room with a random head position, head yaw deg)`` for one room render.

    With probability ``room_default_pose_fraction`` the room and yaw 0 are returned as they
    are (the default pose).
    """
    from dataclasses import replace

    fraction = recipe.room_default_pose_fraction
    if fraction > 0.0 and rng.random() < fraction:
        return room, 0.0
    yaw = float(rng.uniform(-recipe.room_yaw_range_deg, recipe.room_yaw_range_deg))
    if recipe.room_size_jitter > 0.0:
        scale = rng.uniform(1.0 - recipe.room_size_jitter, 1.0 + recipe.room_size_jitter, 2)
        x, y, z = room.size_m
        # Wide enough for a source in any direction; the default head position follows the
        # new box (RoomConfig.head_m).
        smallest = 2.0 * (distance_m + 0.5)
        room = replace(room, size_m=(max(smallest, float(x * scale[0])),
                                     max(smallest, float(y * scale[1])), z),
                       head_position_m=None)
    jitter = recipe.room_position_jitter_m
    if jitter <= 0.0:
        return room, yaw
    centre = np.asarray(room.head_m, dtype=np.float64)
    size = np.asarray(room.size_m, dtype=np.float64)
    margin = distance_m + 0.2                 # the source may lie in any direction
    position = centre.copy()
    for axis in (0, 1):
        lo = max(centre[axis] - jitter, margin)
        hi = min(centre[axis] + jitter, size[axis] - margin)
        position[axis] = float(rng.uniform(lo, hi)) if hi > lo else centre[axis]
    return replace(room, head_position_m=tuple(float(v) for v in position)), yaw


def _render_posed(mono: npt.NDArray[np.float32], *, azimuth_deg: float, head, room,
                  head_yaw_deg: float, sample_rate_hz: int, speech_db_spl: float,
                  ego_noise_db_spl: float | None, distance_m: float,
                  rng: np.random.Generator) -> npt.NDArray[np.float32]:
    """
    Render as ``sim.render.render_source`` does, with the head turned in the room.

    The source stays at head-relative ``azimuth_deg``; ``head_yaw_deg`` turns head and
    source together, so only the room's reflections change direction. Returns (frames, 2).
    """
    import scipy.signal

    from binaural_ssl.sim.levels import scale_to_db_spl
    from binaural_ssl.sim.noise import fan_noise
    from binaural_ssl.sim.room import binaural_room_ir

    signal = scale_to_db_spl(np.asarray(mono, np.float64), speech_db_spl,
                             sample_rate_hz=sample_rate_hz).astype(np.float64)
    ir = binaural_room_ir(head, azimuth_deg=azimuth_deg, distance_m=distance_m, room=room,
                          sample_rate_hz=sample_rate_hz, rng=rng, head_yaw_deg=head_yaw_deg)
    out = scipy.signal.fftconvolve(signal[:, None], ir.astype(np.float64), axes=0)
    if ego_noise_db_spl is not None:
        out += fan_noise(out.shape[0], sample_rate_hz=sample_rate_hz,
                         level_db_spl=ego_noise_db_spl, rng=rng)
    return out.astype(np.float32)


def simulated_dataset(recipe: TrainingRecipe, *, progress: Progress = _quiet) -> Dataset:
    """
    Render the training set of ``recipe`` with the simulator and extract spike counts.

    Each condition renders, at every trained angle, ``bursts_per_angle`` white-noise bursts
    and ``utterances_per_angle`` utterances, plus ``off_grid_per_condition`` sources at random
    azimuths and ``off_grid_frontal_per_condition`` at random azimuths near the nose. A room
    condition is rendered at the room's default pose (head yaw 0, default head position) and,
    with random poses (``room_yaw_range_deg``, ``room_position_jitter_m``), again (with
    ``room_keep_default_pose``; else only posed) with each trained angle's sources split into
    ``room_poses_per_angle`` renders where every render (also each off-grid source) gets its
    own random head yaw and position (``_room_pose``, from a generator of its own seeded
    ``seed + 2``): head and source turn together, so the head-relative azimuth stays the
    target and only the reflections change direction. Windows more than 10 dB below the
    loudest window of their clip (pauses) are left out.
    """
    from binaural_ssl.sim.head import load_head
    from binaural_ssl.sim.render import render_source, white_noise_burst

    head = load_head(recipe.head)
    rate = recipe.sample_rate_hz
    spec = FeatureSpec(sample_rate_hz=rate,
                       max_itd_s=float(head.max_itd_s()),
                       interaural_distance_m=float(head.interaural_distance_m))
    angles = recipe.angles_deg()
    rng = np.random.default_rng(recipe.seed)
    pose_rng = np.random.default_rng(recipe.seed + 2)
    distance_m = 1.6
    n_per_cond = (angles.size * recipe.utterances_per_angle + recipe.off_grid_per_condition
                  + recipe.off_grid_frontal_per_condition)
    frontal_deg = recipe.regression_span_deg or 60.0
    speech, info = _speech_material(recipe, progress, n_per_cond if
                                    recipe.utterances_per_angle else 0)
    mso, lso, targets, on_grid, azimuths = [], [], [], [], []
    started = time.monotonic()
    n_speech = 0

    def next_speech() -> tuple[npt.NDArray, int]:
        nonlocal n_speech
        _, _, mono, src_rate = speech[n_speech % len(speech)]
        n_speech += 1
        return resample(np.asarray(mono, np.float32)[:, None], from_rate_hz=int(src_rate),
                        to_rate_hz=rate)[:, 0], rate

    gap = np.zeros(int(0.3 * rate), np.float32)
    for c_index, cond in enumerate(recipe.conditions):
        room = None
        if cond.get('rt60_s'):
            from binaural_ssl.sim.room import RoomConfig

            room = RoomConfig(rt60_s=float(cond['rt60_s']))
        # Per trained angle one render (one room IR for all its sources; in a room with
        # random poses one per pose), then the off-grid sources one by one. Sources are set
        # to the same RMS and separated by short gaps. A room with random poses and
        # ``room_keep_default_pose`` is rendered twice: at the default pose, then posed.
        n_utts_angle = recipe.utterances_per_angle if speech else 0
        passes = [False]
        if room is not None and recipe.randomizes_room_pose:
            passes = [False, True] if recipe.room_keep_default_pose else [True]
        jobs = []
        lo, hi = (-180.0, 180.0) if recipe.full_circle else (-90.0, 90.0)
        for posed in passes:
            n_parts = recipe.room_poses_per_angle if posed else 1
            for az in angles:
                # Split bursts and utterances as evenly as possible over the poses (in order).
                kinds = ['b'] * recipe.bursts_per_angle + ['u'] * n_utts_angle
                n_split = max(1, min(n_parts, len(kinds)))
                for part in np.array_split(np.array(kinds, dtype=object), n_split):
                    jobs.append((float(az), True, int(np.sum(part == 'b')),
                                 int(np.sum(part == 'u')), posed))
            spans = ([(lo, hi)] * recipe.off_grid_per_condition
                     + [(-frontal_deg, frontal_deg)] * recipe.off_grid_frontal_per_condition)
            for span_lo, span_hi in spans:
                is_speech = bool(speech) and rng.random() < 0.6
                jobs.append((float(rng.uniform(span_lo, span_hi)), False, 0 if is_speech else 1,
                             1 if is_speech else 0, posed))
        for j_index, (azimuth, grid, n_bursts, n_utts, posed) in enumerate(jobs):
            pieces = [white_noise_burst(recipe.burst_s, sample_rate_hz=rate, rng=rng)
                      for _ in range(n_bursts)]
            pieces += [next_speech()[0] for _ in range(n_utts)]
            pieces = [p / max(float(np.sqrt(np.mean(p ** 2))), 1e-9) for p in pieces]
            mono = np.concatenate([x for p in pieces for x in (p, gap)]).astype(np.float32)
            level = float(cond.get('speech_db_spl', 60.0)) + float(rng.uniform(-3.0, 3.0))
            if posed:
                posed_room, yaw = _room_pose(room, recipe, distance_m=distance_m, rng=pose_rng)
                audio = _render_posed(mono, azimuth_deg=azimuth, head=head, room=posed_room,
                                      head_yaw_deg=yaw, sample_rate_hz=rate,
                                      speech_db_spl=level,
                                      ego_noise_db_spl=cond.get('ego_noise_db_spl'),
                                      distance_m=distance_m, rng=rng)
            else:
                audio = render_source(mono, source_rate_hz=rate, azimuth_deg=azimuth,
                                      sample_rate_hz=rate, head=head, room=room,
                                      distance_m=distance_m, speech_db_spl=level,
                                      ego_noise_db_spl=cond.get('ego_noise_db_spl'), rng=rng)
            a, b, energy = clip_features(audio, spec=spec, window_s=recipe.window_s,
                                         hop_s=recipe.hop_s)
            keep = _loud_windows(energy)
            mso.append(a[keep])
            lso.append(b[keep])
            target = soft_target(azimuth, angles, full_circle=recipe.full_circle)
            targets.append(np.repeat(target[None], int(keep.sum()), axis=0))
            on_grid.append(np.full(int(keep.sum()), grid))
            azimuths.append(np.full(int(keep.sum()), azimuth))
            if j_index % 20 == 19 or j_index == len(jobs) - 1:
                n_windows = sum(len(m) for m in mso)
                progress(f'condition {c_index + 1}/{len(recipe.conditions)} '
                         f'{cond.get("name", "")}: rendered {j_index + 1}/{len(jobs)} '
                         f'sources, {n_windows} windows, {time.monotonic() - started:.0f} s')
    info.update({'n_windows': int(sum(len(m) for m in mso)), 'head': recipe.head})
    return Dataset(s_mso=np.concatenate(mso), s_lso=np.concatenate(lso),
                   targets=np.concatenate(targets), on_grid=np.concatenate(on_grid),
                   angles_deg=angles, spec=spec, window_s=recipe.window_s,
                   full_circle=recipe.full_circle, info=info,
                   azimuths_deg=np.concatenate(azimuths))


def read_manifest(path: str | Path) -> list[tuple[Path, float]]:
    """
    Read a recordings manifest: CSV (header with ``file`` and ``azimuth_deg``) or JSON.

    The JSON form is a list of ``{"file": ..., "azimuth_deg": ...}`` objects. File paths are
    relative to the manifest's folder. Raises ``DataFormatError`` with one line.
    """
    path = Path(path)
    if not path.is_file():
        raise DataFormatError(f'{path}: no such manifest')
    try:
        if path.suffix.lower() == '.json':
            rows = json.loads(path.read_text(encoding='utf-8'))
            if not isinstance(rows, list):
                raise DataFormatError(f'{path}: the JSON manifest must be a list of objects')
        else:
            with path.open(newline='', encoding='utf-8') as handle:
                rows = list(csv.DictReader(handle))
    except (UnicodeDecodeError, json.JSONDecodeError, csv.Error) as exc:
        raise DataFormatError(f'{path}: unreadable manifest ({exc})') from None
    out = []
    for n, row in enumerate(rows, start=1):
        if not isinstance(row, dict) or 'file' not in row or 'azimuth_deg' not in row:
            raise DataFormatError(f'{path}: entry {n} needs "file" and "azimuth_deg"')
        try:
            azimuth = float(row['azimuth_deg'])
        except (TypeError, ValueError):
            raise DataFormatError(
                f'{path}: entry {n}: azimuth_deg {row["azimuth_deg"]!r} is not a number'
            ) from None
        if not math.isfinite(azimuth) or not -180.0 <= azimuth <= 180.0:
            raise DataFormatError(f'{path}: entry {n}: azimuth_deg must be in -180..180, '
                                  f'got {azimuth}')
        file = path.parent / str(row['file'])
        if not file.is_file():
            raise DataFormatError(f'{path}: entry {n}: {file} does not exist')
        out.append((file, azimuth))
    if not out:
        raise DataFormatError(f'{path}: the manifest lists no recordings')
    return out


def manifest_dataset(manifest: str | Path, *, sample_rate_hz: int = 16000,
                     interaural_distance_m: float = 0.18, window_s: float = 0.5,
                     hop_s: float = 0.25, progress: Progress = _quiet) -> Dataset:
    """
    Build a data set from recordings at known azimuths.

    The manifest's distinct azimuths are the trained angles; files at another rate are
    resampled to ``sample_rate_hz``.
    """
    entries = read_manifest(manifest)
    angles = np.unique(np.array([az for _, az in entries]))
    if angles.size < 2:
        raise DataFormatError(f'{manifest}: need recordings at two or more azimuths, '
                              f'got {angles.tolist()}')
    full_circle = bool(angles.min() < -90.0 or angles.max() > 90.0)
    spec = FeatureSpec(sample_rate_hz=sample_rate_hz, interaural_distance_m=interaural_distance_m)
    mso, lso, targets, azimuths = [], [], [], []
    for n, (file, azimuth) in enumerate(entries, start=1):
        audio, rate = read_stereo_wav(file)
        if rate != sample_rate_hz:
            audio = resample(audio, from_rate_hz=rate, to_rate_hz=sample_rate_hz)
        a, b, energy = clip_features(audio, spec=spec, window_s=window_s, hop_s=hop_s)
        keep = _loud_windows(energy)
        mso.append(a[keep])
        lso.append(b[keep])
        k = int(np.argmin(np.abs(angles - azimuth)))
        target = np.zeros(angles.size)
        target[k] = 1.0
        targets.append(np.repeat(target[None], int(keep.sum()), axis=0))
        azimuths.append(np.full(int(keep.sum()), azimuth))
        progress(f'recording {n}/{len(entries)}: {file.name} at {azimuth:g} deg, '
                 f'{int(keep.sum())} windows')
    targets_all = np.concatenate(targets)
    return Dataset(s_mso=np.concatenate(mso), s_lso=np.concatenate(lso), targets=targets_all,
                   on_grid=np.ones(len(targets_all), dtype=bool), angles_deg=angles,
                   spec=spec, window_s=window_s, full_circle=full_circle,
                   info={'manifest': str(manifest), 'n_files': len(entries),
                         'n_windows': int(len(targets_all))},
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
              metadata: dict | None = None, progress: Progress = _quiet) -> SSLModel:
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


def evaluation_conditions() -> tuple[dict, ...]:
    """Return the issue's three evaluation conditions (Soundman-like, iCub-like, hard)."""
    return (
        {'name': 'soundman', 'rt60_s': 0.25, 'ego_noise_db_spl': None, 'speech_db_spl': 60.0},
        {'name': 'icub', 'rt60_s': 0.4, 'ego_noise_db_spl': 60.0, 'speech_db_spl': 80.0},
        {'name': 'hard', 'rt60_s': 0.5, 'ego_noise_db_spl': 60.0, 'speech_db_spl': 65.0},
    )


def quick_evaluation(model: SSLModel, *, conditions: tuple = (), utterances_per_angle: int = 2,
                     angles_deg: npt.ArrayLike | None = None, seed: int = 7,
                     config=None, lead_s: float = 1.0,
                     speech_window_db: float = 10.0, progress: Progress = _quiet) -> dict:
    """
    Measure a model on held-out speech (evaluation voices and sentences) rendered by the sim.

    For each condition (default: ``evaluation_conditions``) and angle (default: the model's)
    it renders ``utterances_per_angle`` utterances after ``lead_s`` of silence (so the stream
    starts with room and fan noise, as a live one does), streams them through a ``Localizer``
    in 1024-frame chunks and scores the windows whose dry-source energy is within
    ``speech_window_db`` of the utterance's loudest window: bin accuracy (the estimate lies
    within half a bin spacing of the truth, i.e. in the truth's 15-degree bin; inactive
    windows count as misses), mean absolute
    error over the windows with an estimate, the CPU real-time factor and, for talkers behind
    the head (full-circle models), the fraction of windows placed nearer the front mirror
    image than the truth (``rear_fb_confusion``) and the fraction flagged ambiguous.
    """
    from binaural_ssl.angles import angular_difference_deg, mirror_front_back_deg
    from binaural_ssl.domain import load_domain
    from binaural_ssl.localization.localizer import Localizer, LocalizerConfig
    from binaural_ssl.sim import tts
    from binaural_ssl.sim.render import render_source

    import torch

    torch.set_num_threads(1)   # the real-time factor is measured on one core
    conditions = conditions or evaluation_conditions()
    angles = model.angles_deg if angles_deg is None else np.asarray(angles_deg, dtype=float)
    _, eval_sentences = tts.sentence_split(load_domain())
    rng = np.random.default_rng(seed)
    n_needed = angles.size * utterances_per_angle
    order = rng.permutation(len(eval_sentences))
    material = []
    for i in range(len(order)):
        voice = tts.EVAL_VOICES[i % len(tts.EVAL_VOICES)]
        material.extend(tts.corpus_audio([eval_sentences[order[i]]], [voice],
                                         skip_missing=True))
        if len(material) >= n_needed:
            break
    if not material:
        raise ParameterError('no evaluation speech could be loaded or synthesized')
    config = config or LocalizerConfig(sample_rate_hz=model.sample_rate_hz)
    localizer = Localizer(model, config=config)
    rate = model.sample_rate_hz
    win = int(round(config.window_s * rate))
    half_bin = 0.5 * float(np.min(np.diff(model.angles_deg)))
    results = {}
    for cond in conditions:
        room = None
        if cond.get('rt60_s'):
            from binaural_ssl.sim.room import RoomConfig

            room = RoomConfig(rt60_s=float(cond['rt60_s']))
        errors, hits, rear_confused, rear_flagged, truths = [], [], [], [], []
        per_angle: dict[float, list[bool]] = {}
        compute_s = audio_s = 0.0
        for a_index, azimuth in enumerate(angles):
            for u in range(utterances_per_angle):
                _, _, mono, src_rate = material[(a_index * utterances_per_angle + u)
                                                % len(material)]
                dry = np.concatenate([np.zeros(int(lead_s * src_rate), np.float32),
                                      np.asarray(mono, np.float32)])
                audio = render_source(dry, source_rate_hz=int(src_rate),
                                      azimuth_deg=float(azimuth), sample_rate_hz=rate,
                                      room=room,
                                      speech_db_spl=float(cond.get('speech_db_spl', 60.0)),
                                      ego_noise_db_spl=cond.get('ego_noise_db_spl'), rng=rng)
                localizer.reset()
                started = time.process_time()
                estimates = []
                for start in range(0, audio.shape[0], 1024):
                    estimates += localizer.process(audio[start:start + 1024])
                estimates += localizer.flush()
                compute_s += time.process_time() - started
                audio_s += audio.shape[0] / rate
                dry_out = resample(dry[:, None], from_rate_hz=int(src_rate),
                                   to_rate_hz=rate)[:, 0].astype(np.float64)
                for est in estimates:
                    end = int(round(est.t_end_s * rate))
                    energy = float(np.sum(dry_out[max(0, end - win):end] ** 2))
                    est.excess_db = energy        # reused below as the dry energy
                peak = max((e.excess_db for e in estimates), default=0.0)
                n_before = len(hits)
                for est in estimates:
                    if peak <= 0 or est.excess_db < peak * 10 ** (-speech_window_db / 10):
                        continue
                    if not est.active:
                        hits.append(False)
                        continue
                    errors.append(abs(float(angular_difference_deg(est.azimuth_deg, azimuth))))
                    truths.append(float(azimuth))
                    if abs(float(azimuth)) > 90.0:
                        mirror = float(mirror_front_back_deg(azimuth))
                        rear_confused.append(
                            abs(float(angular_difference_deg(est.azimuth_deg, mirror)))
                            < errors[-1])
                        rear_flagged.append(bool(est.front_back_ambiguous))
                    hits.append(errors[-1] < half_bin)
                per_angle.setdefault(float(azimuth), []).extend(hits[n_before:])
        near = [e for e, t in zip(errors, truths) if abs(t) <= 40.0]
        figures = {'bin_accuracy': float(np.mean(hits)) if hits else float('nan'),
                   'mae_deg': float(np.mean(errors)) if errors else float('nan'),
                   'mae_40_deg': float(np.mean(near)) if near else float('nan'),
                   'speech_windows': len(hits), 'active_speech_windows': len(errors),
                   'rear_fb_confusion': (float(np.mean(rear_confused)) if rear_confused
                                         else None),
                   'rear_fb_flagged': float(np.mean(rear_flagged)) if rear_flagged else None,
                   'rtf': compute_s / audio_s if audio_s else float('nan'),
                   'per_angle_accuracy': {f'{az:g}': float(np.mean(h)) if h else None
                                          for az, h in per_angle.items()}}
        progress(f"{cond.get('name', '?')}: bin accuracy {100 * figures['bin_accuracy']:.1f} %, "
                 f"MAE {figures['mae_deg']:.2f} deg (within 40 deg of the nose "
                 f"{figures['mae_40_deg']:.2f}), {len(errors)}/{len(hits)} speech windows "
                 f"active, RTF {figures['rtf']:.3f}")
        results[cond.get('name', str(len(results)))] = figures
    return results
