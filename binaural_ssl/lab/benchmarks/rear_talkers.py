"""
Talkers all around the head, over DDS: where the head ends, and how fast it gets there.

``mock_neck_node``, ``ssl_node`` and ``head_controller_node`` (track mode, its defaults: the
front/back exploration on) run as processes on a private domain for each condition (iCub-like,
Soundman-like: ``experiments.common.CONDITIONS``, one room of RT60 0.25 s as the experiments).
For every talker azimuth (every 15 deg of the full circle) this process turns the head to 0 deg
with a ``/head/goal``, waits for it, then starts a ``virtual_room_node`` whose one loudspeaker
stands at that azimuth and plays ``--utterances`` shipped sentences. Per trial: the time from
the first sentence's start to the head facing the talker within ``FACING_DEG`` (or reaching
the joint limit on its side when it lies beyond it: "reached"), and where the head is when the
playlist ends: on the talker (``talker``), on a rear talker's front mirror (``mirror``), or
elsewhere. Shares carry Wilson 95 % intervals over trials.
"""

import argparse
import json
import math
import os
from pathlib import Path
import threading
import time

from binaural_ssl.angles import mirror_front_back_deg, wrap_deg
from binaural_ssl.errors import ParameterError
from binaural_ssl.lab.benchmarks import one_line_errors
from binaural_ssl.lab.demo.run import private_domain_id
from binaural_ssl.lab.experiments.common import condition_in_room, OUT_DIR, write_csv, write_json
from binaural_ssl.lab.stats import share_interval
from binaural_ssl.nodes.conversions import set_yaw
import numpy as np

FACING_DEG = 7.5
"""Facing the talker (or the limit): within half a 15-degree bin."""
END_DEG = 10.0
"""At the end, within this of the talker's target (or of its mirror's) counts as there."""
TURN_WITHIN_S = 6.0
LIMIT_DEG = 90.0
ROOM_MODULE = 'binaural_ssl.lab.virtual_room_node'


def targets_deg(world_deg: float) -> tuple[list[float], float | None]:
    """Return the yaws that face a talker (or the limit on its side) and its mirror's yaw."""
    world = float(wrap_deg(world_deg))
    if abs(abs(world) - 180.0) < 1e-6:
        return [-LIMIT_DEG, LIMIT_DEG], 0.0
    target = [max(-LIMIT_DEG, min(LIMIT_DEG, world))]
    if abs(world) <= 90.0:
        return target, None
    mirror = float(mirror_front_back_deg(world))
    return target, max(-LIMIT_DEG, min(LIMIT_DEG, mirror))


def score_trial(world_deg: float, yaws: list[tuple[float, float]], t0: float,
                end: float) -> dict:
    """Return a trial's figures from ``(time, yaw deg)`` samples and its start and end times."""
    goal, mirror = targets_deg(world_deg)
    after = [(t, y) for t, y in yaws if t0 <= t <= end]
    reached = next((t - t0 for t, y in after
                    if min(abs(y - g) for g in goal) <= FACING_DEG), None)
    final = after[-1][1] if after else float('nan')
    off = min(abs(final - g) for g in goal)
    outcome = 'talker' if off <= END_DEG else (
        'mirror' if mirror is not None and abs(final - mirror) <= END_DEG else 'other')
    return {'talker_deg': float(wrap_deg(world_deg)), 'rear': mirror is not None,
            'reached_s': reached, 'within_6s': reached is not None and reached <= TURN_WITHIN_S,
            'final_yaw_deg': final, 'outcome': outcome}


class Monitor:
    """The benchmark's own node: neck yaw, controller status, sentence starts; sends goals."""

    def __init__(self, domain_id: int):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        from binaural_ssl.nodes.topics import (COMMAND_QOS, HEAD_GOAL, HEAD_STATUS,
                                               JOINT_STATE_QOS, JOINT_STATES, SCENE_UTTERANCE,
                                               STATUS_QOS, TRUTH_QOS)
        from geometry_msgs.msg import PoseStamped
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String

        self._rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('rear_benchmark', context=self.context)
        self.lock = threading.Lock()
        self.yaws, self.utterances, self.status = [], [], {}
        self.node.create_subscription(JointState, JOINT_STATES, self._on_joint, JOINT_STATE_QOS)
        self.node.create_subscription(String, SCENE_UTTERANCE, self._on_utterance, TRUTH_QOS)
        self.node.create_subscription(String, HEAD_STATUS, self._on_status, STATUS_QOS)
        self._goal_pub = self.node.create_publisher(PoseStamped, HEAD_GOAL, COMMAND_QOS)
        self._pose = PoseStamped
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self.executor.spin, daemon=True)
        self._thread.start()

    def _on_joint(self, msg) -> None:
        if 'neck_yaw' in msg.name:
            with self.lock:
                self.yaws.append((time.monotonic(),
                                  math.degrees(msg.position[list(msg.name).index('neck_yaw')])))

    def _on_utterance(self, msg) -> None:
        with self.lock:
            self.utterances.append((time.monotonic(), msg.data))

    def _on_status(self, msg) -> None:
        with self.lock:
            self.status = json.loads(msg.data)

    def yaw(self) -> float | None:
        """Return the newest neck angle received in degrees, None before the first."""
        with self.lock:
            return self.yaws[-1][1] if self.yaws else None

    def goal_ready(self) -> bool:
        """Return True once the head controller listens to goals."""
        return self._goal_pub.get_subscription_count() > 0

    def send_goal_deg(self, yaw_deg: float) -> None:
        """Ask the head controller to look toward world ``yaw_deg``."""
        msg = self._pose()
        set_yaw(msg.pose.orientation, math.radians(yaw_deg))
        self._goal_pub.publish(msg)

    def close(self) -> None:
        """Stop spinning and shut the context down."""
        self.executor.shutdown(timeout_sec=2.0)
        self._thread.join(timeout=5.0)
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


def wait(predicate, timeout_s: float, what: str, procs=()) -> None:
    """Poll until ``predicate()``; raise RuntimeError naming ``what`` (or a dead process)."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        dead = [p.name for p in procs if not p.running()]
        if dead:
            raise RuntimeError(f'{", ".join(dead)} exited while waiting for {what}')
        if time.monotonic() > deadline:
            raise RuntimeError(f'timed out after {timeout_s:.0f} s waiting for {what}')
        time.sleep(0.05)


def run_condition(name: str, angles: list[float], *, repeats: int, utterances: int,
                  model: str, seed: int, log, domain_id: int,
                  explore_step_deg: float | None = None) -> list[dict]:
    """Run every trial of one condition; return one row per trial."""
    from binaural_ssl.launch import Launcher

    condition = condition_in_room(name, 0.25)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    env.pop('ROS_LOCALHOST_ONLY', None)
    nodes = Launcher(env=env, out=log)
    nodes.add_node('mock_neck_node', required=True)
    nodes.add_node('ssl_node', required=True, params={'model_path': model,
                                                      'min_confidence': 0.6})
    controller = {'mode': 'track'}
    if explore_step_deg is not None:
        controller['explore_step_deg'] = float(explore_step_deg)
    nodes.add_node('head_controller_node', required=True, params=controller)
    monitor = Monitor(domain_id)
    rows = []
    try:
        nodes.start()
        wait(lambda: monitor.goal_ready() and monitor.yaw() is not None, 120.0,
             'the head controller and the mock neck', nodes.processes)
        for repeat in range(repeats):
            for k, world in enumerate(angles):
                monitor.send_goal_deg(0.0)
                wait(lambda: abs(monitor.yaw()) < 1.0, 10.0, 'the head at 0 deg',
                     nodes.processes)
                time.sleep(0.3)   # the last trajectory settles; the goal's state holds
                trial_seed = seed + 1000 * repeat + k
                room = Launcher(env=env, out=log)
                proc = room.add_node('virtual_room_node', module=ROOM_MODULE, params={
                    'loudspeakers_deg': [float(world)], 'speaker_sequence': [0],
                    'utterances_per_speaker': utterances, 'gap_s': 0.6,
                    'start_delay_s': 1.0, 'min_subscribers': 1, 'seed': trial_seed,
                    'speech_db_spl': condition.speech_db_spl,
                    'ego_noise_db_spl': condition.ego_noise_db_spl or 0.0,
                    'rt60_s': condition.rt60_s})
                with monitor.lock:
                    seen = len(monitor.utterances)
                room.start()
                try:
                    wait(lambda: len(monitor.utterances) > seen, 120.0, 'the first sentence',
                         [proc] + nodes.processes)
                    t0 = monitor.utterances[seen][0]
                    wait(lambda: 'playlist finished' in proc.output(), 120.0,
                         'the end of the playlist', [proc] + nodes.processes)
                    end = time.monotonic()
                finally:
                    room.stop()
                with monitor.lock:
                    row = score_trial(world, list(monitor.yaws), t0, end)
                    status = dict(monitor.status)
                row.update({'condition': name, 'repeat': repeat, 'seed': trial_seed,
                            'duration_s': end - t0, 'front_back': status.get('front_back'),
                            'explorations': status.get('explorations')})
                rows.append(row)
                print(f'{name} talker {row["talker_deg"]:+6.0f} deg: {row["outcome"]:6s} final '
                      f'yaw {row["final_yaw_deg"]:+6.1f}, reached after '
                      f'{_seconds(row["reached_s"])} [{row["front_back"]}]', flush=True)
    finally:
        nodes.stop()
        monitor.close()
    return rows


def _seconds(value) -> str:
    return 'never' if value is None else f'{value:.1f} s'


def summarize(rows: list[dict]) -> dict:
    """Return per condition and pooled: shares with intervals, the time to reach per angle."""
    out = {}
    names = list(dict.fromkeys(r['condition'] for r in rows))
    for name in names + (['pooled'] if len(names) > 1 else []):
        mine = [r for r in rows if name in (r['condition'], 'pooled')]
        rear = [r for r in mine if r['rear']]

        def share(flags):
            flags = list(flags)
            low, high = share_interval(sum(flags), len(flags))
            return {'share': sum(flags) / len(flags) if flags else math.nan, 'low': low,
                    'high': high, 'n': len(flags)}

        by_angle = {}
        for r in mine:
            by_angle.setdefault(f'{r["talker_deg"]:g}', []).append(r)
        out[name] = {
            'on_talker_side': share(r['outcome'] == 'talker' for r in mine),
            'rear_on_mirror': share(r['outcome'] == 'mirror' for r in rear),
            'reached_within_6s': share(r['within_6s'] for r in mine),
            'reached_s_median': float(np.median([r['reached_s'] for r in mine
                                                 if r['reached_s'] is not None] or [math.nan])),
            'by_angle': {a: {'reached_s': [x['reached_s'] for x in rs],
                             'outcomes': [x['outcome'] for x in rs]}
                         for a, rs in sorted(by_angle.items(), key=lambda kv: float(kv[0]))},
        }
    return out


def read_trials(path: Path) -> list[dict]:
    """Read the rows of a run's ``trials.csv`` back (one-line error for a bad file)."""
    import csv

    from binaural_ssl.errors import DataFormatError
    from binaural_ssl.lab.experiments.common import is_true

    try:
        with Path(path).open(newline='') as handle:
            rows = list(csv.DictReader(handle))
        for row in rows:
            row['talker_deg'] = float(row['talker_deg'])
            row['rear'] = is_true(row['rear'])
            row['within_6s'] = is_true(row['within_6s'])
            row['reached_s'] = float(row['reached_s']) if row['reached_s'] else None
    except (OSError, KeyError, ValueError) as exc:
        raise DataFormatError(f'{path}: not the trials.csv of a rear benchmark ({exc})') \
            from None
    if not rows:
        raise DataFormatError(f'{path}: no trials')
    return rows


def print_summary(summary: dict) -> None:
    """Print the per-angle table and the targets, met or missed."""
    for name, cond in summary.items():
        print(f'\n{"both heads" if name == "pooled" else condition_in_room(name, 0.25).label}')
        if name != 'pooled':
            print('  talker deg | reached after (s)        | end')
        for angle, item in ({} if name == 'pooled' else cond['by_angle']).items():
            times = ', '.join(_seconds(t) for t in item['reached_s'])
            print(f'  {float(angle):+10.0f} | {times:24s} | {", ".join(item["outcomes"])}')
        side, mirror, fast = (cond['on_talker_side'], cond['rear_on_mirror'],
                              cond['reached_within_6s'])

        def pct(item):
            return (f'{100 * item["share"]:.1f} % [{100 * item["low"]:.1f}-'
                    f'{100 * item["high"]:.1f}] of {item["n"]}')

        def verdict(met, bounded):
            if not met:
                return 'MISSED'
            return 'met' if bounded else 'met on these trials; the interval allows a miss'

        if name == 'pooled':
            times = ''
        else:
            times = f'; median {cond["reached_s_median"]:.1f} s'
        print(f'  ends on the talker (or its limit): {pct(side)} (target >= 95 %: '
              f'{verdict(side["share"] >= 0.95, side["low"] >= 0.95)})')
        print(f'  rear talkers ending on their mirror: {pct(mirror)} (target never: '
              f'{verdict(mirror["share"] == 0, False)})')
        print(f'  reached within {TURN_WITHIN_S:.0f} s: {pct(fast)} (target all: '
              f'{verdict(fast["share"] == 1.0, False)}){times}')


def parse_args(argv):
    """Parse the benchmark's options."""
    parser = argparse.ArgumentParser(prog='binaural-ssl benchmark rear', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument('--quick', action='store_true',
                      help='every 15 deg, both heads, one trial each (default)')
    mode.add_argument('--full', action='store_true', help='three trials per angle and head')
    mode.add_argument('--repeats', type=int, default=None,
                      help='trials per angle and head (another --seed gives other trials)')
    parser.add_argument('--conditions', nargs='+', choices=['icub', 'soundman'],
                        default=['icub', 'soundman'])
    parser.add_argument('--step', type=float, default=15.0, help='talker spacing (deg)')
    parser.add_argument('--utterances', type=int, default=3,
                        help='shipped sentences per trial (about 2 s each)')
    parser.add_argument('--model', default='', help="ssl_node's model (default: shipped)")
    parser.add_argument('--explore-step', type=float, default=None,
                        help="the head controller's explore_step_deg (default: its own; 0: "
                             'off, every estimate taken as frontal)')
    parser.add_argument('--seed', type=int, default=18)
    parser.add_argument('--out', type=Path, default=OUT_DIR / 'benchmarks' / 'rear')
    parser.add_argument('--from-trials', type=Path, default=None,
                        help="print the summary of a run's trials.csv instead of running")
    args = parser.parse_args(argv)
    if not 5.0 <= args.step <= 180.0:
        raise ParameterError(f'--step must be between 5 and 180 deg, got {args.step}')
    if args.repeats is not None and not 1 <= args.repeats <= 20:
        raise ParameterError(f'--repeats must be between 1 and 20, got {args.repeats}')
    if not 1 <= args.utterances <= 10:
        raise ParameterError(f'--utterances must be between 1 and 10, got {args.utterances}')
    return args


@one_line_errors('binaural-ssl benchmark rear')
def main(argv: list[str] | None = None) -> int:
    """Run the trials, print the table and the targets, write trials.csv and summary.json."""
    args = parse_args(argv)
    if args.from_trials is not None:
        print_summary(summarize(read_trials(args.from_trials)))
        return 0
    angles = [float(wrap_deg(a)) for a in np.arange(-180.0 + args.step, 180.0 + 1e-6,
                                                    args.step)]
    repeats = args.repeats or (3 if args.full else 1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    domain_id = private_domain_id()
    print(f'benchmark rear: talkers at {len(angles)} azimuths every {args.step:g} deg, '
          f'{repeats} trial(s) each, heads {", ".join(args.conditions)}, model '
          f'{args.model or "shipped default"}, explore_step_deg '
          f'{"default" if args.explore_step is None else args.explore_step}; node logs in '
          f'{out / "nodes.log"}', flush=True)
    started = time.monotonic()
    rows = []
    with open(out / 'nodes.log', 'w', buffering=1) as log:
        for name in args.conditions:
            rows += run_condition(name, angles, repeats=repeats, utterances=args.utterances,
                                  model=args.model, seed=args.seed, log=log,
                                  domain_id=domain_id, explore_step_deg=args.explore_step)
    summary = summarize(rows)
    write_csv(out / 'trials.csv', rows)
    write_json(out / 'summary.json', {'summary': summary, 'model': args.model,
                                      'explore_step_deg': args.explore_step,
                                      'wall_s': time.monotonic() - started})
    print_summary(summary)
    print(f'\n{len(rows)} trials in {time.monotonic() - started:.0f} s; wrote '
          f'{out / "trials.csv"}, {out / "summary.json"}')
    return 0
