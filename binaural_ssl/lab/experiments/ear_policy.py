"""
The ear and the head for speech, end to end over DDS (the system-level claim of Sec. IV).

The real nodes run as processes talking over DDS (``virtual_room_node``, ``ssl_node``,
``head_controller_node``, ``mock_neck_node``, ``asr_bridge_node``; ``binaural_ssl.lab.demo``)
while a talker speaks from each of the 13 loudspeakers in a seeded order, ``per_position``
sentences each, in the evaluation voices. The same playlist (sentences, voices, noise seed) is
played once per policy (``POLICIES``):

- ``still-mix``: the head held still (hold mode), both ears averaged (the paper's LRCh);
- ``still-louder``: the head held still, the louder ear;
- ``track``: the head turns to face the talker, the louder ear;
- ``listen``: the head presents an ear at ``listening_offset_deg``, the louder ear;
- ``listen-snr``: listen mode with ``listening_policy: snr``, the head holds the yaw of the best
  predicted better-ear SNR (its ear gain table; with the head's fan alone, the table's best
  angle), the louder ear.

``--noise-source-deg A`` stands a steady speech-shaped noise in the room at world azimuth
``A`` (the virtual room's ``noise_source_azimuth_deg``), ``--noise-source-snr-db`` below the
speech at the head centre; ``--fan-off`` silences the head's fan so that the external source
dominates. The listen-snr policy is then given the source's true direction
(``noise_azimuth_deg`` of the head controller: an oracle, not a measurement), or with
``--measure-noise`` finds it (``ssl_node`` classifies the speech pauses, ``noise_every``).
``--noise-exclusion D`` gives every moving policy the controller's ``noise_exclusion_deg``
(estimates pointing at the source are dropped), with the source told as for listen-snr or
measured.

Per policy: the sentences right, wrong (false accepts) and rejected, each with a 95 % bootstrap
interval over utterances, and the paired difference of the right ones with ``still-mix`` (and,
for the moving policies, with ``still-louder``: what the turn adds to the ear's choice); the
time from the start of speech (``/scene/utterance``) to the accepted ``/asr/result``. For the
moving policies, Fig. 10 over DDS: at each new talker position, the SSL iterations the
controller needed to lock (its ``iterations_to_lock``), the facing error by SSL iteration and
the localization error once facing, beside the in-process ``dynamic-ssl`` figures when that
experiment's ``summary.json`` exists.
"""

import argparse
from dataclasses import dataclass, replace
import functools
import json
import math
from pathlib import Path

from binaural_ssl.angles import wrap_deg
from binaural_ssl.errors import AuditionError, DataFormatError, ParameterError
from binaural_ssl.lab.experiments.common import (condition_in_room, CONDITIONS, is_true,
                                                 OUT_DIR, save_figure, write_csv, write_json)
from binaural_ssl.lab.stats import estimate_interval
import numpy as np

POLICIES = {
    'still-mix': ('hold', 'mix', 'offset'),
    'still-louder': ('hold', 'louder', 'offset'),
    'track': ('track', 'louder', 'offset'),
    'listen': ('listen', 'louder', 'offset'),
    'listen-snr': ('listen', 'louder', 'snr'),
}
"""Policy -> (head controller mode, ASR bridge channel, head controller listening policy)."""
POSITIONS = 13
"""The paper's loudspeakers, -90..+90 deg in 15-degree steps (the virtual room's default)."""
FACING_DEG = 7.5
"""Facing the talker (or the listening target): within half a 15-degree bin."""
IN_PROCESS = OUT_DIR / 'experiments' / 'dynamic-ssl' / 'summary.json'
NOISE_SOURCE_DISTANCE_M = 2.0
"""The external noise source's distance from the head (as ``benchmark ear-snr``'s)."""
NOISE_EVERY = 4
"""With --measure-noise: ssl_node classifies every 4th noise-floor window (one a second)."""


@dataclass(frozen=True)
class NoiseSource:
    """A steady external noise at world azimuth ``azimuth_deg``, ``db_spl`` at the head."""

    azimuth_deg: float
    db_spl: float
    oracle: bool = True
    """listen-snr is told the source's true direction; False: it measures it."""

    def __post_init__(self) -> None:
        """Check the azimuth and the level."""
        if not -180.0 <= self.azimuth_deg <= 180.0:
            raise ParameterError(f'--noise-source-deg must be between -180 and 180 deg, got '
                                 f'{self.azimuth_deg:g}')
        if not 20.0 <= self.db_spl <= 100.0:
            raise ParameterError(f'the noise source must be between 20 and 100 dB SPL (speech '
                                 f'level - --noise-source-snr-db), got {self.db_spl:g}')

    def room_params(self) -> tuple:
        """Return the virtual room's parameters for the source."""
        return (('noise_source_azimuth_deg', float(self.azimuth_deg)),
                ('noise_source_db_spl', float(self.db_spl)),
                ('noise_source_distance_m', NOISE_SOURCE_DISTANCE_M))

    def label(self, speech_db_spl: float) -> str:
        """Return a description for the table's title."""
        return (f'steady noise at {self.azimuth_deg:+g} deg world, {NOISE_SOURCE_DISTANCE_M:g} m, '
                f'{self.db_spl:g} dB SPL (speech {speech_db_spl - self.db_spl:+g} dB over it); '
                + ('listen-snr told its true direction (oracle)' if self.oracle else
                   'listen-snr measures its direction (/ssl/noise_azimuth)'))


def playlist(*, per_position: int, seed: int,
             positions: int = POSITIONS) -> tuple[list[int], list[str]]:
    """Return the loudspeaker order (``positions`` of the 13) and the distinct sentences."""
    from binaural_ssl.domain import load_domain

    domain = load_domain()
    count = positions * per_position
    if not 1 <= per_position <= len(domain) // POSITIONS:
        raise ParameterError(f'--per-position must be between 1 and {len(domain) // POSITIONS}, '
                             f'got {per_position}')
    rng = np.random.default_rng(seed)
    order = [int(k) for k in rng.permutation(POSITIONS)[:positions]]
    sentences = [domain[int(i)] for i in rng.permutation(len(domain))[:count]]
    return order, sentences


def run_policy(name: str, *, out_dir: Path, order: list[int], sentences: list[str],
               per_position: int, condition, listening_offset_deg: float, seed: int,
               log, domain_id: int | None = None, noise: NoiseSource | None = None,
               ssl_params: tuple = (), noise_exclusion_deg: float = 0.0
               ) -> tuple[list[dict], object]:
    """Run the nodes once with policy ``name``; return its per-utterance rows and timeline."""
    from binaural_ssl.lab.demo.run import collect_demo, DemoOptions
    from binaural_ssl.lab.sim import tts

    mode, channel, listening_policy = POLICIES[name]
    room = (('speech_db_spl', condition.speech_db_spl),
            ('ego_noise_db_spl', condition.ego_noise_db_spl or 0.0),
            ('sentences', list(sentences)), ('voices', list(tts.EVAL_VOICES)))
    controller = ()
    excluding = noise_exclusion_deg > 0.0 and mode != 'hold'
    if excluding:
        controller = (('noise_exclusion_deg', float(noise_exclusion_deg)),)
    if noise is not None:
        room += noise.room_params()
        if (listening_policy == 'snr' or excluding) and noise.oracle:   # its true direction
            controller += (('noise_azimuth_deg', float(noise.azimuth_deg)),)
    options = DemoOptions(out_dir=str(out_dir / name), mode=mode, channel=channel,
                          speaker_sequence=tuple(order), utterances_per_speaker=per_position,
                          seed=seed, listening_offset_deg=listening_offset_deg,
                          listening_policy=listening_policy,
                          rt60_s=condition.rt60_s, room_params=room, startup_timeout_s=120.0,
                          domain_id=domain_id, controller_params=controller,
                          ssl_params=ssl_params)
    result = collect_demo(options, stream=log, show_status=False)
    if result.failure:
        raise AuditionError(f'policy {name}: {result.failure} (see {out_dir / name}/nodes.log)')
    return policy_rows(name, result.summaries, result.timeline, per_position=per_position,
                       listening_offset_deg=listening_offset_deg), result.timeline


def saved_run(folder: Path) -> tuple[list, object]:
    """Return the utterance summaries and the timeline a policy's run saved in ``folder``."""
    from binaural_ssl.lab.demo.timeline import Timeline, UtteranceSummary

    try:
        saved = json.loads((folder / 'summary.json').read_text())
        timeline = Timeline(**json.loads((folder / 'timeline.json').read_text()))
    except (OSError, ValueError, TypeError) as exc:
        raise DataFormatError(f'{folder}: not the folder of an ear-policy run ({exc})') from None
    return [UtteranceSummary(**u) for u in saved['utterances']], timeline


def policy_rows(name: str, summaries: list, timeline, *, per_position: int,
                listening_offset_deg: float) -> list[dict]:
    """Return one policy's per-utterance rows from its run's summaries and timeline."""
    mode, _, listening_policy = POLICIES[name]
    if mode == 'track':
        targets = [0.0]
    elif listening_policy == 'snr':
        targets = None                # the controller's own, from its status
    else:
        targets = [0.0, listening_offset_deg, -listening_offset_deg]
    rows = []
    for index, s in enumerate(summaries):
        accepted = s.recognized is not None
        row = {'policy': name, 'utterance': index, 'position': index // per_position,
               'first_at_position': index % per_position == 0, 'sentence': s.true_sentence,
               'talker_deg': s.true_azimuth_deg, 'recognized': s.recognized or '',
               'status': s.status, 'correct': s.correct, 'rejected': not accepted,
               'dropped': s.status == 'dropped',
               'false_accept': accepted and not s.correct,
               'answer_latency_s': (s.answer_s - s.start_s if accepted and s.answer_s is not None
                                    else None),
               'start_offset_deg': s.start_offset_deg}
        if mode != 'hold':
            row['iterations_to_lock'] = s.iterations_to_lock
            row['lock_latency_s'] = (s.lock_time_s - s.start_s if s.lock_time_s is not None
                                     else None)
            facing, localization = ssl_errors(timeline, s, targets=targets)
            row['facing_errors_deg'] = [round(e, 2) for e in facing]
            row['localization_errors_deg'] = [round(e, 2) for e in localization]
        rows.append(row)
    return rows


def ssl_errors(timeline, summary, *,
               targets: list[float] | None) -> tuple[list[float], list[float]]:
    """
    Return, per SSL iteration of one utterance, the facing and the localization error (deg).

    An iteration is an estimate the controller can act on: its window did not see the neck
    turn by more than the controller's ``max_sweep_deg`` (as the in-process experiment
    counts). Facing: how far the talker is from the nearest target (the nose; in listen mode
    also the listening offset on either ear) at the estimate's time; ``targets`` None: the
    nose and the listening target the controller last reported (``status_targets``).
    Localization: |estimate - truth|, head-relative, the truth at the window's mean yaw.
    """
    from binaural_ssl.control.config import HeadControllerConfig

    limits = HeadControllerConfig()
    facing, localization = [], []
    talker = summary.true_azimuth_deg
    if talker is None:
        return facing, localization
    for stamp, head_deg, _ in timeline.ssl:
        if not summary.start_s <= stamp < summary.end_s:
            continue
        yaw = timeline.yaw_at(stamp)
        if yaw is None:
            continue
        window = [timeline.yaw_at(stamp - limits.ssl_window_s * k / 4.0) for k in range(5)]
        if max(window) - min(window) > limits.max_sweep_deg:
            continue
        relative = float(wrap_deg(talker - yaw))
        aims = status_targets(timeline, stamp) if targets is None else targets
        facing.append(min(abs(float(wrap_deg(relative - t))) for t in aims))
        truth = float(wrap_deg(talker - float(np.mean(window))))
        localization.append(abs(float(wrap_deg(head_deg - truth))))
    return facing, localization


def status_targets(timeline, stamp: float) -> list[float]:
    """
    Return the head-relative targets of the talker at ``stamp`` for the snr listening policy.

    The nose (listen mode faces the talker before it presents an ear), and where the
    controller last held the talker: its latest ``/head_controller/status`` up to ``stamp``
    with a listening target, ``talker_world_deg - target_deg``. Before any such status (or in
    a timeline without statuses): the best angle of the head's ear gain table, either ear.
    """
    for t, status in reversed(timeline.status):
        if t > stamp or status.get('state') != 'listening':
            continue
        target, talker = status.get('target_deg'), status.get('talker_world_deg')
        if target is not None and talker is not None:
            return [0.0, float(wrap_deg(float(talker) - float(target)))]
    best = _table_best_deg()
    return [0.0, best, -best]


@functools.lru_cache(maxsize=1)
def _table_best_deg() -> float:
    """Return the head-relative azimuth at which the left ear's table gain peaks (deg)."""
    from binaural_ssl.control.listening import load_ear_gain

    gain = load_ear_gain()
    return float(gain.azimuths_deg[int(np.argmax(gain.left_db))])


def _flags(rows: list[dict], key: str) -> np.ndarray:
    return np.array([float(is_true(r[key])) for r in rows])


def summarize(rows: list[dict], *, seed: int = 0) -> dict:
    """Return the per-policy figures with intervals (utterances paired across policies)."""
    rng = np.random.default_rng(seed)
    ear_rng = np.random.default_rng(seed + 1)   # its own draws: still-mix's stay as they were
    out = {'policies': {}, 'dynamic': {}}
    names = list(dict.fromkeys(r['policy'] for r in rows))
    by_policy = {n: sorted((r for r in rows if r['policy'] == n),
                           key=lambda r: int(r['utterance'])) for n in names}
    for name, sel in by_policy.items():
        figures = {'utterances': len(sel),
                   'dropped': int(sum(is_true(r.get('dropped', False)) for r in sel))}
        for key in ('correct', 'false_accept', 'rejected'):
            figures[key] = estimate_interval(_flags(sel, key), rng)
        latency = np.array([float(r['answer_latency_s']) for r in sel
                            if r['answer_latency_s'] not in (None, '')])
        figures['latency_s'] = estimate_interval(latency, rng, statistic=np.median)
        figures['latency_p90_s'] = (float(np.percentile(latency, 90)) if latency.size
                                    else math.nan)
        if 'still-mix' in by_policy and name != 'still-mix':
            figures['correct_minus_still_mix'] = _paired_difference(
                by_policy['still-mix'], sel, rng)
        moving = POLICIES.get(name, ('hold',))[0] != 'hold'
        if moving and 'still-louder' in by_policy:   # what the turn adds to the ear's choice
            figures['correct_minus_still_louder'] = _paired_difference(
                by_policy['still-louder'], sel, ear_rng)
        out['policies'][name] = figures
        if moving:
            out['dynamic'][name] = dynamic_figures(sel)
    return out


def _paired_difference(base: list[dict], other: list[dict], rng) -> tuple:
    """Return the mean (other - base) of per-utterance correctness and its interval."""
    pairs = {int(r['utterance']): r for r in base}
    common = [r for r in other if int(r['utterance']) in pairs]
    diff = _flags(common, 'correct') - _flags([pairs[int(r['utterance'])] for r in common],
                                              'correct')
    return estimate_interval(diff, rng)


def _as_list(value) -> list[float]:
    if isinstance(value, str):
        return [float(v) for v in value.split()]
    return [float(v) for v in value or []]


def dynamic_figures(rows: list[dict]) -> dict:
    """
    Return Fig. 10's figures over DDS for one moving policy.

    A trial is one talker position: its utterances in order, as the paper's compound sound
    from one loudspeaker. Per trial: the controller's SSL iterations to lock (its first
    ``iterations_to_lock`` there), the facing and localization errors by SSL iteration
    (``ssl_errors``) and the iterations until facing within ``FACING_DEG`` for good; the
    localization error once facing is pooled over every iteration.
    """
    trials: dict[int, list[dict]] = {}
    for r in sorted(rows, key=lambda r: int(r['utterance'])):
        trials.setdefault(int(r['position']), []).append(r)
    locks, converge, curves, local_curves, once = [], [], [], [], []
    for stay in trials.values():
        lock = next((int(r['iterations_to_lock']) for r in stay
                     if r['iterations_to_lock'] not in (None, '')), None)
        if lock is not None:
            locks.append(lock)
        facing = [e for r in stay for e in _as_list(r['facing_errors_deg'])]
        local = [e for r in stay for e in _as_list(r['localization_errors_deg'])]
        curves.append(facing)
        local_curves.append(local)
        converge.append(next((k for k in range(len(facing))
                              if all(e <= FACING_DEG for e in facing[k:])), None)
                        if facing else None)
        once.extend(loc for face, loc in zip(facing, local) if face <= FACING_DEG)
    done = [c for c in converge if c is not None]
    return {
        'trials': len(trials),
        'locked': len(locks),
        'iterations_to_lock_median': float(np.median(locks)) if locks else math.nan,
        'share_locked_within_3': (float(np.mean([k <= 3 for k in locks])) if locks
                                  else math.nan),
        'iterations_to_face_median': float(np.median(done)) if done else math.nan,
        'share_never_facing': (float(np.mean([c is None for c in converge])) if converge
                               else math.nan),
        'mean_facing_error_by_iteration_deg': _mean_curve(curves),
        'mean_localization_error_by_iteration_deg': _mean_curve(local_curves),
        'localization_error_once_facing_deg': float(np.mean(once)) if once else math.nan,
    }


def _mean_curve(curves: list[list[float]], length: int = 15) -> list[float]:
    """Return the mean of each iteration over the curves that reach it."""
    longest = min(max((len(c) for c in curves), default=0), length)
    return [float(np.mean([c[k] for c in curves if len(c) > k])) for k in range(longest)]


def _band(figure) -> str:
    value, low, high = figure
    return 'n/a' if not math.isfinite(value) else f'{100 * value:.1f} [{100 * low:.1f}-' \
                                                  f'{100 * high:.1f}]'


def print_summary(summary: dict, *, in_process: dict | None) -> None:
    """Print the per-policy table and the dynamic figures beside the in-process ones."""
    print(f'\n{summary["label"]}; {summary["utterances"]} utterances per policy, 95 % '
          'bootstrap intervals over utterances')
    print(f'  {"policy":14s} {"right %":>20s} {"false accepts %":>20s} {"rejected %":>20s} '
          f'{"right - still-mix":>22s} {"right - still-louder":>22s}  '
          'speech start to sentence (s)')
    for name, f in summary['policies'].items():
        lat, low, high = f['latency_s']
        diffs = [_band(f[key]) if key in f else '-'
                 for key in ('correct_minus_still_mix', 'correct_minus_still_louder')]
        latency = ('n/a' if not math.isfinite(lat)
                   else f'median {lat:.2f} [{low:.2f}-{high:.2f}], p90 {f["latency_p90_s"]:.2f}')
        print(f'  {name:14s} {_band(f["correct"]):>20s} {_band(f["false_accept"]):>20s} '
              f'{_band(f["rejected"]):>20s} {diffs[0]:>22s} {diffs[1]:>22s}  {latency}')
    for name, f in summary['policies'].items():
        if f.get('dropped'):
            print(f'  {name}: {f["dropped"]} utterance(s) dropped by the recognizer (queue full '
                  'or shut down: the machine was overloaded), counted as not recognized')
    for name, d in summary['dynamic'].items():
        print(f'\n  {name} over DDS: {d["trials"]} talker positions; controller locked in '
              f'{d["locked"]}, median {d["iterations_to_lock_median"]:.1f} SSL iterations, '
              f'{100 * d["share_locked_within_3"]:.0f} % within 3 (paper: <= 3); facing within '
              f'{FACING_DEG} deg for good after median {d["iterations_to_face_median"]:.1f} '
              f'SSL iterations (never: {100 * d["share_never_facing"]:.0f} %); '
              f'localization error once facing {d["localization_error_once_facing_deg"]:.2f} deg')
        for key, label in (('facing', 'facing'), ('localization', 'localization')):
            print(f'    {label} error by SSL iteration (deg): ' + ' '.join(
                f'{v:.1f}' for v in d[f'mean_{key}_error_by_iteration_deg'][:10]))
    if in_process:
        for cname, c in in_process.get('conditions', {}).items():
            print(f'  in-process dynamic-ssl ({in_process.get("mode", "?")} mode, {cname}): '
                  f'median {c["iterations_to_converge_median"]:.1f} iterations to converge, '
                  f'{100 * c["share_converged_within_3"]:.0f} % within 3; localization error '
                  f'once facing {c["mean_error_once_facing_deg"]:.2f} deg; error by iteration: '
                  + ' '.join(f'{v:.1f}' for v in c['mean_curve_deg'][:10]))


def plot(summary: dict, path: Path, *, in_process: dict | None) -> Path:
    """Draw the policies' right / false-accept rates with intervals and Fig. 10 over DDS."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, (bars, curves) = plt.subplots(1, 2, figsize=(12.0, 4.8))
    names = list(summary['policies'])
    x = np.arange(len(names))
    for shift, key, color, label in ((-0.2, 'correct', 'tab:green', 'right'),
                                     (0.2, 'false_accept', 'tab:red', 'false accepts')):
        values = np.array([summary['policies'][n][key] for n in names]) * 100.0
        bars.bar(x + shift, values[:, 0], 0.4, color=color, label=label,
                 yerr=[values[:, 0] - values[:, 1], values[:, 2] - values[:, 0]], capsize=3)
    bars.set_xticks(x, names)
    bars.set_ylabel('% of utterances (95 % bootstrap interval)')
    bars.set_title(f'{summary["label"]}\n{summary["utterances"]} utterances per policy',
                   fontsize=8)
    bars.legend(fontsize=8)
    bars.grid(alpha=0.3, axis='y')
    for name, d in summary['dynamic'].items():
        curve = d['mean_localization_error_by_iteration_deg']
        curves.plot(np.arange(1, len(curve) + 1), curve, 'o-', label=f'{name}, over DDS')
    for cname, c in (in_process or {}).get('conditions', {}).items():
        curve = c['mean_curve_deg']
        curves.plot(np.arange(1, len(curve) + 1), curve, 's--',
                    label=f'in-process dynamic-ssl ({cname})')
    curves.set_xlabel('SSL iteration after the talker moved')
    curves.set_ylabel('localization error (deg)')
    curves.set_title('Fig. 10a analog: localization error by SSL iteration at each new '
                     'talker position', fontsize=8)
    curves.grid(alpha=0.3)
    curves.legend(fontsize=7)
    return save_figure(fig, path)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the experiment's options."""
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument('--quick', action='store_true',
                      help='1 sentence from each of the 13 positions per policy (default)')
    mode.add_argument('--full', action='store_true',
                      help='4 sentences from each of the 13 positions per policy')
    mode.add_argument('--smoke', action='store_true', help=argparse.SUPPRESS)
    parser.add_argument('--per-position', type=int, default=None,
                        help='sentences spoken from each position before the talker moves')
    parser.add_argument('--policies', nargs='+', choices=list(POLICIES), default=None,
                        help='policies to run (default: all)')
    parser.add_argument('--condition', choices=list(CONDITIONS), default='icub',
                        help='head and noise (default icub: fan 60 dB SPL, speech 80 dB SPL)')
    parser.add_argument('--rt60', type=float, default=0.25,
                        help='RT60 of the room (s; default 0.25, as the listening-angle '
                             'experiment)')
    parser.add_argument('--noise-source-deg', type=float, default=None,
                        help='a steady speech-shaped noise standing in the room at this world '
                             'azimuth (deg, REP 103: +90 = left of the head at rest; default: '
                             'none); listen-snr is told its true direction (oracle)')
    parser.add_argument('--noise-source-snr-db', type=float, default=5.0,
                        help='speech over that noise at the head centre (dB; default 5)')
    parser.add_argument('--measure-noise', action='store_true',
                        help='listen-snr is not told the source: the SSL measures it in the '
                             f'speech pauses (ssl_node noise_every {NOISE_EVERY})')
    parser.add_argument('--snr-db', type=float, nargs='+', default=None,
                        help='speech over the noise (dB) at the head centre, one condition each: '
                             "the source's with --noise-source-deg (replacing "
                             "--noise-source-snr-db), else the fan's (default: the condition's)")
    parser.add_argument('--jobs', type=int, default=1,
                        help='SNR conditions run at once, each in its own process and ROS '
                             'domain (default 1)')
    parser.add_argument('--noise-exclusion', type=float, default=0.0,
                        help="the moving policies' noise_exclusion_deg: estimates this close "
                             "(lateral) to the noise source's are dropped, the source told "
                             '(oracle) or measured (--measure-noise) (deg; default 0: off)')
    parser.add_argument('--ssl-channel-snr-db', type=float, default=0.0,
                        help="ssl_node's channel_snr_db: drop channels this close to the noise "
                             'floor (dB; default 0: off)')
    parser.add_argument('--fan-off', action='store_true',
                        help="silence the head's fan (the external source then dominates)")
    parser.add_argument('--listening-offset', type=float, default=None,
                        help='listen mode offset (deg; default: the head controller default)')
    parser.add_argument('--from-runs', type=Path, default=None,
                        help='summarize and plot an earlier run again from its folder (the '
                             "policies' saved timelines)")
    parser.add_argument('--in-process', type=Path, default=IN_PROCESS,
                        help='summary.json of an in-process dynamic-ssl run to print beside')
    parser.add_argument('--seed', type=int, default=2018)
    parser.add_argument('--domain-id', type=int, default=None,
                        help='ROS_DOMAIN_ID of the nodes (default: one derived from the pid)')
    parser.add_argument('--out', type=Path, default=OUT_DIR / 'experiments' / 'ear-policy')


def run(args: argparse.Namespace) -> int:
    """Run every policy through the nodes, per SNR; write trials.csv, summary.json, figures."""
    import time

    snrs = [None] if not args.snr_db else [float(v) for v in args.snr_db]
    if args.jobs < 1:
        raise ParameterError(f'--jobs must be at least 1, got {args.jobs}')
    started = time.monotonic()
    if len(snrs) == 1:
        summaries = [run_condition(args, snrs[0], out_dir=Path(args.out))]
    else:
        import concurrent.futures
        import multiprocessing

        # Each SNR in its own process: its nodes on their own domain (derived from the pid).
        context = multiprocessing.get_context('spawn')
        with concurrent.futures.ProcessPoolExecutor(max_workers=args.jobs,
                                                    mp_context=context) as pool:
            futures = [pool.submit(run_condition, args, snr,
                                   out_dir=Path(args.out) / f'snr{snr:g}') for snr in snrs]
            summaries = [f.result() for f in futures]
        print_grid(summaries)
        write_json(Path(args.out) / 'grid.json', replace_nan(summaries))
    print(f'\nwall time {time.monotonic() - started:.0f} s ({len(snrs)} condition(s), '
          f'{args.jobs} job(s))')
    return 0


def condition_at_snr(args: argparse.Namespace, snr_db: float | None):
    """Return the condition, and the noise source, of the options at one SNR (None: as set)."""
    condition = condition_in_room(args.condition, args.rt60)
    if snr_db is not None and args.noise_source_deg is None:
        if args.fan_off:
            raise ParameterError('--snr-db without --noise-source-deg sets the fan: not with '
                                 '--fan-off')
        condition = replace(condition, ego_noise_db_spl=condition.speech_db_spl - snr_db,
                            label=f'{condition.label}, fan at speech - {snr_db:g} dB')
    if args.fan_off:
        condition = replace(condition, ego_noise_db_spl=None,
                            label=f'{condition.label}, fan off')
    source_snr = float(args.noise_source_snr_db if snr_db is None else snr_db)
    noise = (None if args.noise_source_deg is None else
             NoiseSource(float(args.noise_source_deg), condition.speech_db_spl - source_snr,
                         oracle=not args.measure_noise))
    if args.measure_noise and noise is None:
        raise ParameterError('--measure-noise needs --noise-source-deg')
    return condition, noise


def run_condition(args: argparse.Namespace, snr_db: float | None, *, out_dir: Path) -> dict:
    """Run (or, with --from-runs, read) every policy in one condition; return its summary."""
    from binaural_ssl.control.config import HeadControllerConfig

    per_position = args.per_position or (4 if args.full else 1)
    order, sentences = playlist(per_position=per_position, seed=args.seed,
                                positions=3 if args.smoke else POSITIONS)
    condition, noise = condition_at_snr(args, snr_db)
    ssl_params = (('channel_snr_db', float(args.ssl_channel_snr_db)),
                  ('noise_every', NOISE_EVERY if args.measure_noise else 0))
    if args.noise_exclusion:
        condition = replace(condition, label=f'{condition.label}; noise_exclusion_deg '
                                             f'{float(args.noise_exclusion):g}')
    if args.ssl_channel_snr_db:
        condition = replace(condition, label=f'{condition.label}; ssl_node channel_snr_db '
                                             f'{float(args.ssl_channel_snr_db):g} dB')
    if noise is not None:
        condition = replace(condition,
                            label=f'{condition.label}; {noise.label(condition.speech_db_spl)}')
    offset = (HeadControllerConfig().listening_offset_deg if args.listening_offset is None
              else float(args.listening_offset))
    if not 0.0 <= offset <= 90.0:
        raise ParameterError(f'--listening-offset must be between 0 and 90 deg, got {offset}')
    names = list(args.policies or POLICIES)
    out_dir.mkdir(parents=True, exist_ok=True)
    if args.from_runs is not None:
        rows = []
        runs = Path(args.from_runs) / out_dir.relative_to(args.out)
        for name in names:
            summaries, timeline = saved_run(runs / name)
            per_position = max(1, len(summaries) // len(order))
            rows.extend(policy_rows(name, summaries, timeline, per_position=per_position,
                                    listening_offset_deg=offset))
    else:
        rows = run_policies(names, out_dir=out_dir, order=order, sentences=sentences,
                            per_position=per_position, condition=condition,
                            listening_offset_deg=offset, seed=args.seed,
                            domain_id=args.domain_id, noise=noise, ssl_params=ssl_params,
                            noise_exclusion_deg=float(args.noise_exclusion))
    summary = summarize(rows, seed=args.seed)
    summary.update(label=condition.label, utterances=len(order) * per_position,
                   listening_offset_deg=offset, order=order, snr_db=snr_db,
                   noise_source=None if noise is None else noise.__dict__,
                   fan=condition.ego_noise_db_spl)
    in_process = (json.loads(Path(args.in_process).read_text())
                  if args.in_process and Path(args.in_process).is_file() else None)
    write_csv(out_dir / 'trials.csv', rows)
    write_json(out_dir / 'summary.json', replace_nan(summary))
    figure = plot(summary, out_dir / 'ear_policy.png', in_process=in_process)
    print_summary(summary, in_process=in_process)
    print(f'\nwrote {out_dir / "trials.csv"}, {out_dir / "summary.json"}, {figure}')
    return summary


def print_grid(summaries: list[dict]) -> None:
    """Print right % [95 %] and the paired difference with still-mix, per policy and SNR."""
    print('\nright % [95 %] (paired difference with still-mix, points), false accepts %:')
    names = list(dict.fromkeys(n for s in summaries for n in s['policies']))
    print(f'  {"policy":14s}' + ''.join(f'{"SNR " + format(s["snr_db"], "g") + " dB":>44s}'
                                        for s in summaries))
    for name in names:
        cells = []
        for s in summaries:
            f = s['policies'].get(name)
            if f is None:
                cells.append(f'{"-":>44s}')
                continue
            diff = (f' ({_band(f["correct_minus_still_mix"])})'
                    if 'correct_minus_still_mix' in f else '')
            cell = f'{_band(f["correct"])}{diff}, FA {100 * f["false_accept"][0]:.1f}'
            cells.append(f'{cell:>44s}')
        print(f'  {name:14s}' + ''.join(cells))


def run_policies(names: list[str], *, out_dir: Path, order: list[int], sentences: list[str],
                 per_position: int, condition, listening_offset_deg: float, seed: int,
                 domain_id: int | None, noise: NoiseSource | None = None,
                 ssl_params: tuple = (), noise_exclusion_deg: float = 0.0) -> list[dict]:
    """Run every policy in turn (progress on stderr); return all their rows."""
    import sys

    print(f'ear-policy: the real nodes over DDS, {condition.label}; talker at {len(order)} '
          f'positions (order {order}), {per_position} sentence(s) each; policies '
          f'{", ".join(names)}; listening offset {listening_offset_deg:g} deg', flush=True)
    rows = []
    with open(out_dir / 'runs.log', 'w') as log:
        for k, name in enumerate(names, 1):
            print(f'  [{k}/{len(names)}] {name} ...', end='', flush=True, file=sys.stderr)
            got, _ = run_policy(name, out_dir=out_dir, order=order, sentences=sentences,
                                per_position=per_position, condition=condition,
                                listening_offset_deg=listening_offset_deg, seed=seed, log=log,
                                domain_id=domain_id, noise=noise, ssl_params=ssl_params,
                                noise_exclusion_deg=noise_exclusion_deg)
            rows.extend(got)
            right = sum(r['correct'] for r in got)
            print(f' {right}/{len(got)} right', flush=True, file=sys.stderr)
    return rows


def replace_nan(value):
    """Return ``value`` with NaN floats as None (JSON has no NaN)."""
    if isinstance(value, float):
        return None if math.isnan(value) else value
    if isinstance(value, dict):
        return {k: replace_nan(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [replace_nan(v) for v in value]
    return value
