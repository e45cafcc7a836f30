"""
Node benchmark: SSL latency, CPU per node in the closed loop, iterations to lock by offset.

Prints measured figures (a script, not a test):

1. ``latency``: ``ssl_node`` runs as its own process; this process publishes rendered speech
   (shipped utterances at changing azimuths, fan noise) on ``/audio/stereo`` in real time, in
   1024-frame chunks, and receives ``/ssl/azimuth``. For each estimate the window's last
   sample is located from its stamp (window ends are ``window_s + k hop_s`` after the first
   sample), and the latency is the time from publishing the chunk holding that sample to
   receiving the estimate (two DDS hops included: an upper bound). The node's own figure
   (callback entry of that chunk to publish) is read from the summary line it logs at exit.
2. ``loop``: the closed loop of the demo (virtual room, mock neck, SSL, head controller in
   ``track`` mode, ASR bridge) with a talker alternating between the front loudspeaker and
   loudspeakers at +-30, +-60, +-90 deg (three sentences from each), so each acquisition
   starts at another offset from the nose. Reports the CPU use of every node process (from
   /proc) and, per start offset, the SSL iterations the controller needed to lock and the
   nose-to-talker error at each published SSL window (the paper's Fig. 10a).
3. ``startup``: the demo's node set (``binaural_ssl.lab.demo.run.build_launcher``, ``--quick``),
   launched ``--repeats`` times until the virtual room starts its first utterance and every
   node is ready. Per node:
   process start, imports done, model loaded (``setup`` for nodes without a model) and ready
   (inputs matched; the room: its subscribers are there), from the ready line each node logs
   (``binaural_ssl.nodes.startup``), and the first utterance's start; seconds after the
   command's start. Later runs are placed with their launch at the first run's launch time,
   so the runs compare; with several runs, the median and the range (min-max) of each figure.
"""

import argparse
import json
import os
from pathlib import Path
import re
import sys
import threading
import time

from binaural_ssl.nodes.startup import parse_ready_line, process_start_time_s
import numpy as np

CHUNK_FRAMES = 1024
RATE_HZ = 16000
# Front (index 6) between lateral loudspeakers: start offsets 0, +30, -30, +60, -60, +90, -90,
# +30, -30, +60, -60, +90, -90 deg (track mode faces the talker before it moves).
LOCK_SEQUENCE = (6, 8, 6, 10, 6, 12, 6, 4, 6, 2, 6, 0, 6)
QUICK_LOCK_SEQUENCE = (6, 10, 6)
STARTUP_PHASES = ('start', 'imports', 'model', 'ready')
STAMP_RE = re.compile(r'\[(\d+\.\d+)\] \[')
FIRST_UTTERANCE_RE = re.compile(r'utterance 1/\d+ from loudspeaker')


def _render_speech(duration_s: float, *, rng: np.random.Generator) -> np.ndarray:
    """Return ``(frames, 2)`` float32: shipped utterances at cycling azimuths, with gaps."""
    from binaural_ssl.lab.sim.render import render_source
    from binaural_ssl.lab.sim.tts import load_utterance, shipped_utterances

    pieces, total = [], 0
    utterances = shipped_utterances()
    azimuths = [-60.0, -30.0, 0.0, 30.0, 60.0]
    i = 0
    while total < duration_s * RATE_HZ:
        mono, rate = load_utterance(utterances[i % len(utterances)])
        audio = render_source(mono, source_rate_hz=rate, azimuth_deg=azimuths[i % 5],
                              sample_rate_hz=RATE_HZ, ego_noise_db_spl=45.0, rng=rng)
        gap = 0.003 * rng.standard_normal((int(0.5 * RATE_HZ), 2)).astype(np.float32)
        pieces += [audio, gap]
        total += audio.shape[0] + gap.shape[0]
        i += 1
    return np.concatenate(pieces)[:int(duration_s * RATE_HZ)]


def measure_latency(duration_s: float, *, domain_id: int, out_dir: Path) -> dict:
    """Run ssl_node in a process, stream speech to it in real time, return latency figures."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    from binaural_ssl.launch import Launcher
    from binaural_ssl.nodes.conversions import stereo_to_msg
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from std_msgs.msg import Int16MultiArray

    audio = _render_speech(duration_s, rng=np.random.default_rng(1))
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    log_path = out_dir / 'latency_ssl_node.log'
    log = open(log_path, 'w', buffering=1)
    launcher = Launcher(env=env, out=log)
    launcher.add_node('ssl_node')
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node('latency_probe', context=context)
    received = []
    node.create_subscription(
        PoseWithCovarianceStamped, '/ssl/azimuth',
        lambda msg: received.append((time.time(), msg.header.stamp.sec
                                     + msg.header.stamp.nanosec * 1e-9)),
        QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                   depth=50))
    pub = node.create_publisher(Int16MultiArray, '/audio/stereo', QoSProfile(
        reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=50))
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    published = []
    try:
        launcher.start()
        deadline = time.monotonic() + 60.0
        while pub.get_subscription_count() == 0 or not _matched(node, '/ssl/azimuth'):
            if time.monotonic() > deadline or not launcher.processes[0].running():
                raise RuntimeError(f'ssl_node did not come up; see {log_path}')
            time.sleep(0.05)
        messages = [stereo_to_msg(audio[i:i + CHUNK_FRAMES])
                    for i in range(0, audio.shape[0] - CHUNK_FRAMES + 1, CHUNK_FRAMES)]
        start = time.monotonic()
        for k, msg in enumerate(messages):
            due = start + (k + 1) * CHUNK_FRAMES / RATE_HZ
            time.sleep(max(0.0, due - time.monotonic()))
            published.append(time.time())
            pub.publish(msg)
        time.sleep(1.0)
    finally:
        launcher.stop()
        executor.shutdown(timeout_sec=2.0)
        spinner.join(timeout=5.0)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        log.close()

    window_s, hop_s = _ssl_window(Path('config/ssl_node.yaml'))
    anchor = published[0] - CHUNK_FRAMES / RATE_HZ
    latencies = []
    for receipt, stamp in received:
        k = round((stamp - anchor - window_s) / hop_s)
        end_sample = int(round((window_s + k * hop_s) * RATE_HZ))
        chunk = (end_sample - 1) // CHUNK_FRAMES
        if 0 <= chunk < len(published):
            latencies.append(receipt - published[chunk])
    text = log_path.read_text()
    inside = re.search(r'p50 ([\d.]+) ms, p99 ([\d.]+) ms \(n=(\d+)\)', text)
    result = {'audio_s': len(published) * CHUNK_FRAMES / RATE_HZ, 'estimates': len(received)}
    if latencies:
        ms = np.asarray(latencies) * 1e3
        result.update(end_to_end_p50_ms=float(np.percentile(ms, 50)),
                      end_to_end_p99_ms=float(np.percentile(ms, 99)))
    if inside:
        result.update(in_node_p50_ms=float(inside.group(1)), in_node_p99_ms=float(inside.group(2)))
    return result


def _matched(node, topic: str) -> bool:
    return node.count_publishers(topic) > 0


def _ssl_window(path: Path) -> tuple[float, float]:
    import yaml
    try:
        params = yaml.safe_load(path.read_text())['ssl_node']['ros__parameters']
        return float(params['window_s']), float(params['hop_s'])
    except (OSError, KeyError, TypeError):
        return 0.5, 0.25


def lock_by_offset(timeline) -> list[dict]:
    """
    Return, per loudspeaker turn of the talker, the start offset and the lock figures.

    A turn is a run of utterances with the same talker azimuth. ``iterations_to_lock`` is the
    controller's count (estimates it acted on) for the first new lock in the turn;
    ``errors_deg`` is the nose-to-talker angle at each published SSL window of the turn
    (also the windows the controller skipped while the neck was turning).
    """
    from binaural_ssl.angles import wrap_deg

    turns = []
    for t, _ in timeline.utterances:
        talker = timeline.talker_at(t + 0.2)
        if talker is None:
            continue
        if not turns or abs(turns[-1]['talker_deg'] - talker) > 1e-6:
            turns.append({'start_s': t, 'talker_deg': talker})
    end_s = max([t for t, _ in timeline.yaw] or [0.0])
    rows = []
    for i, turn in enumerate(turns):
        start, stop = turn['start_s'], turns[i + 1]['start_s'] if i + 1 < len(turns) else end_s
        yaw0 = timeline.yaw_at(start)
        before = max([int(s.get('locks', 0)) for t, s in timeline.status if t < start] or [0])
        lock = next((s for t, s in timeline.status
                     if start <= t < stop and s.get('locked') and int(s.get('locks', 0)) > before),
                    None)
        errors = [round(abs(float(wrap_deg(turn['talker_deg'] - timeline.yaw_at(stamp)))), 1)
                  for stamp, _, _ in timeline.ssl if start <= stamp < stop]
        rows.append({'start_offset_deg': None if yaw0 is None else
                     round(float(wrap_deg(turn['talker_deg'] - yaw0)), 1),
                     'talker_deg': turn['talker_deg'],
                     'iterations_to_lock': lock.get('iterations_to_lock') if lock else None,
                     'errors_deg': errors[:8]})
    return rows


def measure_loop(*, quick: bool, domain_id: int, out_dir: Path, rt60_s: float | None) -> dict:
    """Run the closed loop in track mode; return CPU per node and iterations by offset."""
    from binaural_ssl.lab.demo.run import collect_demo, DemoOptions

    options = DemoOptions(out_dir=str(out_dir / 'loop'), mode='track',
                          speaker_sequence=QUICK_LOCK_SEQUENCE if quick else LOCK_SEQUENCE,
                          utterances_per_speaker=3, domain_id=domain_id, rt60_s=rt60_s)
    result = collect_demo(options, stream=open(os.devnull, 'w'), show_status=False)
    return {'cpu': result.cpu, 'lock': lock_by_offset(result.timeline),
            'failure': result.failure}


def _log_stamp_s(line: str) -> float | None:
    """Return the wall-clock stamp of a ROS log line (s since the epoch), or None."""
    found = STAMP_RE.search(line)
    return float(found.group(1)) if found else None


def node_startup(lines, start_s: float | None) -> dict:
    """
    Return one node's start-up as wall-clock times: ``start``, ``imports``, ``model``, ``ready``.

    ``start_s`` is the process start (``/proc``); the phase ends come from the node's ready line
    (cumulated from its own process start); missing phases are left out.
    """
    for line in lines:
        ends = parse_ready_line(line)
        stamp = _log_stamp_s(line)
        if ends is None or stamp is None:
            continue
        origin = start_s if start_s is not None else stamp - ends['peers']
        times = {'start': origin, 'imports': origin + ends['imports'],
                 'ready': origin + ends['peers']}
        loaded = ends.get('model', ends.get('setup'))
        if loaded is not None:
            times['model'] = origin + loaded
        return times
    return {} if start_s is None else {'start': start_s}


def _is_ready(lines) -> bool:
    return any(parse_ready_line(line) is not None for line in list(lines))


def _first_utterance_s(lines) -> float | None:
    return next((_log_stamp_s(line) for line in lines if FIRST_UTTERANCE_RE.search(line)), None)


def measure_startup_once(*, domain_id: int, log_path: Path, timeout_s: float = 90.0) -> dict:
    """
    Launch the demo's node set until the first utterance starts; return wall-clock times.

    ``{'launch': t, 'nodes': {name: {phase: t}}, 'first_utterance': t or None}``.
    """
    from binaural_ssl.lab.demo.run import build_launcher, DemoOptions

    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    env.pop('ROS_LOCALHOST_ONLY', None)
    with open(log_path, 'w', buffering=1) as log:
        launcher = build_launcher(DemoOptions(quick=True, domain_id=domain_id), env=env, log=log)
        room = next(p for p in launcher.processes if p.name == 'virtual_room_node')
        launch_s = time.time()
        try:
            launcher.start()
            starts = {p.name: process_start_time_s(p.pid) for p in launcher.processes}
            deadline = time.monotonic() + timeout_s
            # Polls the logs, not ROS topics: the figures must not wait on this process. The
            # ASR bridge listens before its recognizer is built, so it may be ready later.
            while (_first_utterance_s(list(room.lines)) is None
                   or not all(_is_ready(p.lines) for p in launcher.processes)):
                if time.monotonic() > deadline or not all(p.running() for p in launcher.processes):
                    break
                time.sleep(0.05)
        finally:
            launcher.stop()
    return {'launch': launch_s,
            'nodes': {p.name: node_startup(list(p.lines), starts.get(p.name))
                      for p in launcher.processes},
            'first_utterance': _first_utterance_s(list(room.lines))}


def measure_startup(*, repeats: int, domain_id: int, out_dir: Path,
                    command_start_s: float) -> list[dict]:
    """
    Run :func:`measure_startup_once` ``repeats`` times; return times after the command's start.

    Run k's times are shifted so that its launch lies at the first run's launch time.
    """
    runs = []
    offset_s = None
    for k in range(repeats):
        run = measure_startup_once(domain_id=domain_id,
                                   log_path=out_dir / f'startup_{k + 1}.log')
        if offset_s is None:
            offset_s = run['launch'] - command_start_s
        zero = run['launch'] - offset_s

        def rel(t):
            return None if t is None else round(t - zero, 3)
        runs.append({'launch': rel(run['launch']),
                     'first_utterance': rel(run['first_utterance']),
                     'nodes': {name: {phase: rel(t) for phase, t in times.items()}
                               for name, times in run['nodes'].items()}})
    return runs


def _figure(values: list) -> str:
    """Return ``median [min-max]`` of the known values (one value alone, '-' for none)."""
    known = [v for v in values if v is not None]
    if not known:
        return '-'
    if len(values) == 1:
        return f'{known[0]:.2f}'
    text = f'{np.median(known):.2f} [{min(known):.2f}-{max(known):.2f}]'
    return text if len(known) == len(values) else f'{text} ({len(known)}/{len(values)})'


def print_startup(runs: list[dict]) -> None:
    """Print the start-up timeline (median and range over the runs)."""
    label = 'median [min-max] of ' if len(runs) > 1 else ''
    print(f"start-up of the demo's nodes, s after the command's start ({label}{len(runs)} "
          f'run{"s" if len(runs) > 1 else ""}; launch at {runs[0]["launch"]:.2f} s):')
    columns = ('process start', 'imports done', 'model loaded', 'ready')
    print(f'  {"node":22s} ' + ' '.join(f'{column:>20s}' for column in columns))
    for name in runs[0]['nodes']:
        cells = [_figure([run['nodes'].get(name, {}).get(phase) for run in runs])
                 for phase in STARTUP_PHASES]
        print(f'  {name:22s} ' + ' '.join(f'{cell:>20s}' for cell in cells))
    print(f'  first utterance starts: {_figure([run["first_utterance"] for run in runs])} s')


def _offset_label(offset: float | None) -> str:
    return '   ?' if offset is None else f'{offset:+4.0f}'


def main(argv: list[str] | None = None) -> int:
    """Run the node benchmark and print its figures."""
    parser = argparse.ArgumentParser(prog='binaural-ssl benchmark nodes',
                                     description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--part', choices=('all', 'latency', 'loop', 'startup'), default='all')
    parser.add_argument('--startup', dest='part', action='store_const', const='startup',
                        help='only the start-up timeline (same as --part startup)')
    parser.add_argument('--repeats', type=int, default=3,
                        help='launches of the node set for the start-up timeline (default 3)')
    parser.add_argument('--duration-s', type=float, default=30.0,
                        help='audio streamed for the latency part (s)')
    parser.add_argument('--quick', action='store_true',
                        help='10 s of latency audio and 4 utterances in the loop')
    parser.add_argument('--out', default='out/benchmarks/nodes', help='output directory')
    parser.add_argument('--domain-id', type=int, default=None)
    parser.add_argument('--rt60-s', type=float, default=None,
                        help='reverberation of the virtual room in the loop part (default: '
                             'config/virtual_room_node.yaml, 0.3 s; 0 = free field)')
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error(f'--repeats must be at least 1, got {args.repeats}')
    command_start_s = process_start_time_s() or time.time()
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    from binaural_ssl.lab.demo.run import private_domain_id
    domain_id = args.domain_id if args.domain_id is not None else private_domain_id()
    report = {}
    if args.part in ('all', 'latency'):
        duration = 10.0 if args.quick else args.duration_s
        latency = measure_latency(duration, domain_id=domain_id, out_dir=out_dir)
        report['latency'] = latency
        print(f'ssl_node latency over {latency["audio_s"]:.0f} s of real-time speech '
              f'({latency["estimates"]} estimates):')
        if 'end_to_end_p50_ms' in latency:
            print('  publish of the last chunk of a window -> /ssl/azimuth received: '
                  f'p50 {latency["end_to_end_p50_ms"]:.1f} ms, '
                  f'p99 {latency["end_to_end_p99_ms"]:.1f} ms')
        if 'in_node_p50_ms' in latency:
            print(f'  inside the node (chunk callback -> publish): '
                  f'p50 {latency["in_node_p50_ms"]:.1f} ms, '
                  f'p99 {latency["in_node_p99_ms"]:.1f} ms')
    if args.part in ('all', 'startup'):
        report['startup'] = measure_startup(repeats=args.repeats, domain_id=domain_id,
                                            out_dir=out_dir, command_start_s=command_start_s)
        print_startup(report['startup'])
    if args.part in ('all', 'loop'):
        loop = measure_loop(quick=args.quick, domain_id=domain_id, out_dir=out_dir,
                            rt60_s=args.rt60_s)
        report['loop'] = loop
        print('CPU per node during the closed loop (% of one core):')
        for name, cpu in loop['cpu'].items():
            print(f'  {name:22s} {cpu["percent"]:5.1f} %  ({cpu["cpu_s"]:.1f} s CPU in '
                  f'{cpu["wall_s"]:.0f} s)')
        print('SSL iterations to lock by start offset (track mode, counted by the controller; '
              'nose-to-talker error at the published SSL windows 1..8, deg):')
        for row in loop['lock']:
            errors = ' '.join(f'{e:5.1f}' for e in row['errors_deg'])
            iterations = row['iterations_to_lock']
            print(f'  offset {_offset_label(row["start_offset_deg"])} deg: '
                  f'{"-" if iterations is None else iterations} iterations; errors {errors}')
        if loop['failure']:
            print(f'  (the loop stopped early: {loop["failure"]})')
    (out_dir / 'node_benchmark.json').write_text(json.dumps(report, indent=1))
    print(f'figures written to {out_dir / "node_benchmark.json"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
