"""
The optimal listening angle (Sec. IV-A, Figs. 8 and 9).

The domain corpus is presented from the 13 loudspeakers (theta 0..180 deg, 1.6 m) to a fixed
head facing theta_neck = 90 deg, with several repetitions (a different voice and noise seed
each), for a Soundman-like head (no ego noise, speech 60 dB SPL) and an iCub-like head (fan
ego noise 60 dB SPL, speech 80 dB SPL). Each rendered utterance is recognized by the speech
pipeline (pocketsphinx N-best + DOCKS) from the left ear (LCh), the right ear (RCh), their
average (LRCh, the paper's downmix) and the louder ear (the package's default policy).

Measured per angle and channel: the sentence error rate (SER: utterances not recognized as
the sentence spoken over all utterances; DOCKS always answers the closest domain sentence as
in the paper unless ``--reject-threshold`` is below 1, then rejections count as errors)
and the mean phoneme Levenshtein distance between the recognizer's N-best hypotheses
(closest one) and the ground-truth sentence (Fig. 9's continuous measure; 0 only for a
perfect transcript). Reported: delta_best (the loudspeaker angle, and the head-relative
offset, where the louder ear's SER is lowest), the SER ratio louder / average at that angle
(the paper: about half), and the listening offset to put in ``config/head_controller_node.yaml``.

``--recordings DIR`` runs the same analysis on a lab's recordings of its own head: a folder
of stereo wavs and a ``manifest.csv`` with columns ``file``, ``theta_deg`` (loudspeaker angle,
0 = right ear, 90 = front; or ``azimuth_deg``), ``sentence`` and optionally ``condition`` and
``repetition``.
"""

import argparse
from dataclasses import dataclass, replace
import math
from pathlib import Path

from binaural_ssl.angles import azimuth_to_theta_deg, PAPER_THETAS_DEG, theta_to_azimuth_deg
from binaural_ssl.domain import load_domain, normalize_sentence
from binaural_ssl.errors import DataFormatError, ParameterError
from binaural_ssl.lab.experiments.common import (
    condition_in_room, CONDITIONS, OUT_DIR, Progress, read_manifest, save_figure, write_csv,
    write_json)
import numpy as np

CHANNELS = ('left', 'right', 'mix', 'louder')
CHANNEL_LABELS = {'left': 'LCh (left ear)', 'right': 'RCh (right ear)',
                  'mix': 'LRCh (average)', 'louder': 'louder ear'}
PAD_S = 0.5
"""Silence before and after each utterance (the noise floor of the louder-ear policy)."""
PAPER = {'delta_best_deg': (45.0, 150.0), 'ser_ratio_louder_over_average': 0.5}


@dataclass(frozen=True)
class Plan:
    """What one run covers."""

    conditions: tuple[str, ...]
    thetas_deg: tuple[float, ...]
    sentences: int
    repetitions: int
    quick: bool


def make_plan(*, quick: bool, smoke: bool = False, conditions=None, sentences=None,
              repetitions=None) -> Plan:
    """Return the default plan of a mode, overridden by explicit values."""
    if smoke:
        base = Plan(('soundman',), (30.0, 90.0, 150.0), 1, 1, True)
    elif quick:
        base = Plan(('soundman', 'icub'), tuple(PAPER_THETAS_DEG.tolist()), 2, 2, True)
    else:
        base = Plan(('soundman', 'icub'), tuple(PAPER_THETAS_DEG.tolist()), 25, 3, False)
    plan = Plan(tuple(conditions or base.conditions), base.thetas_deg,
                int(sentences or base.sentences), int(repetitions or base.repetitions),
                base.quick)
    if not 1 <= plan.sentences <= 1000:
        raise ParameterError(f'--sentences must be between 1 and 1000, got {plan.sentences}')
    if not 1 <= plan.repetitions <= 20:
        raise ParameterError(f'--repetitions must be between 1 and 20, got {plan.repetitions}')
    for name in plan.conditions:
        if name not in CONDITIONS:
            raise ParameterError(
                f'unknown condition {name!r}; choose from {", ".join(CONDITIONS)}')
    return plan


class Recognizer:
    """The speech pipeline once per channel policy, sharing one recognizer engine."""

    def __init__(self, domain: list[str], *, reject_threshold: float = 1.0) -> None:
        from binaural_ssl.speech.pipeline import SpeechConfig, SpeechPipeline

        # The paper's DOCKS on the paper's kind of recognizer (pocketsphinx's general-LM
        # N-best) only, the closest sentence wins (no grammar or phone hypothesis, no
        # verification decode), so the SER by angle measures what the ear hears.
        paper = SpeechConfig(reject_threshold=reject_threshold, grammar_hypothesis=False,
                             phone_hypothesis=False, min_gap=None)
        self.left = SpeechPipeline(domain, replace(paper, channel='left'),
                                   engine='pocketsphinx')
        self.pipelines = {'left': self.left}
        for channel in ('right', 'mix'):
            self.pipelines[channel] = SpeechPipeline(domain, replace(paper, channel=channel),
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
                'channel': channel, 'ear_used': result.channel,
                'recognized': result.sentence or '', 'correct': result.sentence == truth,
                'rejected': result.sentence is None, 'phoneme_distance': distance,
                'normalized_distance': distance / truth_phones,
                'best_hypothesis': hyps[0] if hyps else ''})
        return rows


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


def simulate(plan: Plan, *, seed: int, reject_threshold: float = 1.0,
             rt60_s: float | None = None) -> list[dict]:
    """Render and recognize every trial of ``plan``; return the per-trial rows."""
    from binaural_ssl.lab.sim.head import load_head
    from binaural_ssl.lab.sim.render import render_source

    recognizer = Recognizer(load_domain(), reject_threshold=reject_threshold)
    head = load_head('kemar')
    material = list(_material(plan, seed))
    progress = Progress(len(plan.conditions) * len(material) * len(plan.thetas_deg),
                        'listening-angle')
    rows = []
    for c_index, cname in enumerate(plan.conditions):
        condition = condition_in_room(cname, rt60_s)
        for m_index, (rep, voice, sentence, mono, rate) in enumerate(material):
            pad = np.zeros(int(PAD_S * rate), dtype=np.float32)
            padded = np.concatenate([pad, np.asarray(mono, np.float32), pad])
            for t_index, theta in enumerate(plan.thetas_deg):
                rng = np.random.default_rng([seed, c_index, m_index, t_index])
                audio = render_source(
                    padded, source_rate_hz=rate, azimuth_deg=theta_to_azimuth_deg(theta),
                    head=head, room=condition.room(), speech_db_spl=condition.speech_db_spl,
                    ego_noise_db_spl=condition.ego_noise_db_spl, rng=rng)
                for row in recognizer.recognize_all(audio, sentence, sample_rate_hz=16000):
                    rows.append({'condition': cname, 'repetition': rep, 'voice': voice,
                                 'theta_lspk_deg': theta, 'theta_neck_deg': 90.0,
                                 'delta_diff_deg': theta - 90.0, 'sentence': sentence, **row})
                progress.step(f'{cname} theta={theta:.0f}')
    return rows


def from_recordings(folder: Path, *, reject_threshold: float = 1.0) -> list[dict]:
    """Recognize a lab's recordings (see the module docstring for the manifest)."""
    from binaural_ssl.audio import read_stereo_wav

    entries = read_manifest(folder, ('sentence',))
    recognizer = Recognizer(load_domain(), reject_threshold=reject_threshold)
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
        for row in recognizer.recognize_all(audio, sentence, sample_rate_hz=rate):
            rows.append({'condition': entry.get('condition') or 'recorded',
                         'repetition': int(entry.get('repetition') or 0), 'voice': '',
                         'theta_lspk_deg': theta, 'theta_neck_deg': 90.0,
                         'delta_diff_deg': theta - 90.0, 'sentence': sentence, **row})
        progress.step(entry['file'])
    return rows


def summarize(rows: list[dict]) -> dict:
    """
    Reduce trial rows to curves by condition, channel and angle, plus delta_best.

    For each (condition, channel, theta): SER mean and standard deviation over repetitions,
    mean phoneme distance and its standard deviation over repetitions. delta_best is the
    angle with the lowest louder-ear SER (ties broken by the lower mean distance, then by
    angle order); the listening offset is the head-relative offset |theta - 90| with the
    lowest louder-ear SER averaged over both sides.
    """
    out = {'conditions': {}}
    for cname in dict.fromkeys(r['condition'] for r in rows):
        crow = [r for r in rows if r['condition'] == cname]
        thetas = sorted({float(r['theta_lspk_deg']) for r in crow})
        reps = sorted({int(r['repetition']) for r in crow})
        curves = {}
        for channel in CHANNELS:
            ser_mean, ser_std, dist_mean, dist_std, counts = [], [], [], [], []
            for theta in thetas:
                sel = [r for r in crow if r['channel'] == channel
                       and float(r['theta_lspk_deg']) == theta]
                per_rep_ser = [1.0 - np.mean([bool(r['correct']) for r in sel
                                              if int(r['repetition']) == rep])
                               for rep in reps if any(int(r['repetition']) == rep for r in sel)]
                per_rep_dist = [np.mean([float(r['phoneme_distance']) for r in sel
                                         if int(r['repetition']) == rep])
                                for rep in reps if any(int(r['repetition']) == rep for r in sel)]
                ser_mean.append(float(np.mean(per_rep_ser)))
                ser_std.append(float(np.std(per_rep_ser)))
                dist_mean.append(float(np.mean(per_rep_dist)))
                dist_std.append(float(np.std(per_rep_dist)))
                counts.append(len(sel))
            curves[channel] = {'ser': ser_mean, 'ser_std': ser_std, 'distance': dist_mean,
                               'distance_std': dist_std, 'n': counts}
        louder = curves['louder']
        best = min(range(len(thetas)), key=lambda i: (louder['ser'][i], louder['distance'][i]))
        best_theta = thetas[best]
        mix_ser = curves['mix']['ser'][best]
        ratio = louder['ser'][best] / mix_ser if mix_ser > 0 else float('nan')
        offsets = {}
        for i, theta in enumerate(thetas):
            offsets.setdefault(abs(theta - 90.0), []).append(i)
        folded = {off: (float(np.mean([louder['ser'][i] for i in idx])),
                        float(np.mean([louder['distance'][i] for i in idx])))
                  for off, idx in offsets.items()}
        best_offset = min(folded, key=lambda off: folded[off])
        out['conditions'][cname] = {
            'thetas_deg': thetas, 'curves': curves, 'repetitions': len(reps),
            'utterances_per_angle': int(len(crow) / max(len(thetas), 1) / len(CHANNELS)),
            'delta_best_theta_deg': best_theta,
            'delta_best_offset_deg': abs(best_theta - 90.0),
            'ser_best_louder': louder['ser'][best], 'ser_best_mix': mix_ser,
            'ser_ratio_louder_over_average': ratio,
            'min_ser': {c: float(min(curves[c]['ser'])) for c in CHANNELS},
            'listening_offset_deg': float(best_offset),
            'folded_louder_ser_by_offset': {f'{k:g}': v[0] for k, v in sorted(folded.items())},
        }
    return out


def plot(summary: dict, path: Path) -> Path:
    """Draw Figs. 8 and 9 side by side: SER and phoneme distance by angle, per head."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    names = list(summary['conditions'])
    fig, axes = plt.subplots(2, len(names), figsize=(6.0 * len(names), 8.0), squeeze=False)
    styles = {'left': ('tab:blue', 'o-'), 'right': ('tab:red', 's-'),
              'mix': ('tab:gray', '^--'), 'louder': ('tab:green', 'D-')}
    for col, cname in enumerate(names):
        cond = summary['conditions'][cname]
        thetas = cond['thetas_deg']
        label = summary.get('labels', {}).get(cname, cname)
        for row, (key, ylabel) in enumerate((('ser', 'sentence error rate (%)'),
                                             ('distance', 'phoneme Levenshtein distance'))):
            ax = axes[row][col]
            for channel in CHANNELS:
                curve = cond['curves'][channel]
                scale = 100.0 if key == 'ser' else 1.0
                color, fmt = styles[channel]
                ax.errorbar(thetas, np.asarray(curve[key]) * scale,
                            yerr=np.asarray(curve[key + '_std']) * scale, fmt=fmt, color=color,
                            capsize=3, label=CHANNEL_LABELS[channel], markersize=4)
            ax.set_xlabel('loudspeaker angle theta_lspk (deg; 0 = right ear, 90 = front)')
            ax.set_ylabel(ylabel)
            ax.set_xticks(np.arange(0, 181, 15))
            ax.grid(alpha=0.3)
            fig_name = 'Fig. 8 analog' if key == 'ser' else 'Fig. 9 analog'
            ax.set_title(f'{fig_name}: {label}\n{cond["repetitions"]} repetition(s), '
                         f'{cond["utterances_per_angle"]} utterance(s) per angle', fontsize=9)
            ax.legend(fontsize=8)
    return save_figure(fig, path)


def print_summary(summary: dict) -> None:
    """Print delta_best, the SER ratio and the listening offset per condition."""
    for cname, cond in summary['conditions'].items():
        print(f'\n{summary.get("labels", {}).get(cname, cname)}: '
              f'{cond["repetitions"]} repetition(s), {cond["utterances_per_angle"]} '
              'utterance(s) per angle')
        print('  theta_lspk  ' + '  '.join(f'{c:>8s}' for c in CHANNELS) + '   (SER %)')
        for i, theta in enumerate(cond['thetas_deg']):
            print(f'  {theta:10.0f}  ' + '  '.join(
                f'{100 * cond["curves"][c]["ser"][i]:8.1f}' for c in CHANNELS))
        ratio = cond['ser_ratio_louder_over_average']
        ratio_text = (f'ratio {ratio:.2f}' if math.isfinite(ratio)
                      else 'ratio undefined (the average has 0 % SER there)')
        print(f'  delta_best: theta_lspk = {cond["delta_best_theta_deg"]:.0f} deg '
              f'({cond["delta_best_offset_deg"]:.0f} deg off the nose); louder-ear SER '
              f'{100 * cond["ser_best_louder"]:.1f} % vs average (LRCh) '
              f'{100 * cond["ser_best_mix"]:.1f} %: {ratio_text} '
              f'(paper: delta_best ~45 and ~150 deg, ratio about 0.5)')
        print('  lowest SER by channel: ' + ', '.join(
            f'{c} {100 * v:.1f} %' for c, v in cond['min_ser'].items()))
    offsets = [c['listening_offset_deg'] for c in summary['conditions'].values()]
    if offsets:
        print('\nListening offset for config/head_controller_node.yaml (louder-ear SER folded '
              'over both sides, mean over heads):')
        print(f'  listening_offset_deg: {float(np.mean(offsets)):.1f}')


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the experiment's options."""
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument('--quick', action='store_true',
                      help='13 angles x 2 sentences x 2 repetitions per head (default)')
    mode.add_argument('--full', action='store_true',
                      help='13 angles x 25 sentences x 3 repetitions per head')
    mode.add_argument('--smoke', action='store_true', help=argparse.SUPPRESS)
    parser.add_argument('--conditions', nargs='+', choices=list(CONDITIONS), default=None,
                        help='heads/conditions (default: soundman icub)')
    parser.add_argument('--sentences', type=int, default=None,
                        help='domain sentences per repetition')
    parser.add_argument('--repetitions', type=int, default=None,
                        help='repetitions (each with other voices and noise seeds)')
    parser.add_argument('--recordings', type=Path, default=None,
                        help='a folder of recordings of a real head with manifest.csv '
                             '(file, theta_deg, sentence[, condition, repetition])')
    parser.add_argument('--reject-threshold', type=float, default=1.0,
                        help='DOCKS rejection threshold (normalised phoneme distance); the '
                             "default 1.0 never rejects, as the paper's DOCKS")
    parser.add_argument('--rt60', type=float, default=0.25,
                        help="RT60 (s) of the one room both heads are in, as the paper's VR lab "
                             '(default 0.25; 0 = anechoic)')
    parser.add_argument('--seed', type=int, default=2018)
    parser.add_argument('--out', type=Path, default=OUT_DIR / 'experiments' / 'listening-angle')


def run(args: argparse.Namespace) -> int:
    """Run the experiment and write trials.csv, summary.json and the figure."""
    out_dir = Path(args.out)
    if args.recordings is not None:
        rows = from_recordings(args.recordings, reject_threshold=args.reject_threshold)
        mode = 'recordings'
    else:
        plan = make_plan(quick=not args.full, smoke=args.smoke, conditions=args.conditions,
                         sentences=args.sentences, repetitions=args.repetitions)
        mode = 'smoke' if args.smoke else ('quick' if plan.quick else 'full')
        print(f'listening-angle ({mode} mode): {len(plan.conditions)} head(s), '
              f'{len(plan.thetas_deg)} angles, {plan.sentences} sentence(s) x '
              f'{plan.repetitions} repetition(s), channels {", ".join(CHANNELS)}')
        rows = simulate(plan, seed=args.seed, reject_threshold=args.reject_threshold,
                        rt60_s=args.rt60)
    summary = summarize(rows)
    summary['labels'] = {name: (condition_in_room(name, args.rt60).label if name in CONDITIONS
                                else name) for name in summary['conditions']}
    summary['mode'] = mode
    summary['paper'] = PAPER
    write_csv(out_dir / 'trials.csv', rows)
    write_json(out_dir / 'summary.json', summary)
    figure = plot(summary, out_dir / 'listening_angle.png')
    print_summary(summary)
    print(f'\nwrote {out_dir / "trials.csv"}, {out_dir / "summary.json"}, {figure}')
    return 0 if all(math.isfinite(c['ser_best_louder'])
                    for c in summary['conditions'].values()) else 1
