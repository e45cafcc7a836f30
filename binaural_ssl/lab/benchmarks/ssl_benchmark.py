"""
The SSL benchmark: the biomimetic Localizer against GCC-PHAT, SRP-PHAT and NormMUSIC.

Usage: ``binaural-ssl benchmark ssl [--quick | --full] [--model PATH] [--conditions ...]``.

An evaluation set is rendered by the simulator with voices and sentences the model was not
trained on (read from the model file's metadata): the 13 paper angles (azimuth -90..90 in
15-degree steps), off-grid frontal angles and rear talkers, in three conditions (Soundman-like,
iCub-like, hard; see ``binaural_ssl.lab.experiments.common.CONDITIONS``). Every method sees the
same audio cut into the same windows as the Localizer. Only windows that hold speech (from the
dry source's energy, within ``SPEECH_WINDOW_DB`` of the utterance's loudest window) are
scored; a speech window a method leaves without an estimate counts as wrong for accuracy.

Printed per condition and method: 15-degree-bin accuracy on the 13 angles (``|error| < 7.5``
deg) and on all frontal angles, mean absolute error (MAE) over frontal talkers, MAE within 30
and within 40 deg of the nose, MAE of the off-grid talkers within 40 deg of the nose (the
sub-bin resolution target; the quick set has 5 such angles, the full set 7), the front/back
confusion rate on rear talkers (the estimate lands in the front half-plane; "flagged" = the
method said it could not tell), coverage, and compute cost: real-time factor (CPU seconds of
this process per second of audio, with torch on one thread, i.e. on one core) and
milliseconds per window. Results go to
``out/benchmarks/ssl/<mode>/`` (windows.csv, summary.csv, summary.json).
"""

import argparse
from dataclasses import dataclass, field, fields, replace
import math
from pathlib import Path
import sys
import time

from binaural_ssl.angles import angular_difference_deg, mirror_front_back_deg, PAPER_AZIMUTHS_DEG
from binaural_ssl.audio import resample
from binaural_ssl.errors import AuditionError, ModelError, ParameterError
from binaural_ssl.lab.experiments.common import (
    CONDITIONS, EXTRA_CONDITIONS, model_training_material, OUT_DIR, Progress, write_csv,
    write_json)
import numpy as np
import numpy.typing as npt

OFF_GRID_QUICK_DEG = (-67.0, -37.0, -8.0, 4.0, 23.0, 37.0, 52.0)
OFF_GRID_FULL_DEG = (-83.0, -67.0, -52.0, -37.0, -23.0, -8.0, 4.0, 11.0, 23.0, 37.0, 52.0,
                     67.0, 83.0)
REAR_QUICK_DEG = (135.0, -150.0)
REAR_FULL_DEG = (105.0, 120.0, 135.0, 150.0, 165.0, -105.0, -120.0, -135.0, -150.0, -165.0)
BIN_HALF_WIDTH_DEG = 7.5
SPEECH_WINDOW_DB = 10.0
"""A window holds speech when its dry-source energy is within this many dB of the loudest
window of the utterance (onsets and tails weaker than that are not scored)."""
LEAD_S = 1.0
"""Silence before each utterance: the stream starts with room and fan noise only, as a live
stream does, so that activity gates can learn the noise floor (those windows are not scored)."""
CHUNK_FRAMES = 1024
"""The Localizer is fed in chunks of this size, as the node receives /audio/stereo."""
BENCHMARK_CONDITIONS = {**CONDITIONS, **EXTRA_CONDITIONS}
"""What ``--conditions`` may name: the three conditions (the default), the ablations and the
unseen rooms."""


@dataclass
class Method:
    """A localization method under test: a name, a runner and its accumulated CPU time."""

    name: str
    run: object
    cpu_s: float = 0.0
    audio_s: float = 0.0
    windows: int = 0
    note: str = ''


@dataclass
class Trial:
    """One rendered utterance at one azimuth in one condition."""

    condition: str
    kind: str
    azimuth_deg: float
    text: str
    voice: str
    audio: npt.NDArray[np.float32]
    speech_windows: dict = field(default_factory=dict)


# ---------------------------------------------------------------- methods

def _localizer_runner(localizer):
    """Wrap a streaming Localizer: feed chunks, flush, return {window end frame: estimate}."""
    rate = localizer.sample_rate_hz

    def run(audio):
        localizer.reset()
        estimates = []
        for start in range(0, audio.shape[0], CHUNK_FRAMES):
            estimates.extend(localizer.process(audio[start:start + CHUNK_FRAMES]))
        estimates.extend(localizer.flush() or [])
        out = {}
        for est in estimates:
            active = bool(getattr(est, 'active', True))
            azimuth = float(est.azimuth_deg) if active else float('nan')
            out[int(round(est.t_end_s * rate))] = (
                azimuth, active, bool(getattr(est, 'front_back_ambiguous', False)))
        return out
    return run


def _baseline_runner(baseline):
    rate = baseline.sample_rate_hz

    def run(audio):
        return {int(round(e.t_end_s * rate)): (e.azimuth_deg, e.active, False)
                for e in baseline.localize(audio)}
    return run


def _localizer_variants(model_path, notes: list[str], config_overrides: dict | None = None):
    """Build the Localizer with and without the MLP (and regression head) and tracking."""
    from binaural_ssl.localization import Localizer, LocalizerConfig

    names = {f.name for f in fields(LocalizerConfig)}
    base = Localizer.from_file(model_path)
    config = replace(base.config, **(config_overrides or {}))
    if config_overrides:
        notes.append('every bio variant with ' + ', '.join(
            f'{k}={v!r}' for k, v in config_overrides.items()))
    variants = [('bio (MLP)', {'tracking': False}), ('bio (MLP) + tracking', {'tracking': True})]
    if 'use_regression' in names and getattr(base.model, 'regression', None) is not None:
        variants.insert(1, ('bio (MLP, no regression head)',
                            {'tracking': False, 'use_regression': False}))
    mlp_key = next((k for k in ('use_mlp', 'mlp') if k in names), None)
    if mlp_key is not None:
        variants += [('bio (no MLP)', {'tracking': False, mlp_key: False}),
                     ('bio (no MLP) + tracking', {'tracking': True, mlp_key: False})]
    else:
        notes.append('LocalizerConfig has no MLP switch: the no-MLP variant is not measured')
    methods = []
    for name, overrides in variants:
        overrides = {k: v for k, v in overrides.items() if k in names}
        localizer = Localizer.from_file(model_path, config=replace(config, **overrides))
        methods.append(Method(name, _localizer_runner(localizer)))
    return base, methods


def _baseline_methods(head, localizer, names):
    from binaural_ssl.lab.baselines import BaselineConfig, make_baseline

    config = BaselineConfig(sample_rate_hz=localizer.sample_rate_hz,
                            window_s=localizer.config.window_s, hop_s=localizer.config.hop_s)
    rng = np.random.default_rng(0)
    out = []
    for name in names:
        kwargs = {'rng': rng} if name == 'gcc_phat' else {}
        baseline = make_baseline(name, head=head, config=config, **kwargs)
        out.append(Method(name.replace('_', '-').upper().replace('NORMMUSIC', 'NormMUSIC'),
                          _baseline_runner(baseline)))
    return out


# ---------------------------------------------------------------- material

def evaluation_material(n: int, *, exclude_voices: set[str], exclude_sentences: set[str],
                        rng: np.random.Generator, notes: list[str]):
    """
    Choose ``n`` (text, voice, mono, rate) utterances held apart from the model's training.

    The simulator's evaluation split (``tts.EVAL_VOICES`` and the held-out sentences of
    ``tts.sentence_split``) minus anything the model's metadata lists as training material;
    shipped utterances come first (no TTS needed), the rest is synthesized (cached).
    """
    from binaural_ssl.domain import load_domain
    from binaural_ssl.lab.sim import tts

    voices = [v for v in tts.EVAL_VOICES if v not in exclude_voices]
    if not voices:
        raise ParameterError('every evaluation voice was used in training (model metadata)')
    _, held_out = tts.sentence_split(load_domain())
    sentences = [s for s in held_out if s not in exclude_sentences]
    if not sentences:
        raise ParameterError("no domain sentence is held apart from the model's training")
    allowed = set(sentences)
    shipped = [u for u in tts.shipped_utterances()
               if u.voice in voices and u.text in allowed]
    order = rng.permutation(len(shipped))
    material = [(shipped[i].text, shipped[i].voice) + tuple(tts.load_utterance(shipped[i]))
                for i in order[:n]]
    sentence_order = rng.permutation(len(sentences))
    k = 0
    while len(material) < n:
        text = sentences[int(sentence_order[k % len(sentences)])]
        voice = voices[k % len(voices)]
        k += 1
        if any(m[0] == text and m[1] == voice for m in material):
            continue
        material.extend(tts.corpus_audio([text], [voice]))
    used = sorted({m[1] for m in material})
    notes.append(f'evaluation material: {len(material)} utterance(s) by {", ".join(used)} '
                 f'(eval voices, held-out sentences; none in the training list of the model)')
    return material


def speech_windows(mono: npt.NDArray, *, source_rate_hz: int, sample_rate_hz: int,
                   n_frames: int, window_frames: int, hop_frames: int) -> dict[int, bool]:
    """
    Mark which analysis windows hold speech, from the dry source's energy.

    Returns ``{window end frame: holds speech}`` for every complete window of ``n_frames``.
    """
    dry = resample(np.asarray(mono, np.float32)[:, None], from_rate_hz=source_rate_hz,
                   to_rate_hz=sample_rate_hz)[:, 0]
    ends = list(range(window_frames, n_frames + 1, hop_frames))
    energy = np.array([np.sum(np.square(dry[max(0, e - window_frames):e], dtype=np.float64))
                       for e in ends])
    if not energy.size or energy.max() <= 0.0:
        return dict.fromkeys(ends, False)
    level_db = 10.0 * np.log10(np.maximum(energy, 1e-30) / energy.max())
    return {e: bool(db > -SPEECH_WINDOW_DB) for e, db in zip(ends, level_db)}


# ---------------------------------------------------------------- scoring

def score_rows(rows: list[dict]) -> dict:
    """
    Summarise per-window rows of one method in one condition.

    Each row has ``kind`` ('grid', 'offgrid' or 'rear'), ``truth_deg``, ``estimate_deg``
    (NaN when none) and ``flagged`` (the method said front and back are ambiguous).

    Returns
    -------
    dict
        ``acc_grid`` and ``acc_front`` (fraction of speech windows within the truth's
        15-degree bin, misses wrong), ``mae_front``, ``mae_30``, ``mae_40``,
        ``mae_40_offgrid`` (deg, over windows with an estimate; the last over off-grid
        talkers only, ``n_40_offgrid`` of them), ``offgrid_bias_40`` (the mean signed error
        of each off-grid angle within 40 deg, ``{angle: deg}``: a bias that every utterance at
        that angle shares is the room's, not the window's), ``fb_confusion`` and ``fb_flagged``
        (fraction of rear windows with an estimate), ``coverage`` and the window counts.

    """
    def pick(predicate):
        return [r for r in rows if predicate(r)]

    def accuracy(subset):
        if not subset:
            return float('nan')
        hits = [math.isfinite(r['estimate_deg'])
                and abs(angular_difference_deg(r['estimate_deg'], r['truth_deg']))
                < BIN_HALF_WIDTH_DEG for r in subset]
        return float(np.mean(hits))

    def errors(subset):
        return np.array([angular_difference_deg(r['estimate_deg'], r['truth_deg'])
                         for r in subset if math.isfinite(r['estimate_deg'])])

    def mae(subset):
        e = errors(subset)
        return float(np.mean(np.abs(e))) if e.size else float('nan')

    def bias(subset):
        e = errors(subset)
        return float(np.mean(e)) if e.size else float('nan')

    front = pick(lambda r: r['kind'] in ('grid', 'offgrid'))
    off40 = pick(lambda r: r['kind'] == 'offgrid' and abs(r['truth_deg']) <= 40.0)
    rear = pick(lambda r: r['kind'] == 'rear' and math.isfinite(r['estimate_deg']))
    rear_all = pick(lambda r: r['kind'] == 'rear')
    return {
        'acc_grid': accuracy(pick(lambda r: r['kind'] == 'grid')),
        'acc_front': accuracy(front),
        'mae_front': mae(front),
        'mae_30': mae([r for r in front if abs(r['truth_deg']) <= 30.0]),
        'mae_40': mae([r for r in front if abs(r['truth_deg']) <= 40.0]),
        'mae_40_offgrid': mae(off40),
        'n_40_offgrid': sum(math.isfinite(r['estimate_deg']) for r in off40),
        'offgrid_bias_40': {angle: bias([r for r in off40 if r['truth_deg'] == angle])
                            for angle in sorted({r['truth_deg'] for r in off40})},
        'fb_confusion': (float(np.mean([abs(r['estimate_deg']) < 90.0 for r in rear]))
                         if rear else float('nan')),
        'fb_flagged': (float(np.mean([bool(r['flagged']) for r in rear]))
                       if rear else float('nan')),
        'rear_mae_folded': (float(np.mean([
            min(abs(angular_difference_deg(r['estimate_deg'], r['truth_deg'])),
                abs(angular_difference_deg(r['estimate_deg'],
                                           mirror_front_back_deg(r['truth_deg']))))
            for r in rear])) if rear else float('nan')),
        'coverage': (float(np.mean([math.isfinite(r['estimate_deg']) for r in rows]))
                     if rows else float('nan')),
        'n_front': len(front),
        'n_rear': len(rear_all),
    }


# ---------------------------------------------------------------- running

def _render_trials(condition, material, angle_sets, *, per_angle, head, sample_rate_hz,
                   window_frames, hop_frames, seed):
    """Yield a Trial per angle and utterance, rotating through the material pool."""
    from binaural_ssl.lab.sim.render import render_source

    for k_index, (kind, angles) in enumerate(angle_sets):
        for a_index, azimuth in enumerate(angles):
            for u_index in range(per_angle):
                text, voice, mono, rate = material[
                    (a_index * per_angle + u_index + k_index) % len(material)]
                mono = np.concatenate([np.zeros(int(LEAD_S * rate), np.float32),
                                       np.asarray(mono, np.float32)])
                rng = np.random.default_rng([seed, k_index, a_index, u_index])
                audio = render_source(
                    mono, source_rate_hz=rate, azimuth_deg=float(azimuth),
                    sample_rate_hz=sample_rate_hz, head=head, room=condition.room(),
                    speech_db_spl=condition.speech_db_spl,
                    ego_noise_db_spl=condition.ego_noise_db_spl, rng=rng)
                trial = Trial(condition.name, kind, float(azimuth), text, voice, audio)
                trial.speech_windows = speech_windows(
                    mono, source_rate_hz=rate, sample_rate_hz=sample_rate_hz,
                    n_frames=audio.shape[0], window_frames=window_frames,
                    hop_frames=hop_frames)
                yield trial


def run_benchmark(*, quick: bool, conditions: list[str], model_path: str | None,
                  baselines: list[str], seed: int, out_dir: Path,
                  utterances: int | None = None, config_overrides: dict | None = None) -> dict:
    """
    Run the benchmark and return ``{'summary': [...], 'notes': [...]}`` (also written out).

    Parameters
    ----------
    quick : bool
        Few angles and utterances (a few minutes) instead of the full set.
    conditions : list of str
        Keys of ``BENCHMARK_CONDITIONS``.
    model_path : str or None
        SSL model file (None = the shipped default).
    baselines : list of str
        Baseline registry names to compare.
    seed : int
        Seed of the material choice and every rendering.
    out_dir : Path
        Where windows.csv, summary.csv and summary.json go.
    utterances : int, optional
        Utterances per angle (default 1 quick, 3 full).
    config_overrides : dict, optional
        ``LocalizerConfig`` fields set in every bio variant (e.g. ``channel_snr_db``).

    """
    import torch

    from binaural_ssl.lab.sim.head import load_head

    torch.set_num_threads(1)
    notes: list[str] = []
    localizer, methods = _localizer_variants(model_path, notes, config_overrides)
    meta = getattr(localizer, 'metadata', None) or getattr(
        getattr(localizer, 'model', None), 'metadata', None)
    exclude_voices, exclude_sentences = model_training_material(meta)
    if not exclude_voices and not exclude_sentences:
        notes.append('the model metadata lists no training voices or sentences: '
                     'held-out material could not be checked')
    head_name = str(meta.get('head') or 'kemar') if isinstance(meta, dict) else 'kemar'
    try:
        head = load_head(head_name)
    except AuditionError as exc:
        notes.append(f'the model was trained on head {head_name!r}, which cannot be loaded '
                     f'here ({exc}); rendering with KEMAR instead')
        head = load_head('kemar')
    methods += _baseline_methods(head, localizer, baselines)
    rate = localizer.sample_rate_hz
    window_frames = int(round(localizer.config.window_s * rate))
    hop_frames = int(round(localizer.config.hop_s * rate))
    n_utts = utterances or (1 if quick else 3)
    material = evaluation_material(
        4 * n_utts, exclude_voices=exclude_voices, exclude_sentences=exclude_sentences,
        rng=np.random.default_rng(seed), notes=notes)
    angle_sets = [('grid', tuple(PAPER_AZIMUTHS_DEG.tolist())),
                  ('offgrid', OFF_GRID_QUICK_DEG if quick else OFF_GRID_FULL_DEG),
                  ('rear', REAR_QUICK_DEG if quick else REAR_FULL_DEG)]
    n_trials = len(conditions) * sum(len(a) for _, a in angle_sets) * n_utts
    progress = Progress(n_trials, 'benchmark ssl')
    window_rows: list[dict] = []
    summary: list[dict] = []
    for cname in conditions:
        condition = BENCHMARK_CONDITIONS[cname]
        for method in methods:
            method.cpu_s = method.audio_s = 0.0
            method.windows = 0
        per_method: dict[str, list[dict]] = {m.name: [] for m in methods}
        trials = _render_trials(condition, material, angle_sets, per_angle=n_utts, head=head,
                                sample_rate_hz=rate, window_frames=window_frames,
                                hop_frames=hop_frames, seed=seed)
        for trial in trials:
            for method in methods:
                start = time.process_time()
                estimates = method.run(trial.audio)
                method.cpu_s += time.process_time() - start
                method.audio_s += trial.audio.shape[0] / rate
                method.windows += len(estimates)
                for end, is_speech in trial.speech_windows.items():
                    if not is_speech:
                        continue
                    azimuth, active, flagged = estimates.get(end, (float('nan'), False, False))
                    row = {'condition': cname, 'method': method.name, 'kind': trial.kind,
                           'truth_deg': trial.azimuth_deg, 'voice': trial.voice,
                           't_end_s': end / rate,
                           'estimate_deg': azimuth if active else float('nan'),
                           'flagged': flagged}
                    per_method[method.name].append(row)
                    window_rows.append(row)
            progress.step(f'{cname} {trial.kind} {trial.azimuth_deg:+.0f} deg')
        for method in methods:
            scores = score_rows(per_method[method.name])
            scores.update({
                'condition': cname, 'method': method.name,
                'rtf': method.cpu_s / max(method.audio_s, 1e-9),
                'ms_per_window': 1000.0 * method.cpu_s / max(method.windows, 1)})
            summary.append(scores)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_csv(out_dir / 'windows.csv', window_rows)
    write_csv(out_dir / 'summary.csv', summary)
    result = {'mode': 'quick' if quick else 'full', 'sample_rate_hz': rate,
              'window_s': localizer.config.window_s, 'hop_s': localizer.config.hop_s,
              'utterances_per_angle': n_utts, 'material_pool': len(material),
              'conditions': conditions,
              'summary': summary, 'notes': notes}
    write_json(out_dir / 'summary.json', result)
    return result


def format_table(result: dict) -> str:
    """Render the summary as one Markdown table per condition."""
    def pct(x):
        return '-' if not math.isfinite(x) else f'{100 * x:.1f}'

    def deg(x):
        return '-' if not math.isfinite(x) else f'{x:.2f}'

    lines = []
    for cname in result['conditions']:
        lines += ['', f'### {BENCHMARK_CONDITIONS[cname].label}', '',
                  '| method | acc 13 angles % | acc all front % | MAE deg | MAE <=30 deg | '
                  'MAE <=40 deg | MAE off-grid <=40 deg (windows) | F/B confusion % (flagged %) | '
                  'coverage % | RTF | ms/window |',
                  '|---|---|---|---|---|---|---|---|---|---|---|']
        for s in result['summary']:
            if s['condition'] != cname:
                continue
            lines.append(
                f"| {s['method']} | {pct(s['acc_grid'])} | {pct(s['acc_front'])} | "
                f"{deg(s['mae_front'])} | {deg(s['mae_30'])} | {deg(s['mae_40'])} | "
                f"{deg(s['mae_40_offgrid'])} ({s['n_40_offgrid']}) | "
                f"{pct(s['fb_confusion'])} ({pct(s['fb_flagged'])}) | {pct(s['coverage'])} | "
                f"{s['rtf']:.4f} | {s['ms_per_window']:.2f} |")
        lines += ['', 'Mean signed error (deg) of each off-grid angle within 40 deg:']
        lines += [f"- {s['method']}: " + ', '.join(
            f'{angle:+.0f}: {deg(b)}' for angle, b in s['offgrid_bias_40'].items())
            for s in result['summary'] if s['condition'] == cname and s['offgrid_bias_40']]
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    """Parse the arguments, run the benchmark and print the tables."""
    parser = argparse.ArgumentParser(
        prog='binaural-ssl benchmark ssl',
        description='Biomimetic SSL against GCC-PHAT, SRP-PHAT and NormMUSIC on simulated audio.')
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument('--quick', action='store_true', default=True,
                      help='13 + 7 off-grid + 2 rear angles, 1 utterance each (default)')
    mode.add_argument('--full', action='store_true',
                      help='13 + 13 off-grid + 10 rear angles, 3 utterances each')
    parser.add_argument('--conditions', nargs='+', default=list(CONDITIONS),
                        choices=list(BENCHMARK_CONDITIONS),
                        help=f'acoustic conditions (default: {" ".join(CONDITIONS)}; '
                        'icub-room and icub-fan take iCub-like apart; *-room-b and '
                        'icub-room-c are rooms the model was not trained in)')
    parser.add_argument('--model', default=None, help='SSL model file (default: shipped)')
    parser.add_argument('--baselines', nargs='*', default=['gcc_phat', 'srp_phat', 'normmusic'],
                        choices=['gcc_phat', 'srp_phat', 'normmusic'])
    parser.add_argument('--utterances', type=int, default=None,
                        help='utterances per angle (default 1 quick, 3 full)')
    parser.add_argument('--seed', type=int, default=2018)
    parser.add_argument('--channel-snr-db', type=float, default=None,
                        help='LocalizerConfig.channel_snr_db of every bio variant (per-channel '
                        'SNR masking; default: the config default)')
    parser.add_argument('--out', type=Path, default=None,
                        help='output folder (default out/benchmarks/ssl/<mode>)')
    args = parser.parse_args(argv)
    quick = not args.full
    if args.utterances is not None and not 1 <= args.utterances <= 50:
        raise ParameterError(f'--utterances must be between 1 and 50, got {args.utterances}')
    out_dir = args.out or OUT_DIR / 'benchmarks' / 'ssl' / ('quick' if quick else 'full')
    try:
        result = run_benchmark(quick=quick, conditions=args.conditions, model_path=args.model,
                               baselines=args.baselines, seed=args.seed, out_dir=out_dir,
                               utterances=args.utterances,
                               config_overrides=(None if args.channel_snr_db is None else
                                                 {'channel_snr_db': args.channel_snr_db}))
    except ImportError as exc:
        raise ModelError(f'a dependency of the benchmark is missing: {exc}') from None
    print(f"SSL benchmark ({result['mode']} mode): {result['sample_rate_hz']} Hz, window "
          f"{result['window_s']} s, hop {result['hop_s']} s, "
          f"{result['utterances_per_angle']} utterance(s) per angle")
    print(format_table(result))
    for note in result['notes']:
        print(f'note: {note}')
    print(f'wrote {out_dir}/windows.csv, summary.csv, summary.json')
    return 0


if __name__ == '__main__':
    sys.exit(main())
