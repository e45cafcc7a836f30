"""
The optimal listening angle (Sec. IV-A, Figs. 8 and 9).

The domain corpus is presented from the 13 loudspeakers (theta 0..180 deg, 1.6 m) to a fixed
head facing theta_neck = 90 deg, each utterance (one sentence in one voice, with its own noise
seed) from every loudspeaker, for a Soundman-like head (no ego noise, speech 60 dB SPL) and an
iCub-like head (fan ego noise 60 dB SPL, speech 80 dB SPL). Each rendering is recognized from
the left ear (LCh), the right ear (RCh), their average (LRCh, the paper's downmix) and the
louder ear (the package's policy) by each of two recognizers (``RECOGNIZERS``): the paper's
pure DOCKS on pocketsphinx's general-LM N-best, and the package's default chain.

Measured per recognizer, head, angle and channel: the sentence error rate (SER: utterances
not recognized as the sentence spoken, rejections included), the false accepts (a wrong
sentence accepted) and the mean phoneme Levenshtein distance between the closest N-best
hypothesis and the truth (Fig. 9's continuous measure), each with a 95 % bootstrap interval
over utterances (``binaural_ssl.lab.stats``; an utterance is heard at every angle, so the
angles stay paired). delta_best is the head-relative offset |theta - 90| with the lowest
louder-ear SER, both sides of the head pooled (ties: the lower phoneme distance), with its
bootstrap interval; beside it the louder / average SER ratio there (the paper: about half)
and over all angles off the nose.

``--recordings DIR`` runs the same analysis on a lab's recordings of its own head: a folder
of stereo wavs and a ``manifest.csv`` with columns ``file``, ``theta_deg`` (loudspeaker angle,
0 = right ear, 90 = front; or ``azimuth_deg``), ``sentence`` and optionally ``condition`` and
``repetition``. ``--from-trials CSV`` summarizes and plots an earlier run's trials again.
"""

import argparse
from concurrent.futures import as_completed, ProcessPoolExecutor
import csv
from dataclasses import dataclass, replace
import math
import multiprocessing
import os
from pathlib import Path

from binaural_ssl.angles import azimuth_to_theta_deg, PAPER_THETAS_DEG, theta_to_azimuth_deg
from binaural_ssl.domain import load_domain, normalize_sentence
from binaural_ssl.errors import DataFormatError, ParameterError
from binaural_ssl.lab.experiments.common import (
    condition_in_room, CONDITIONS, is_true, OUT_DIR, Progress, read_manifest, save_figure,
    write_csv, write_json)
from binaural_ssl.lab.stats import interval, unit_picks
import numpy as np

CHANNELS = ('left', 'right', 'mix', 'louder')
CHANNEL_LABELS = {'left': 'LCh (left ear)', 'right': 'RCh (right ear)',
                  'mix': 'LRCh (average)', 'louder': 'louder ear'}
RECOGNIZERS = {
    # The paper's recognizer kind and DOCKS exactly: the closest domain sentence to
    # pocketsphinx's general-LM 10-best wins; no grammar or phone hypothesis, no verification.
    'docks': 'pure DOCKS (pocketsphinx general-LM 10-best, the closest sentence wins, as the '
             'paper)',
    # What the robot runs: Whisper tiny.en, phone loop, calibrated rejection.
    'default': "the package's default chain (Whisper tiny.en + phone loop, calibrated "
               'rejection; a rejection counts as an error)',
}
PAD_S = 0.5
"""Silence before and after each utterance (the noise floor of the louder-ear policy)."""
PAPER = {'delta_best_deg': (45.0, 150.0), 'ser_ratio_louder_over_average': 0.5}
NOSE_THETA_DEG = 90.0
"""The fixed head's nose (theta_neck)."""


@dataclass(frozen=True)
class Plan:
    """What one run covers: every utterance is heard from every angle on every head."""

    conditions: tuple[str, ...]
    thetas_deg: tuple[float, ...]
    sentences: int
    repetitions: int
    quick: bool
    recognizers: tuple[str, ...] = tuple(RECOGNIZERS)

    @property
    def utterances(self) -> int:
        """Return the utterances per angle and head."""
        return self.sentences * self.repetitions


def make_plan(*, quick: bool, smoke: bool = False, conditions=None, sentences=None,
              repetitions=None, recognizers=None) -> Plan:
    """Return the default plan of a mode, overridden by explicit values."""
    if smoke:
        base = Plan(('soundman',), (30.0, 90.0, 150.0), 1, 1, True, ('docks',))
    elif quick:
        base = Plan(('soundman', 'icub'), tuple(PAPER_THETAS_DEG.tolist()), 4, 1, True)
    else:
        base = Plan(('soundman', 'icub'), tuple(PAPER_THETAS_DEG.tolist()), 40, 2, False)
    plan = Plan(tuple(conditions or base.conditions), base.thetas_deg,
                int(sentences or base.sentences), int(repetitions or base.repetitions),
                base.quick, tuple(recognizers or base.recognizers))
    if not 1 <= plan.sentences <= 1000:
        raise ParameterError(f'--sentences must be between 1 and 1000, got {plan.sentences}')
    if not 1 <= plan.repetitions <= 20:
        raise ParameterError(f'--repetitions must be between 1 and 20, got {plan.repetitions}')
    for name in plan.conditions:
        if name not in CONDITIONS:
            raise ParameterError(
                f'unknown condition {name!r}; choose from {", ".join(CONDITIONS)}')
    for name in plan.recognizers:
        if name not in RECOGNIZERS:
            raise ParameterError(
                f'unknown recognizer {name!r}; choose from {", ".join(RECOGNIZERS)}')
    return plan


class Recognizer:
    """The speech pipeline of one recognizer once per channel policy, sharing its engine."""

    def __init__(self, domain: list[str], *, kind: str = 'docks',
                 reject_threshold: float = 1.0) -> None:
        from binaural_ssl.speech.engines import DEFAULT_ENGINE
        from binaural_ssl.speech.pipeline import SpeechConfig, SpeechPipeline

        if kind == 'docks':
            # The SER by angle measures what the ear hears, not what a verifier rejects.
            config = SpeechConfig(reject_threshold=reject_threshold, grammar_hypothesis=False,
                                  phone_hypothesis=False, min_gap=None)
            engine = 'pocketsphinx'
        elif kind == 'default':
            config, engine = SpeechConfig(), DEFAULT_ENGINE
        else:
            raise ParameterError(f'unknown recognizer {kind!r}; choose from '
                                 f'{", ".join(RECOGNIZERS)}')
        self.kind = kind
        self.left = SpeechPipeline(domain, replace(config, channel='left'), engine=engine)
        self.pipelines = {'left': self.left}
        for channel in ('right', 'mix'):
            self.pipelines[channel] = SpeechPipeline(domain, replace(config, channel=channel),
                                                     engine=self.left.engine)
        self.matcher = self.left.matcher
        self.index = {s: i for i, s in enumerate(self.matcher.sentences)}

    def recognize_all(self, audio, truth: str, *, sample_rate_hz: int) -> list[dict]:
        """Recognize one utterance from every channel; return one row per channel."""
        from binaural_ssl.audio import resample
        from binaural_ssl.speech.channels import select_channel

        if sample_rate_hz != self.left.sample_rate_hz:
            audio = resample(audio, from_rate_hz=sample_rate_hz,
                             to_rate_hz=self.left.sample_rate_hz)
        truth = normalize_sentence(truth)
        if truth not in self.index:
            raise DataFormatError(f'the sentence {truth!r} is not in the domain')
        results = {c: p.recognize(audio) for c, p in self.pipelines.items()}
        _, louder = select_channel(audio, 'louder', sample_rate_hz=self.left.sample_rate_hz)
        results['louder'] = results[louder]
        rows = []
        truth_phones = max(len(self.matcher.encoded[self.index[truth]]), 1)
        for channel in CHANNELS:
            result = results[channel]
            hyps = [h.text for h in result.hypotheses]
            dist = self.matcher.distances(hyps)
            if dist.shape[0]:
                distance = int(dist[:, self.index[truth]].min())
            else:
                distance = truth_phones  # nothing recognized: every phoneme is missing
            rows.append({
                'recognizer': self.kind, 'channel': channel, 'ear_used': result.channel,
                'recognized': result.sentence or '', 'correct': result.sentence == truth,
                'rejected': result.sentence is None,
                'false_accept': result.sentence is not None and result.sentence != truth,
                'phoneme_distance': distance, 'normalized_distance': distance / truth_phones,
                'best_hypothesis': hyps[0] if hyps else ''})
        return rows


@dataclass(frozen=True)
class Job:
    """One utterance on one head, to be rendered from every angle and recognized."""

    condition_index: int
    condition: str
    utterance: int
    repetition: int
    voice: str
    sentence: str
    mono: np.ndarray
    rate_hz: int


def _material(plan: Plan, seed: int):
    """Yield (repetition, voice, sentence, mono, rate) for every repetition and sentence."""
    from binaural_ssl.lab.sim import tts

    domain = load_domain()
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(domain))[:plan.sentences]
    # Every voice in turn, in a seeded order: each repetition hears other voices.
    voices = [tts.VOICES[i] for i in rng.permutation(len(tts.VOICES))]
    for rep in range(plan.repetitions):
        for k, index in enumerate(order):
            voice = voices[(rep * len(order) + k) % len(voices)]
            sentence = domain[int(index)]
            for text, used_voice, mono, rate in tts.corpus_audio([sentence], [voice]):
                yield rep, used_voice, normalize_sentence(text), mono, rate
                break


_WORKER: dict = {}
"""A worker process's recognizers and head (built once per process)."""


def _start_worker(kinds: tuple[str, ...], reject_threshold: float, thetas_deg, seed: int,
                  rt60_s: float | None) -> None:
    from binaural_ssl.lab.sim.head import load_head

    domain = load_domain()
    _WORKER.update(
        recognizers=[Recognizer(domain, kind=k, reject_threshold=reject_threshold)
                     for k in kinds],
        head=load_head('kemar'), thetas_deg=tuple(thetas_deg), seed=seed, rt60_s=rt60_s)


def _run_job(job: Job) -> list[dict]:
    """Render ``job`` from every angle and recognize it with every recognizer."""
    from binaural_ssl.lab.sim.render import render_source

    condition = condition_in_room(job.condition, _WORKER['rt60_s'])
    pad = np.zeros(int(PAD_S * job.rate_hz), dtype=np.float32)
    padded = np.concatenate([pad, np.asarray(job.mono, np.float32), pad])
    rows = []
    for t_index, theta in enumerate(_WORKER['thetas_deg']):
        rng = np.random.default_rng([_WORKER['seed'], job.condition_index, job.utterance,
                                     t_index])
        audio = render_source(
            padded, source_rate_hz=job.rate_hz, azimuth_deg=theta_to_azimuth_deg(theta),
            head=_WORKER['head'], room=condition.room(),
            speech_db_spl=condition.speech_db_spl,
            ego_noise_db_spl=condition.ego_noise_db_spl, rng=rng)
        for recognizer in _WORKER['recognizers']:
            for row in recognizer.recognize_all(audio, job.sentence, sample_rate_hz=16000):
                rows.append({'condition': job.condition, 'utterance': job.utterance,
                             'repetition': job.repetition, 'voice': job.voice,
                             'theta_lspk_deg': theta, 'theta_neck_deg': NOSE_THETA_DEG,
                             'delta_diff_deg': theta - NOSE_THETA_DEG,
                             'sentence': job.sentence, **row})
    return rows


def simulate(plan: Plan, *, seed: int, reject_threshold: float = 1.0,
             rt60_s: float | None = None, workers: int = 1) -> list[dict]:
    """
    Render and recognize every trial of ``plan``; return the per-trial rows.

    ``workers`` > 1 spreads the utterances over that many processes (each loads its own
    recognizers); the rows are the same as with one, in the same order.
    """
    material = list(_material(plan, seed))
    jobs = [Job(c_index, cname, m_index, rep, voice, sentence, mono, rate)
            for c_index, cname in enumerate(plan.conditions)
            for m_index, (rep, voice, sentence, mono, rate) in enumerate(material)]
    progress = Progress(len(jobs), f'listening-angle ({len(plan.thetas_deg)} angles x '
                                   f'{len(plan.recognizers)} recognizer(s) per step)')
    init = (plan.recognizers, reject_threshold, plan.thetas_deg, seed, rt60_s)
    done: dict[int, list[dict]] = {}
    if workers <= 1:
        _start_worker(*init)
        for k, job in enumerate(jobs):
            done[k] = _run_job(job)
            progress.step(f'{job.condition} utterance {job.utterance}')
    else:
        with ProcessPoolExecutor(max_workers=workers, initializer=_start_worker, initargs=init,
                                 mp_context=multiprocessing.get_context('spawn')) as pool:
            futures = {pool.submit(_run_job, job): k for k, job in enumerate(jobs)}
            for future in as_completed(futures):
                k = futures[future]
                done[k] = future.result()
                progress.step(f'{jobs[k].condition} utterance {jobs[k].utterance}')
    return [row for k in range(len(jobs)) for row in done[k]]


def from_recordings(folder: Path, *, reject_threshold: float = 1.0,
                    recognizers: tuple[str, ...] = ('docks',)) -> list[dict]:
    """Recognize a lab's recordings (see the module docstring for the manifest)."""
    from binaural_ssl.audio import read_stereo_wav

    entries = read_manifest(folder, ('sentence',))
    domain = load_domain()
    engines = [Recognizer(domain, kind=k, reject_threshold=reject_threshold)
               for k in recognizers]
    progress = Progress(len(entries), 'listening-angle (recordings)')
    rows = []
    for number, entry in enumerate(entries, start=2):
        try:
            if entry.get('theta_deg'):
                theta = float(entry['theta_deg'])
            else:
                theta = float(azimuth_to_theta_deg(float(entry['azimuth_deg'])))
        except (KeyError, TypeError, ValueError):
            raise DataFormatError(
                f'{folder}/manifest.csv:{number}: needs a numeric theta_deg or azimuth_deg'
            ) from None
        audio, rate = read_stereo_wav(entry['path'])
        sentence = normalize_sentence(entry['sentence'])
        condition = entry.get('condition') or 'recorded'
        repetition = int(entry.get('repetition') or 0)
        for recognizer in engines:
            for row in recognizer.recognize_all(audio, sentence, sample_rate_hz=rate):
                # One utterance = one sentence of one repetition, heard at its angles.
                rows.append({'condition': condition,
                             'utterance': f'{repetition}/{sentence}',
                             'repetition': repetition, 'voice': '', 'theta_lspk_deg': theta,
                             'theta_neck_deg': NOSE_THETA_DEG,
                             'delta_diff_deg': theta - NOSE_THETA_DEG,
                             'sentence': sentence, **row})
        progress.step(entry['file'])
    return rows


def read_trials(path: Path) -> list[dict]:
    """Read the ``trials.csv`` of an earlier run (``--from-trials``)."""
    path = Path(path)
    if not path.is_file():
        raise DataFormatError(f'{path}: no such trials file')
    with path.open(newline='') as handle:
        rows = list(csv.DictReader(handle))
    needed = {'condition', 'utterance', 'theta_lspk_deg', 'channel', 'correct',
              'phoneme_distance'}
    if not rows or not needed <= set(rows[0]):
        raise DataFormatError(f'{path}: not the trials.csv of a listening-angle run '
                              f'(needs columns {", ".join(sorted(needed))})')
    return rows


def _mean(values: np.ndarray, axis: int) -> np.ndarray:
    """Return the mean over ``axis`` ignoring NaN cells (NaN where a slice has none)."""
    present = np.isfinite(values)
    count = present.sum(axis=axis)
    total = np.where(present, values, 0.0).sum(axis=axis)
    with np.errstate(invalid='ignore', divide='ignore'):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


@dataclass
class Grid:
    """
    One recognizer on one head: per channel, utterance x angle arrays (NaN = not heard).

    ``error``, ``false_accept`` and ``distance`` are ``(units, angles)``; ``groups`` labels
    each unit (its head) for a stratified bootstrap when grids are pooled.
    """

    thetas_deg: list[float]
    error: dict
    false_accept: dict
    distance: dict
    groups: np.ndarray

    @classmethod
    def from_rows(cls, rows: list[dict]) -> 'Grid':
        """Build the arrays from trial rows of one recognizer and head."""
        thetas = sorted({float(r['theta_lspk_deg']) for r in rows})
        units = list(dict.fromkeys(str(r['utterance']) for r in rows))
        unit_index = {u: i for i, u in enumerate(units)}
        theta_index = {t: i for i, t in enumerate(thetas)}
        shape = (len(units), len(thetas))
        arrays = {name: {c: np.full(shape, np.nan) for c in CHANNELS}
                  for name in ('error', 'false_accept', 'distance')}
        for r in rows:
            cell = (unit_index[str(r['utterance'])], theta_index[float(r['theta_lspk_deg'])])
            arrays['error'][r['channel']][cell] = 0.0 if is_true(r['correct']) else 1.0
            arrays['false_accept'][r['channel']][cell] = float(is_true(r.get('false_accept')))
            arrays['distance'][r['channel']][cell] = float(r['phoneme_distance'])
        groups = np.array([str(rows[0]['condition'])] * len(units))
        return cls(thetas, arrays['error'], arrays['false_accept'], arrays['distance'], groups)

    def folded(self) -> 'Grid':
        """Return the grid by head-relative offset |theta - 90|, both sides pooled per unit."""
        offsets = sorted({abs(t - NOSE_THETA_DEG) for t in self.thetas_deg})
        columns = [[i for i, t in enumerate(self.thetas_deg) if abs(t - NOSE_THETA_DEG) == o]
                   for o in offsets]

        def fold(arrays):
            return {c: np.stack([_mean(a[:, idx], axis=1) for idx in columns], axis=1)
                    for c, a in arrays.items()}

        return Grid(offsets, fold(self.error), fold(self.false_accept), fold(self.distance),
                    self.groups)

    @staticmethod
    def pooled(grids: list['Grid']) -> 'Grid':
        """Stack the units of grids over the same angles (e.g. both heads)."""
        def stack(name):
            return {c: np.concatenate([getattr(g, name)[c] for g in grids]) for c in CHANNELS}

        return Grid(grids[0].thetas_deg, stack('error'), stack('false_accept'),
                    stack('distance'), np.concatenate([g.groups for g in grids]))


def _with_interval(array: np.ndarray, picks: np.ndarray) -> dict:
    """Return the per-angle mean of ``(units, angles)`` and its bootstrap interval."""
    samples = _mean(array[picks], axis=1)          # (resamples, angles)
    bounds = [interval(samples[:, j]) for j in range(array.shape[1])]
    return {'mean': _mean(array, axis=0).tolist(), 'low': [b[0] for b in bounds],
            'high': [b[1] for b in bounds], 'samples': samples}


def best_offset(grid: Grid, picks: np.ndarray) -> dict:
    """
    Return delta_best of a folded grid: the offset of lowest louder-ear SER, with its interval.

    Ties go to the lower mean phoneme distance. The interval is the percentile interval of
    the resampled delta_best; ``share`` is how often a resample chose the measured one.
    """
    error = _with_interval(grid.error['louder'], picks)
    distance = _with_interval(grid.distance['louder'], picks)
    # The distance (< 1000 phonemes) only breaks ties of the SER (steps >= 1/1000).
    score = np.asarray(error['mean']) + 1e-6 * np.asarray(distance['mean'])
    samples = error['samples'] + 1e-6 * distance['samples']
    offsets = np.asarray(grid.thetas_deg)
    best = int(np.nanargmin(score))
    resampled = offsets[np.argmin(np.where(np.isfinite(samples), samples, np.inf), axis=1)]
    low, high = interval(resampled)
    return {'offset_deg': float(offsets[best]), 'low_deg': low, 'high_deg': high,
            'share': float(np.mean(resampled == offsets[best])), 'index': best}


def _ratio(louder: np.ndarray, mix: np.ndarray, picks: np.ndarray) -> dict:
    """Return the louder / average SER ratio of per-unit errors, with its interval."""
    with np.errstate(invalid='ignore', divide='ignore'):
        value = float(np.nanmean(louder) / np.nanmean(mix)) if np.nanmean(mix) > 0 else math.nan
        samples = _mean(louder[picks], axis=1) / _mean(mix[picks], axis=1)
    low, high = interval(np.where(np.isfinite(samples), samples, np.nan))
    return {'value': value, 'low': low, 'high': high}


def summarize_grid(grid: Grid, rng: np.random.Generator) -> dict:
    """Return the curves with intervals, delta_best and the SER ratios of one grid."""
    picks = unit_picks(grid.groups, rng)
    curves = {}
    for channel in CHANNELS:
        curve = {}
        for key, arrays in (('ser', grid.error), ('false_accept', grid.false_accept),
                            ('distance', grid.distance)):
            figure = _with_interval(arrays[channel], picks)
            curve.update({key: figure['mean'], f'{key}_low': figure['low'],
                          f'{key}_high': figure['high']})
        curve['n'] = np.isfinite(grid.error[channel]).sum(axis=0).astype(int).tolist()
        curves[channel] = curve
    folded = grid.folded()
    best = best_offset(folded, picks)
    at_best = _ratio(folded.error['louder'][:, [best['index']]],
                     folded.error['mix'][:, [best['index']]], picks)
    off_nose = [i for i, o in enumerate(folded.thetas_deg) if o > 0]
    overall = _ratio(folded.error['louder'][:, off_nose], folded.error['mix'][:, off_nose],
                     picks)
    folded_curves = {c: _with_interval(folded.error[c], picks) for c in ('louder', 'mix')}
    louder = curves['louder']
    best_theta = grid.thetas_deg[int(np.nanargmin(
        np.asarray(louder['ser']) + 1e-6 * np.asarray(louder['distance'])))]
    widths = {c: float(np.nanmax(np.asarray(curves[c]['ser_high'])
                                 - np.asarray(curves[c]['ser_low']))) for c in CHANNELS}
    return {
        'thetas_deg': grid.thetas_deg, 'curves': curves,
        'utterances_per_angle': int(min(curves['louder']['n'])),
        'delta_best_theta_deg': best_theta,
        'delta_best_offset_deg': best['offset_deg'],
        'delta_best_interval_deg': [best['low_deg'], best['high_deg']],
        'delta_best_share': best['share'],
        'ser_best_louder': folded_curves['louder']['mean'][best['index']],
        'ser_best_mix': folded_curves['mix']['mean'][best['index']],
        'ser_ratio_louder_over_average': at_best['value'],
        'ser_ratio_interval': [at_best['low'], at_best['high']],
        'ser_ratio_off_nose': overall['value'],
        'ser_ratio_off_nose_interval': [overall['low'], overall['high']],
        'max_ser_interval_width': widths,
        'folded': {'offsets_deg': folded.thetas_deg,
                   **{c: {k: v for k, v in f.items() if k != 'samples'}
                      for c, f in folded_curves.items()}},
        'min_ser': {c: float(np.nanmin(curves[c]['ser'])) for c in CHANNELS},
    }


def summarize(rows: list[dict], *, seed: int = 0) -> dict:
    """
    Reduce trial rows to curves with intervals per recognizer and head, and delta_best.

    ``results['<recognizer>/<head>']`` holds each grid's figures (``summarize_grid``);
    ``offsets[<recognizer>]`` the delta_best of both heads pooled, and
    ``listening_offset_deg`` the setting the default recognizer's measurement supports: 50
    (the shipped value) while 50 lies inside the pooled delta_best's interval, else delta_best.
    """
    rng = np.random.default_rng(seed)
    out = {'results': {}, 'offsets': {}}
    for kind in dict.fromkeys(str(r.get('recognizer') or 'docks') for r in rows):
        grids = []
        for cname in dict.fromkeys(r['condition'] for r in rows):
            sel = [r for r in rows
                   if str(r.get('recognizer') or 'docks') == kind and r['condition'] == cname]
            if sel:
                grid = Grid.from_rows(sel)
                grids.append(grid)
                out['results'][f'{kind}/{cname}'] = {'recognizer': kind, 'condition': cname,
                                                     **summarize_grid(grid, rng)}
        folded = [g.folded() for g in grids]
        if len({tuple(g.thetas_deg) for g in folded}) == 1:
            pooled = Grid.pooled(folded)
            best = best_offset(pooled, unit_picks(pooled.groups, rng))
            best.pop('index')
            out['offsets'][kind] = {'heads': [g.groups[0] for g in grids], **best}
    deciding = out['offsets'].get('default') or next(iter(out['offsets'].values()), None)
    if deciding is not None:
        inside = deciding['low_deg'] <= 50.0 <= deciding['high_deg']
        out['listening_offset_deg'] = 50.0 if inside else deciding['offset_deg']
    return out


def plot(summary: dict, path: Path) -> Path:
    """Draw Figs. 8 and 9 per recognizer and head, with 95 % bands, and SER by offset."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    names = list(summary['results'])
    fig, axes = plt.subplots(3, len(names), figsize=(5.5 * len(names), 12.0), squeeze=False)
    styles = {'left': ('tab:blue', 'o-'), 'right': ('tab:red', 's-'),
              'mix': ('tab:gray', '^--'), 'louder': ('tab:green', 'D-')}
    for col, name in enumerate(names):
        result = summary['results'][name]
        label = summary.get('labels', {}).get(result['condition'], result['condition'])
        title = f'{result["recognizer"]}: {label}'
        for row, (key, ylabel, scale) in enumerate((
                ('ser', 'sentence error rate (%)', 100.0),
                ('distance', 'phoneme Levenshtein distance', 1.0))):
            ax = axes[row][col]
            for channel in CHANNELS:
                curve = result['curves'][channel]
                color, fmt = styles[channel]
                ax.plot(result['thetas_deg'], np.asarray(curve[key]) * scale, fmt, color=color,
                        label=CHANNEL_LABELS[channel], markersize=4)
                ax.fill_between(result['thetas_deg'], np.asarray(curve[f'{key}_low']) * scale,
                                np.asarray(curve[f'{key}_high']) * scale, color=color,
                                alpha=0.12)
            ax.set_xlabel('loudspeaker angle theta_lspk (deg; 0 = right ear, 90 = front)')
            ax.set_ylabel(ylabel)
            ax.set_xticks(np.arange(0, 181, 30))
            ax.grid(alpha=0.3)
            figure = 'Fig. 8 analog' if key == 'ser' else 'Fig. 9 analog'
            ax.set_title(f'{figure}, {title}\n{result["utterances_per_angle"]} utterances per '
                         'angle, 95 % bootstrap bands', fontsize=8)
            ax.legend(fontsize=7)
        ax = axes[2][col]
        folded = result['folded']
        for channel in ('louder', 'mix'):
            color, fmt = styles[channel]
            ax.plot(folded['offsets_deg'], 100.0 * np.asarray(folded[channel]['mean']), fmt,
                    color=color, label=CHANNEL_LABELS[channel], markersize=4)
            ax.fill_between(folded['offsets_deg'], 100.0 * np.asarray(folded[channel]['low']),
                            100.0 * np.asarray(folded[channel]['high']), color=color,
                            alpha=0.15)
        low, high = result['delta_best_interval_deg']
        ax.axvspan(low - 1.0, high + 1.0, color='tab:green', alpha=0.08,
                   label='delta_best 95 % interval')
        ax.axvline(result['delta_best_offset_deg'], color='tab:green', lw=1)
        ax.set_xlabel('talker offset from the nose |theta - 90| (deg), both sides pooled')
        ax.set_ylabel('sentence error rate (%)')
        ax.set_title(f'SER by offset, {title}', fontsize=8)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    return save_figure(fig, path)


def _pct(value: float) -> str:
    return 'n/a' if not math.isfinite(value) else f'{100 * value:.1f}'


def print_summary(summary: dict) -> None:
    """Print the SER by angle with intervals, delta_best, the ratios and the offset."""
    for name, result in summary['results'].items():
        label = summary.get('labels', {}).get(result['condition'], result['condition'])
        print(f'\n{RECOGNIZERS.get(result["recognizer"], result["recognizer"])}\n  {label}: '
              f'{result["utterances_per_angle"]} utterances per angle (SER %, 95 % interval)')
        print('  theta_lspk      left     right  ' + 'average (LRCh)'.rjust(18)
              + 'louder ear'.rjust(18))
        for i, theta in enumerate(result['thetas_deg']):
            cells = [_pct(result['curves'][c]['ser'][i]) for c in ('left', 'right')]
            bands = [f'{_pct(result["curves"][c]["ser"][i])} '
                     f'[{_pct(result["curves"][c]["ser_low"][i])}-'
                     f'{_pct(result["curves"][c]["ser_high"][i])}]' for c in ('mix', 'louder')]
            print(f'  {theta:10.0f}  {cells[0]:>8s}  {cells[1]:>8s}  {bands[0]:>18s}'
                  f'{bands[1]:>18s}')
        low, high = result['delta_best_interval_deg']
        ratio = result['ser_ratio_louder_over_average']
        r_low, r_high = result['ser_ratio_interval']
        o_low, o_high = result['ser_ratio_off_nose_interval']
        print(f'  delta_best: {result["delta_best_offset_deg"]:.0f} deg off the nose '
              f'[{low:.0f}-{high:.0f}], chosen by {100 * result["delta_best_share"]:.0f} % of '
              f'the resamples (per angle: theta_lspk {result["delta_best_theta_deg"]:.0f}); '
              f'louder ear {_pct(result["ser_best_louder"])} % vs average '
              f'{_pct(result["ser_best_mix"])} % there: ratio '
              + (f'{ratio:.2f} [{r_low:.2f}-{r_high:.2f}]' if math.isfinite(ratio)
                 else 'undefined (the average has 0 % SER there)'))
        print(f'  louder / average SER over all angles off the nose: '
              f'{result["ser_ratio_off_nose"]:.2f} [{o_low:.2f}-{o_high:.2f}] '
              '(paper: about 0.5); widest SER interval: '
              + ', '.join(f'{c} {100 * w:.1f}' for c, w in
                          result['max_ser_interval_width'].items()) + ' points')
    for kind, best in summary['offsets'].items():
        print(f'\ndelta_best, {kind}, both heads pooled: {best["offset_deg"]:.0f} deg off the '
              f'nose [{best["low_deg"]:.0f}-{best["high_deg"]:.0f}] '
              f'(chosen by {100 * best["share"]:.0f} % of the resamples)')
    if 'listening_offset_deg' in summary:
        print('\nListening offset for config/head_controller_node.yaml (50 while the measured '
              "delta_best's interval holds it):")
        print(f'  listening_offset_deg: {summary["listening_offset_deg"]:.1f}')


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the experiment's options."""
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument('--quick', action='store_true',
                      help='13 angles x 4 utterances per head (default)')
    mode.add_argument('--full', action='store_true',
                      help='13 angles x 80 utterances (40 sentences x 2 voices) per head')
    mode.add_argument('--smoke', action='store_true', help=argparse.SUPPRESS)
    parser.add_argument('--conditions', nargs='+', choices=list(CONDITIONS), default=None,
                        help='heads/conditions (default: soundman icub)')
    parser.add_argument('--recognizers', nargs='+', choices=list(RECOGNIZERS), default=None,
                        help="docks: the paper's pure DOCKS on pocketsphinx; default: the "
                             "package's chain (default: both)")
    parser.add_argument('--sentences', type=int, default=None,
                        help='domain sentences per repetition')
    parser.add_argument('--repetitions', type=int, default=None,
                        help='repetitions (each with other voices and noise seeds)')
    parser.add_argument('--workers', type=int, default=None,
                        help='processes that recognize in parallel (default: one per core)')
    parser.add_argument('--recordings', type=Path, default=None,
                        help='a folder of recordings of a real head with manifest.csv '
                             '(file, theta_deg, sentence[, condition, repetition])')
    parser.add_argument('--from-trials', type=Path, default=None,
                        help="summarize and plot an earlier run's trials.csv again")
    parser.add_argument('--reject-threshold', type=float, default=1.0,
                        help='pure DOCKS rejection threshold (normalised phoneme distance); '
                             "the default 1.0 never rejects, as the paper's DOCKS")
    parser.add_argument('--rt60', type=float, default=0.25,
                        help="RT60 (s) of the one room both heads are in, as the paper's VR lab "
                             '(default 0.25; 0 = anechoic)')
    parser.add_argument('--seed', type=int, default=2018)
    parser.add_argument('--out', type=Path, default=OUT_DIR / 'experiments' / 'listening-angle')


def run(args: argparse.Namespace) -> int:
    """Run the experiment and write trials.csv, summary.json and the figure."""
    out_dir = Path(args.out)
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    if not 1 <= workers <= 64:
        raise ParameterError(f'--workers must be between 1 and 64, got {workers}')
    if args.from_trials is not None:
        rows, mode = read_trials(args.from_trials), 'from-trials'
    elif args.recordings is not None:
        rows = from_recordings(args.recordings, reject_threshold=args.reject_threshold,
                               recognizers=tuple(args.recognizers or ('docks',)))
        mode = 'recordings'
    else:
        plan = make_plan(quick=not args.full, smoke=args.smoke, conditions=args.conditions,
                         sentences=args.sentences, repetitions=args.repetitions,
                         recognizers=args.recognizers)
        mode = 'smoke' if args.smoke else ('quick' if plan.quick else 'full')
        print(f'listening-angle ({mode} mode): {len(plan.conditions)} head(s), '
              f'{len(plan.thetas_deg)} angles, {plan.utterances} utterances per angle '
              f'({plan.sentences} sentence(s) x {plan.repetitions} repetition(s)), channels '
              f'{", ".join(CHANNELS)}, recognizers {", ".join(plan.recognizers)}, '
              f'{workers} worker(s)', flush=True)
        rows = simulate(plan, seed=args.seed, reject_threshold=args.reject_threshold,
                        rt60_s=args.rt60, workers=workers if not args.smoke else 1)
    summary = summarize(rows, seed=args.seed)
    summary['labels'] = {name: (condition_in_room(name, args.rt60).label if name in CONDITIONS
                                else name) for name in dict.fromkeys(r['condition'] for r in rows)}
    summary['mode'] = mode
    summary['paper'] = PAPER
    if args.from_trials is None:
        write_csv(out_dir / 'trials.csv', rows)
    write_json(out_dir / 'summary.json', summary)
    figure = plot(summary, out_dir / 'listening_angle.png')
    print_summary(summary)
    print(f'\nwrote {out_dir / "trials.csv"}, {out_dir / "summary.json"}, {figure}')
    return 0 if all(math.isfinite(r['ser_best_louder'])
                    for r in summary['results'].values()) else 1
