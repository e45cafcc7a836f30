"""
Training on simulated scenes (the lab's side of ``binaural_ssl.localization.training``).

The data set the shipped models are trained on (as a ``binaural_ssl.lab.recipe.TrainingRecipe``
describes it), and their quick evaluation on held-out speech.

``simulated_dataset``: the simulator renders white-noise bursts (as Fig. 6) and TTS speech at
the trained angles and at random off-grid angles, in several conditions (free field, rooms,
fan ego noise). Voices and sentences come from the simulator's training split
(``tts.TRAIN_VOICES`` and ``tts.sentence_split``); the held-out voices and sentences are left
for evaluation (``quick_evaluation``), and the model metadata lists what was used.
``binaural_ssl.localization.training.fit_model`` fits the model on it.
"""

from dataclasses import replace
import math
import time

from binaural_ssl.angles import angular_difference_deg, mirror_front_back_deg
from binaural_ssl.audio import resample
from binaural_ssl.domain import load_domain
from binaural_ssl.errors import ParameterError
from binaural_ssl.lab.recipe import TRAINING_MAX_ASPECT, TrainingRecipe
from binaural_ssl.lab.sim import tts
from binaural_ssl.lab.sim.head import load_head
from binaural_ssl.lab.sim.levels import scale_to_db_spl
from binaural_ssl.lab.sim.noise import fan_noise
from binaural_ssl.lab.sim.render import render_source, white_noise_burst
from binaural_ssl.lab.sim.room import binaural_room_ir, RoomConfig
from binaural_ssl.localization.features import clip_features, FeatureSpec
from binaural_ssl.localization.localizer import Localizer, LocalizerConfig
from binaural_ssl.localization.model import SSLModel
from binaural_ssl.localization.training import (Dataset, loud_windows, Progress, quiet,
                                                soft_target)
import numpy as np
import numpy.typing as npt
import scipy.signal


def _speech_material(recipe: TrainingRecipe, progress: Progress, n_needed: int
                     ) -> tuple[list[tuple[str, str, np.ndarray, int]], dict]:
    """Return up to ``n_needed`` training utterances (text, voice, mono, rate) and their info."""
    if n_needed == 0:
        return [], {'train_voices': [], 'train_sentences': []}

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


def _drawn_room(room, recipe: TrainingRecipe, rng: np.random.Generator):
    """
    Return ``(room, talker distance m)`` with the recipe's drawn box, RT60 and distance.

    Without ``room_size_range_m``, ``room_rt60_range_s`` and ``distance_range_m`` this is the
    condition's room at 1.6 m (and draws nothing).
    """
    distance_m = 1.6
    if recipe.room_size_range_m:
        while True:
            x, y = (float(v) for v in rng.uniform(*recipe.room_size_range_m, 2))
            if max(x, y) <= TRAINING_MAX_ASPECT * min(x, y):
                break
        room = replace(room, size_m=(x, y, float(rng.uniform(2.6, 3.4))),
                       head_position_m=None)
    if recipe.room_rt60_range_s:
        room = replace(room, rt60_s=float(rng.uniform(*recipe.room_rt60_range_s)))
    if recipe.distance_range_m:
        low, high = recipe.distance_range_m
        fits = min(room.size_m[:2]) / 2.0 - 0.5     # a talker in any direction fits
        distance_m = float(rng.uniform(low, max(low, min(high, fits))))
    return room, distance_m


def _room_pose(room, recipe: TrainingRecipe, *, distance_m: float,
               rng: np.random.Generator):
    """
    Return ``(room with a random head position, head yaw deg)`` for one room render.

    With probability ``room_default_pose_fraction`` the room and yaw 0 are returned as they
    are (the default pose).
    """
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


def _talker_near_wall(room, *, world_azimuth_deg: float, distance_m: float,
                      rng: np.random.Generator):
    """
    Return ``room`` with the head moved so that the talker stands 0.3-1 m from a wall.

    The wall is the one the talker's direction faces most; only the head's coordinate along
    that axis moves (the other keeps the talker inside). The room is returned unchanged when
    the head would come nearer than 0.5 m to the opposite wall.
    """
    direction = np.array([math.cos(math.radians(world_azimuth_deg)),
                          math.sin(math.radians(world_azimuth_deg))])
    axis = int(np.argmax(np.abs(direction)))
    gap = float(rng.uniform(0.3, 1.0))
    size = float(room.size_m[axis])
    talker = size - gap if direction[axis] > 0 else gap
    position = list(room.head_m)
    position[axis] = talker - distance_m * float(direction[axis])
    if not 0.5 <= position[axis] <= size - 0.5:
        return room
    return replace(room, head_position_m=tuple(float(v) for v in position))


def _render_posed(mono: npt.NDArray[np.float32], *, azimuth_deg: float, head, room,
                  head_yaw_deg: float, sample_rate_hz: int, speech_db_spl: float,
                  ego_noise_db_spl: float | None, distance_m: float,
                  rng: np.random.Generator) -> npt.NDArray[np.float32]:
    """
    Render as ``sim.render.render_source`` does, with the head turned in the room.

    The source stays at head-relative ``azimuth_deg``; ``head_yaw_deg`` turns head and
    source together, so only the room's reflections change direction. Returns (frames, 2).
    """
    signal = scale_to_db_spl(np.asarray(mono, np.float64), speech_db_spl,
                             sample_rate_hz=sample_rate_hz).astype(np.float64)
    ir = binaural_room_ir(head, azimuth_deg=azimuth_deg, distance_m=distance_m, room=room,
                          sample_rate_hz=sample_rate_hz, rng=rng, head_yaw_deg=head_yaw_deg)
    out = scipy.signal.fftconvolve(signal[:, None], ir.astype(np.float64), axes=0)
    if ego_noise_db_spl is not None:
        out += fan_noise(out.shape[0], sample_rate_hz=sample_rate_hz,
                         level_db_spl=ego_noise_db_spl, rng=rng)
    return out.astype(np.float32)


def simulated_dataset(recipe: TrainingRecipe, *, progress: Progress = quiet) -> Dataset:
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
    loudest window of their clip (pauses) are left out. With ``room_variety_passes`` the data
    set is that of the recipe without the variety plus passes in drawn rooms
    (``_with_variety_pass``).
    """
    if recipe.room_variety_passes:
        return _with_variety_pass(recipe, progress)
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
            fan = cond.get('ego_noise_db_spl')
            if fan is not None and recipe.fan_level_jitter_db > 0.0:
                jitter = recipe.fan_level_jitter_db
                fan = float(fan) + float(pose_rng.uniform(-jitter, jitter))
            if posed:
                drawn, drawn_m = _drawn_room(room, recipe, pose_rng)
                posed_room, yaw = _room_pose(drawn, recipe, distance_m=drawn_m, rng=pose_rng)
                if (recipe.wall_talker_fraction > 0.0
                        and pose_rng.random() < recipe.wall_talker_fraction):
                    posed_room = _talker_near_wall(posed_room, world_azimuth_deg=azimuth + yaw,
                                                   distance_m=drawn_m, rng=pose_rng)
                audio = _render_posed(mono, azimuth_deg=azimuth, head=head, room=posed_room,
                                      head_yaw_deg=yaw, sample_rate_hz=rate,
                                      speech_db_spl=level, ego_noise_db_spl=fan,
                                      distance_m=drawn_m, rng=rng)
            else:
                audio = render_source(mono, source_rate_hz=rate, azimuth_deg=azimuth,
                                      sample_rate_hz=rate, head=head, room=room,
                                      distance_m=distance_m, speech_db_spl=level,
                                      ego_noise_db_spl=fan, rng=rng)
            a, b, energy = clip_features(audio, spec=spec, window_s=recipe.window_s,
                                         hop_s=recipe.hop_s)
            keep = loud_windows(energy)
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


def _with_variety_pass(recipe: TrainingRecipe, progress: Progress) -> Dataset:
    """
    Return the renders of ``recipe`` without its variety settings plus posed passes with them.

    The first part is exactly the data set of that plainer recipe (the default recipe's for
    ``VARIETY_PASS``); each of the ``room_variety_passes`` passes renders every room
    condition once more, every render posed in a drawn room (any yaw, the head anywhere the
    talker fits), pass ``n`` from seed ``seed + 10 n``.
    """
    plain = replace(recipe, room_variety_passes=0, room_size_range_m=(), room_rt60_range_s=(),
                    distance_range_m=(), fan_level_jitter_db=0.0, wall_talker_fraction=0.0)
    rooms = tuple(c for c in recipe.conditions if c.get('rt60_s'))
    parts = [simulated_dataset(plain, progress=progress)]
    for n in range(1, recipe.room_variety_passes + 1) if rooms else ():
        variety = replace(recipe, room_variety_passes=0, conditions=rooms,
                          room_keep_default_pose=False, room_default_pose_fraction=0.0,
                          room_yaw_range_deg=180.0, room_position_jitter_m=3.0,
                          seed=recipe.seed + 10 * n)
        progress(f'variety pass {n}/{recipe.room_variety_passes}: {len(rooms)} room '
                 'conditions in drawn rooms')
        parts.append(simulated_dataset(variety, progress=progress))
    first = parts[0]
    info = dict(first.info)
    info['train_sentences'] = sorted({s for p in parts for s in p.info.get('train_sentences', [])})
    info['n_windows'] = int(sum(len(p.targets) for p in parts))
    return replace(first, **{name: np.concatenate([getattr(p, name) for p in parts])
                             for name in ('s_mso', 's_lso', 'targets', 'on_grid',
                                          'azimuths_deg')}, info=info)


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
                     speech_window_db: float = 10.0, progress: Progress = quiet) -> dict:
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
