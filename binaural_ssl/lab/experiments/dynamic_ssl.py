"""
Dynamic sound source localization in the closed loop (Sec. IV-B, Figs. 10 and 11).

The loop runs in-process on one simulated clock with the pure cores, not over DDS: the
simulator's ``StreamingRenderer`` renders the talker relative to the current head yaw, block
by block; the ``Localizer`` streams the blocks and yields one estimate per analysis window
(one SSL iteration); the ``HeadController`` (track mode) turns each estimate into a neck
target using the yaw at the window's time from a ``YawHistory``; the ``NeckSimulator`` moves
the head within its velocity and acceleration limits. It is the logic of ``ssl_node`` +
``head_controller_node`` + ``mock_neck_node`` without the transport.

Trials as in the paper: start neck angles theta_neck 45..135 deg (15-degree steps), every
loudspeaker theta_lspk 0..180 deg, compound sounds made of the domain's longest sentences (one
voice each) and rotated by two sentences per compound. Measured per SSL iteration: the
localization error |estimated - true head-relative azimuth| and the facing error |talker -
nose|; per trial the iterations until the head faces the talker within half a 15-degree bin
and stays there (converged), and the controller's own ``iterations_to_lock``. Figures: (a)
localization error by iteration per starting difference delta_start (dotted) and their mean
and standard deviation (solid); (b) the error accumulated over all iterations by angular
difference delta_diff.

A real head cannot be replayed from recordings in a closed loop (its audio depends on where
it turns), so ``--recordings`` is not supported here: run ``head_controller_node`` on the
robot instead and compare its log with this figure.
"""

import argparse
from dataclasses import dataclass
import math
from pathlib import Path
import warnings

from binaural_ssl.angles import angular_difference_deg, theta_to_azimuth_deg
from binaural_ssl.errors import ParameterError
from binaural_ssl.lab.experiments.common import (
    condition_in_room, CONDITIONS, OUT_DIR, Progress, save_figure, write_csv, write_json)
import numpy as np

BLOCK_FRAMES = 1024
"""Audio block of the simulated /audio/stereo stream (64 ms at 16 kHz)."""
JOINT_STATE_DT_S = 0.01
CONVERGED_DEG = 7.5
"""The head faces the talker when the nose is within half a 15-degree bin of it."""
PAUSE_S = 0.4
PAPER = {'iterations_to_converge_max': 3, 'compound_sounds': 12, 'compound_length_s': 106.0}


@dataclass(frozen=True)
class Plan:
    """What one run covers."""

    conditions: tuple[str, ...]
    necks_deg: tuple[float, ...]
    speakers_deg: tuple[float, ...]
    sentences: int
    compounds: int
    quick: bool


def make_plan(*, quick: bool, smoke: bool = False, conditions=None, sentences=None,
              compounds=None) -> Plan:
    """Return the default plan of a mode, overridden by explicit values."""
    all_necks = tuple(float(x) for x in range(45, 136, 15))
    all_speakers = tuple(float(x) for x in range(0, 181, 15))
    if smoke:
        base = Plan(('soundman',), (90.0,), (30.0, 90.0, 150.0), 2, 1, True)
    elif quick:
        base = Plan(('icub', 'soundman'), all_necks, all_speakers, 2, 1, True)
    else:
        base = Plan(('icub', 'soundman'), all_necks, all_speakers, 8, 4, False)
    plan = Plan(tuple(conditions or base.conditions), base.necks_deg, base.speakers_deg,
                int(sentences or base.sentences), int(compounds or base.compounds), base.quick)
    if not 1 <= plan.sentences <= 30:
        raise ParameterError(f'--sentences must be between 1 and 30, got {plan.sentences}')
    if not 1 <= plan.compounds <= 12:
        raise ParameterError(f'--compounds must be between 1 and 12, got {plan.compounds}')
    for name in plan.conditions:
        if name not in CONDITIONS:
            raise ParameterError(
                f'unknown condition {name!r}; choose from {", ".join(CONDITIONS)}')
    return plan


def compound_sounds(plan: Plan, *, sample_rate_hz: int, shipped_only: bool = False):
    """
    Return ``plan.compounds`` compound sounds ``(mono float32, [(start_s, end_s, text)])``.

    The longest of the domain's held-out sentences (``tts.sentence_split``), each by another
    evaluation voice (``tts.EVAL_VOICES``, not heard in the SSL model's training), are
    appended with short pauses; each next compound moves the last two sentences to the front
    (Sec. IV-B). ``shipped_only`` takes the longest shipped evaluation utterances instead (no
    TTS needed).
    """
    from binaural_ssl.audio import resample
    from binaural_ssl.domain import load_domain
    from binaural_ssl.lab.sim import tts

    if shipped_only:
        shipped = sorted((u for u in tts.shipped_utterances() if u.split == 'eval'),
                         key=lambda u: (-len(u.text), u.text, u.voice))
        items = [(u.text,) + tuple(tts.load_utterance(u)) for u in shipped[:plan.sentences]]
    else:
        _, held_out = tts.sentence_split(load_domain())
        longest = sorted(held_out, key=lambda s: (-len(s), s))[:plan.sentences]
        voices = list(tts.EVAL_VOICES)
        items = []
        for k, sentence in enumerate(longest):
            for text, _voice, mono, rate in tts.corpus_audio([sentence],
                                                             [voices[k % len(voices)]]):
                items.append((text, mono, rate))
    if not items:
        raise ParameterError('no utterance available for the compound sounds')
    clips = [(text, resample(np.asarray(mono, np.float32)[:, None], from_rate_hz=int(rate),
                             to_rate_hz=sample_rate_hz)[:, 0]) for text, mono, rate in items]
    pause = np.zeros(int(PAUSE_S * sample_rate_hz), np.float32)
    out = []
    for c in range(plan.compounds):
        shift = (2 * c) % len(clips)
        order = clips[len(clips) - shift:] + clips[:len(clips) - shift]
        pieces, segments, t = [], [], 0.0
        for text, clip in order:
            segments.append((t, t + clip.size / sample_rate_hz, text))
            pieces += [clip, pause]
            t += (clip.size + pause.size) / sample_rate_hz
        out.append((np.concatenate(pieces), segments))
    return out


class ClosedLoop:
    """
    One condition's loop: renderer, localizer, controller and neck on one clock.

    Parameters
    ----------
    condition : Condition
        Room, speech level and ego noise.
    localizer : Localizer
        The streaming SSL (reset before every trial).
    head : HeadModel
        The simulated head.
    seed : int
        Seed of the renderer's room tail and ego noise.

    """

    def __init__(self, condition, localizer, head, *, seed: int) -> None:
        self.condition = condition
        self.localizer = localizer
        self.head = head
        self.seed = seed

    def trial(self, mono, *, segments, theta_neck_deg: float, theta_lspk_deg: float,
              trial_index: int) -> tuple[list[dict], dict]:
        """
        Run one trial; return a row per SSL estimate and the trial's summary.

        Every active estimate gets a row; ``used`` says whether the controller acted on it
        (estimates made while the neck turned, superseded by a newer command, or rejected as
        outliers are dropped, with the reason in ``drop``). SSL iterations count the used
        estimates. The error of an estimate is measured against the talker's head-relative
        azimuth averaged over the estimate's window (the neck may move within it).
        """
        from binaural_ssl.control import HeadController, HeadControllerConfig
        from binaural_ssl.control.history import YawHistory
        from binaural_ssl.control.neck import NeckSimulator
        from binaural_ssl.lab.sim.streaming import StreamingRenderer

        rate = self.localizer.sample_rate_hz
        window_s = float(self.localizer.config.window_s)
        config = HeadControllerConfig(mode='track', ssl_window_s=window_s)
        controller = HeadController(config)
        neck = NeckSimulator(
            max_velocity_rad_s=math.radians(config.max_velocity_deg_s),
            max_acceleration_rad_s2=math.radians(4.0 * config.max_velocity_deg_s),
            yaw_min_rad=config.yaw_min_rad, yaw_max_rad=config.yaw_max_rad,
            initial_yaw_rad=math.radians(theta_to_azimuth_deg(theta_neck_deg)))
        history = YawHistory(max_age_s=10.0)
        renderer = StreamingRenderer(
            self.head, sample_rate_hz=rate, room=self.condition.room(),
            ego_noise_db_spl=self.condition.ego_noise_db_spl,
            rng=np.random.default_rng([self.seed, trial_index]))
        talker_world_deg = float(theta_to_azimuth_deg(theta_lspk_deg))
        renderer.play(mono, source_rate_hz=rate, world_azimuth_deg=talker_world_deg,
                      speech_db_spl=self.condition.speech_db_spl)
        self.localizer.reset()
        rows: list[dict] = []
        t = 0.0
        history.add(0.0, neck.yaw_rad)
        iterations = 0
        dt = BLOCK_FRAMES / rate
        steps = max(1, int(round(dt / JOINT_STATE_DT_S)))
        for _block in range(int(math.ceil(mono.size / BLOCK_FRAMES)) + 2):
            block = renderer.render(BLOCK_FRAMES, head_yaw_deg=math.degrees(neck.yaw_rad))
            # The neck moves while the block plays; sample it as /joint_states would.
            for j in range(steps):
                neck.step(dt / steps)
                history.add(t + dt * (j + 1) / steps, neck.yaw_rad)
            t += dt
            for est in self.localizer.process(block):
                if not getattr(est, 'active', True):
                    continue
                end_s = float(est.t_end_s)
                yaw_at = history.at(end_s)
                sweep = history.sweep(end_s - window_s, end_s)
                if yaw_at is None or sweep is None:
                    continue
                true_rel = _window_mean_relative_deg(history, talker_world_deg,
                                                     end_s - window_s, end_s)
                variance_deg2 = float(getattr(est, 'variance_deg2', 0.0) or 0.0)
                target = controller.on_estimate(
                    math.radians(est.azimuth_deg), yaw_at_window_rad=yaw_at, stamp_s=end_s,
                    yaw_sweep_rad=sweep, variance_rad2=math.radians(1.0) ** 2 * variance_deg2,
                    now_s=t)
                used = controller.last_drop is None
                if target is not None:
                    neck.command(target, controller.move_duration_s(target, neck.yaw_rad))
                iterations += int(used)
                rows.append({
                    'iteration': iterations if used else None, 'used': used,
                    'drop': controller.last_drop or '', 't_end_s': end_s,
                    'speech': _speech_fraction(segments, end_s - window_s, end_s) >= 0.5,
                    'true_head_azimuth_deg': true_rel, 'estimate_deg': float(est.azimuth_deg),
                    'ssl_error_deg': abs(float(angular_difference_deg(est.azimuth_deg,
                                                                      true_rel))),
                    'delta_diff_deg': abs(true_rel), 'neck_yaw_deg': math.degrees(yaw_at),
                    'target_deg': math.degrees(target) if target is not None else None,
                    'controller_state': controller.state})
        used_rows = [r for r in rows if r['used']]
        converged = None
        for k in range(len(used_rows)):
            if all(r['delta_diff_deg'] <= CONVERGED_DEG for r in used_rows[k:]):
                converged = k  # SSL iterations before the head faced the talker for good
                break
        final_facing = abs(float(angular_difference_deg(talker_world_deg,
                                                        math.degrees(neck.yaw_rad))))
        summary = {'estimates': len(rows), 'iterations': len(used_rows),
                   'iterations_to_converge': converged,
                   'iterations_to_lock': controller.iterations_to_lock,
                   'final_facing_error_deg': final_facing,
                   'mean_ssl_error_deg': (float(np.mean([r['ssl_error_deg'] for r in used_rows]))
                                          if used_rows else float('nan'))}
        return rows, summary


def _window_mean_relative_deg(history, talker_world_deg: float, start_s: float,
                              end_s: float) -> float:
    """Return the talker's head-relative azimuth averaged (circularly) over a window."""
    times = np.linspace(max(start_s, 0.0), end_s, 11)
    yaws = [history.at(float(x)) for x in times]
    rel = np.radians([talker_world_deg - math.degrees(y) for y in yaws if y is not None])
    return math.degrees(float(np.angle(np.mean(np.exp(1j * rel)))))


def _speech_fraction(segments, start_s: float, end_s: float) -> float:
    """Return the fraction of ``[start_s, end_s]`` covered by utterance segments."""
    covered = sum(max(0.0, min(end_s, b) - max(start_s, a)) for a, b, _ in segments)
    return covered / max(end_s - start_s, 1e-9)


def simulate(plan: Plan, *, seed: int, model_path: str | None, shipped_only: bool = False,
             rt60_s: float | None = None) -> tuple[list[dict], list[dict], list[float]]:
    """Run every trial of ``plan``; return (estimate rows, trial rows, compound lengths s)."""
    from binaural_ssl.localization import Localizer
    from binaural_ssl.lab.sim.head import load_head

    localizer = Localizer.from_file(model_path)
    head = load_head('kemar')
    compounds = compound_sounds(plan, sample_rate_hz=localizer.sample_rate_hz,
                                shipped_only=shipped_only)
    total = (len(plan.conditions) * len(compounds) * len(plan.necks_deg)
             * len(plan.speakers_deg))
    progress = Progress(total, 'dynamic-ssl')
    iteration_rows, trial_rows = [], []
    index = 0
    for cname in plan.conditions:
        loop = ClosedLoop(condition_in_room(cname, rt60_s), localizer, head, seed=seed)
        for c_index, (mono, segments) in enumerate(compounds):
            for neck in plan.necks_deg:
                for speaker in plan.speakers_deg:
                    index += 1
                    rows, summary = loop.trial(mono, segments=segments, theta_neck_deg=neck,
                                               theta_lspk_deg=speaker, trial_index=index)
                    common = {'condition': cname, 'compound': c_index, 'trial': index,
                              'theta_neck_deg': neck, 'theta_lspk_deg': speaker,
                              'delta_start_deg': abs(speaker - neck)}
                    iteration_rows += [{**common, **r} for r in rows]
                    trial_rows.append({**common, **summary})
                    progress.step(f'{cname} neck={neck:.0f} lspk={speaker:.0f} '
                                  f'conv={summary["iterations_to_converge"]}')
    lengths = [mono.size / localizer.sample_rate_hz for mono, _ in compounds]
    return iteration_rows, trial_rows, lengths


def summarize(iteration_rows: list[dict], trial_rows: list[dict], *,
              max_iterations: int = 15) -> dict:
    """
    Reduce the rows to the curves of Figs. 10/11 and the convergence figures.

    Per condition: mean localization error by iteration for each delta_start (dotted curves),
    the mean and standard deviation over those curves (solid curve), iterations to converge
    (median, 90th percentile, share <= 3, share never), and the error accumulated over all
    iterations by angular difference delta_diff in 15-degree bins.
    """
    out = {'conditions': {}}
    for cname in dict.fromkeys(r['condition'] for r in trial_rows):
        its = [r for r in iteration_rows if r['condition'] == cname and r.get('used', True)]
        trials = [r for r in trial_rows if r['condition'] == cname]
        starts = sorted({float(r['delta_start_deg']) for r in trials})
        by_start = {}
        for start in starts:
            curve = []
            for k in range(1, max_iterations + 1):
                errs = [r['ssl_error_deg'] for r in its
                        if float(r['delta_start_deg']) == start and r['iteration'] == k]
                curve.append(float(np.mean(errs)) if errs else float('nan'))
            by_start[f'{start:g}'] = curve
        paper_starts = [k for k in by_start if float(k) <= 90.0]
        stack = np.array([by_start[k] for k in paper_starts]) if paper_starts else np.zeros((0,))
        with warnings.catch_warnings():
            warnings.simplefilter('ignore', RuntimeWarning)  # iterations no trial reached
            mean_curve = np.nanmean(stack, axis=0).tolist() if stack.size else []
            std_curve = np.nanstd(stack, axis=0).tolist() if stack.size else []
        conv = [r['iterations_to_converge'] for r in trials]
        done = [c for c in conv if c is not None]
        bins = np.arange(0.0, 181.0, 15.0)
        accumulated = {}
        for centre in bins:
            errs = [r['ssl_error_deg'] for r in its
                    if abs(float(r['delta_diff_deg']) - centre) < 7.5]
            if errs:
                accumulated[f'{centre:g}'] = {'mean': float(np.mean(errs)),
                                              'std': float(np.std(errs)), 'n': len(errs)}
        frontal = [r['ssl_error_deg'] for r in its if float(r['delta_diff_deg']) <= 30.0]
        out['conditions'][cname] = {
            'trials': len(trials), 'delta_start_curves': by_start,
            'mean_curve_deg': mean_curve, 'std_curve_deg': std_curve,
            'iterations_to_converge_median': float(np.median(done)) if done else float('nan'),
            'iterations_to_converge_p90': (float(np.percentile(done, 90)) if done
                                           else float('nan')),
            'share_converged_within_3': (float(np.mean([c is not None and c <= 3 for c in conv]))
                                         if conv else float('nan')),
            'share_never_converged': (float(np.mean([c is None for c in conv]))
                                      if conv else float('nan')),
            'mean_error_once_facing_deg': (
                float(np.mean([r['ssl_error_deg'] for r in its
                               if float(r['delta_diff_deg']) <= CONVERGED_DEG]))
                if any(float(r['delta_diff_deg']) <= CONVERGED_DEG for r in its)
                else float('nan')),
            'mean_error_within_30_deg': float(np.mean(frontal)) if frontal else float('nan'),
            'accumulated_by_delta_diff': accumulated,
        }
    return out


def plot(summary: dict, path: Path) -> Path:
    """Draw Figs. 10/11: (a) error by iteration per delta_start, (b) error by delta_diff."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    names = list(summary['conditions'])
    fig, axes = plt.subplots(len(names), 2, figsize=(12.0, 4.2 * len(names)), squeeze=False)
    cmap = plt.get_cmap('viridis')
    for row, cname in enumerate(names):
        cond = summary['conditions'][cname]
        label = summary.get('labels', {}).get(cname, cname)
        fig_no = 'Fig. 10' if cname == 'icub' else ('Fig. 11' if cname == 'soundman' else 'Fig.')
        ax = axes[row][0]
        curves = cond['delta_start_curves']
        keys = [k for k in curves if float(k) <= 90.0]
        iterations = np.arange(1, len(cond['mean_curve_deg']) + 1)
        for i, key in enumerate(keys):
            ax.plot(np.arange(1, len(curves[key]) + 1), curves[key], ':', marker='.',
                    color=cmap(i / max(len(keys) - 1, 1)), label=f'delta_start = {key} deg')
        if len(iterations):
            mean = np.asarray(cond['mean_curve_deg'])
            std = np.asarray(cond['std_curve_deg'])
            ax.errorbar(iterations, mean, yerr=[np.minimum(std, mean), std], fmt='-',
                        color='black', capsize=3, label='mean +- std over delta_start')
        ax.set_xlabel('SSL iteration')
        ax.set_ylabel('localization error (deg)')
        ax.set_title(f'{fig_no}(a) analog: {label}\n{cond["trials"]} trials', fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
        ax = axes[row][1]
        acc = cond['accumulated_by_delta_diff']
        centres = [float(k) for k in acc]
        means = np.array([acc[k]['mean'] for k in acc])
        stds = np.array([acc[k]['std'] for k in acc])
        ax.bar(centres, means, width=10.0, yerr=[np.minimum(stds, means), stds], capsize=3,
               color='tab:blue', label='mean +- std over all iterations')
        for x, m, k in zip(centres, means, acc):
            ax.annotate(f'n={acc[k]["n"]}', (x, m), textcoords='offset points', xytext=(0, 2),
                        ha='center', fontsize=6)
        ax.set_xlabel('angular difference delta_diff = |talker - nose| (deg)')
        ax.set_ylabel('localization error (deg)')
        ax.set_xticks(np.arange(0, 181, 15))
        ax.set_title(f'{fig_no}(b) analog: accumulated error\n{label}', fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return save_figure(fig, path)


def print_summary(summary: dict) -> None:
    """Print the convergence figures per condition."""
    for cname, cond in summary['conditions'].items():
        label = summary.get('labels', {}).get(cname, cname)
        print(f'\n{label}: {cond["trials"]} trials')
        print(f'  iterations to converge (face within {CONVERGED_DEG} deg for good): median '
              f'{cond["iterations_to_converge_median"]:.1f}, 90th percentile '
              f'{cond["iterations_to_converge_p90"]:.1f}; converged within 3 iterations in '
              f'{100 * cond["share_converged_within_3"]:.0f} % of trials, never in '
              f'{100 * cond["share_never_converged"]:.0f} % (paper: <= 3 iterations)')
        print(f'  localization error once facing the talker: '
              f'{cond["mean_error_once_facing_deg"]:.2f} deg; within 30 deg of the nose: '
              f'{cond["mean_error_within_30_deg"]:.2f} deg (paper: near zero)')
        mean = cond['mean_curve_deg']
        print('  mean error by iteration (deg): ' + ' '.join(
            '-' if not math.isfinite(v) else f'{v:.1f}' for v in mean[:10]))
        acc = cond['accumulated_by_delta_diff']
        print('  accumulated error by delta_diff: ' + ', '.join(
            f'{k}: {v["mean"]:.1f}+-{v["std"]:.1f} (n={v["n"]})' for k, v in acc.items()))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the experiment's options."""
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument('--quick', action='store_true',
                      help='theta_neck 45..135 x 13 loudspeakers, 1 compound of 2 sentences '
                           'per head (default)')
    mode.add_argument('--full', action='store_true',
                      help='theta_neck 45..135 x 13 loudspeakers x 4 compounds of 8 sentences')
    mode.add_argument('--smoke', action='store_true', help=argparse.SUPPRESS)
    parser.add_argument('--conditions', nargs='+', choices=list(CONDITIONS), default=None,
                        help='heads/conditions (default: icub soundman)')
    parser.add_argument('--sentences', type=int, default=None,
                        help='sentences per compound sound (the longest of the domain)')
    parser.add_argument('--compounds', type=int, default=None,
                        help='compound sounds (rotations by two sentences; paper: 12)')
    parser.add_argument('--model', default=None, help='SSL model file (default: shipped)')
    parser.add_argument('--recordings', type=Path, default=None, help=argparse.SUPPRESS)
    parser.add_argument('--rt60', type=float, default=0.25,
                        help="RT60 (s) of the one room both heads are in, as the paper's VR lab "
                             '(default 0.25; 0 = anechoic)')
    parser.add_argument('--seed', type=int, default=2018)
    parser.add_argument('--out', type=Path, default=OUT_DIR / 'experiments' / 'dynamic-ssl')


def run(args: argparse.Namespace) -> int:
    """Run the experiment and write iterations.csv, trials.csv, summary.json and the figure."""
    if args.recordings is not None:
        raise ParameterError(
            'dynamic-ssl cannot run on recordings: a closed loop needs audio that follows the '
            'head; run head_controller_node on the robot instead')
    plan = make_plan(quick=not args.full, smoke=args.smoke, conditions=args.conditions,
                     sentences=args.sentences, compounds=args.compounds)
    mode = 'smoke' if args.smoke else ('quick' if plan.quick else 'full')
    print(f'dynamic-ssl ({mode} mode, in-process loop: StreamingRenderer -> Localizer -> '
          f'HeadController -> NeckSimulator): {len(plan.conditions)} head(s), theta_neck '
          f'{", ".join(f"{n:.0f}" for n in plan.necks_deg)}, {len(plan.speakers_deg)} '
          f'loudspeakers, {plan.compounds} compound(s) of {plan.sentences} sentence(s)')
    iteration_rows, trial_rows, compound_s = simulate(
        plan, seed=args.seed, model_path=args.model, shipped_only=bool(args.smoke),
        rt60_s=args.rt60)
    print(f'compound sound(s): {", ".join(f"{d:.1f}" for d in compound_s)} s '
          f'(paper: 12 of 106 s)')
    out_dir = Path(args.out)
    summary = summarize(iteration_rows, trial_rows)
    summary['labels'] = {name: condition_in_room(name, args.rt60).label
                         for name in summary['conditions']}
    summary['mode'] = mode
    summary['paper'] = PAPER
    summary['compound_lengths_s'] = compound_s
    write_csv(out_dir / 'iterations.csv', iteration_rows)
    write_csv(out_dir / 'trials.csv', trial_rows)
    write_json(out_dir / 'summary.json', summary)
    figure = plot(summary, out_dir / 'dynamic_ssl.png')
    print_summary(summary)
    print(f'\nwrote {out_dir / "iterations.csv"}, {out_dir / "trials.csv"}, '
          f'{out_dir / "summary.json"}, {figure}')
    return 0
