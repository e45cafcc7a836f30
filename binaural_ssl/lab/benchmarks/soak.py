"""
A long run of the closed loop: ``binaural-ssl benchmark soak [--minutes N] [--json PATH]``.

Starts the demo's five nodes (:func:`binaural_ssl.lab.demo.run.build_launcher`) on a private
``ROS_DOMAIN_ID``, the virtual room playing its playlist in a loop (``loop: true``) with the
talker moving to the next loudspeaker every ``--per-speaker`` utterances. Every minute it
samples each node process's resident memory (``VmRSS`` in ``/proc/PID/status``) and CPU time
(``utime + stime`` in ``/proc/PID/stat``; the ASR bridge's recognizer child counts as its own
row). After ``--minutes`` it stops the nodes with SIGINT and reads their log
(``<out-dir>/nodes.log``): the SSL node's, the ASR bridge's and the room's summary lines, and
the count of WARN and ERROR lines per node. Printed: per node the RSS after the first minute
(start) and at the end, its growth, the CPU share of one core (median over the minutes after
the first, and the last minute), warnings, errors and exit code; then the loop's totals
(utterances started, ``/asr/result`` by status, chunks published, skipped and lost) and the
most frequent warnings.
"""

import argparse
from collections import Counter
from dataclasses import asdict, dataclass, field
import json
import os
from pathlib import Path
import re
import statistics
import sys
import time

from binaural_ssl.lab.benchmarks import one_line_errors

SAMPLE_S = 60.0
# The SIGINT a node gets at the end: the ASR bridge finishes its queued utterances first.
SIGINT_TIMEOUT_S = 60.0
PER_SPEAKER = 3
# ``[name] [LEVEL] [stamp] [logger]: message`` as the launcher writes the nodes' lines.
LOG_LINE = re.compile(r'^\[(?P<proc>[^\]]+)\] (?:\[(?P<level>DEBUG|INFO|WARN|ERROR|FATAL)\] '
                      r'\[(?P<stamp>[\d.]+)\] \[[^\]]*\]: )?(?P<message>.*)$')
UTTERANCE = re.compile(r'^utterance \d+/\d+ from loudspeaker')
ROOM_SUMMARY = re.compile(r'^(?P<chunks>\d+) chunks published, (?P<skipped>\d+) skipped')
SSL_FIELDS = {'chunks': r'^(\d+) chunks, ', 'published': r'(\d+) estimates published',
              'estimated': r'(\d+) frames estimated lost',
              'lost_chunks': r'(\d+) chunks \(\d+ frames\) lost in transit',
              'lost_frames': r'\d+ chunks \((\d+) frames\) lost in transit',
              'gaps': r'(\d+) gaps'}
ASR_COUNTS = re.compile(r'^(?:\d+ [a-z_]+(?:, |$))+$')


@dataclass
class Sample:
    """One reading of every process: seconds since the start, RSS (kB) and CPU time (s)."""

    t_s: float
    rss_kb: dict = field(default_factory=dict)
    cpu_s: dict = field(default_factory=dict)


def read_rss_kb(pid: int) -> int | None:
    """Return a process's resident set size in kB (``VmRSS``), None if gone."""
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        return None
    return None


def take_sample(launcher, t_s: float) -> Sample:
    """Read RSS and CPU time of every node process and of the ASR bridge's recognizer."""
    from binaural_ssl.lab.demo.run import read_cpu_s, RECOGNIZER, recognizer_children

    sample = Sample(t_s=t_s)
    for proc in launcher.processes:
        if proc.pid is None or not proc.running():
            continue
        sample.rss_kb[proc.name] = read_rss_kb(proc.pid)
        sample.cpu_s[proc.name] = read_cpu_s(proc.pid)
        if proc.name == 'asr_bridge_node':
            children = recognizer_children(proc.pid)
            rss = [read_rss_kb(pid) for pid in children]
            cpu = [read_cpu_s(pid) for pid in children]
            if children and None not in rss and None not in cpu:
                sample.rss_kb[RECOGNIZER] = sum(rss)
                sample.cpu_s[RECOGNIZER] = sum(cpu)
    return sample


def parse_log(lines) -> dict:
    """
    Read the launcher's prefixed log lines; return counts and summaries per process.

    ``{'warnings': {proc: n}, 'errors': {proc: n}, 'tracebacks': {proc: n},
    'warning_texts': {proc: Counter}, 'utterances_started': n, 'results': {status: n},
    'room': {...}, 'ssl': {...}, 'asr': {...}, 'summary_lines': {proc: text}}``;
    a summary a node did not log is absent.
    """
    out = {'warnings': Counter(), 'errors': Counter(), 'tracebacks': Counter(),
           'warning_texts': {}, 'utterances_started': 0,
           'results': {'accepted': 0, 'rejected': 0, 'dropped': 0},
           'room': {}, 'ssl': {}, 'asr': {}, 'summary_lines': {}}
    for raw in lines:
        match = LOG_LINE.match(raw.rstrip('\n'))
        if match is None:
            continue
        proc, level, message = match.group('proc'), match.group('level'), match.group('message')
        if proc == 'launcher':
            continue
        if level == 'WARN':
            out['warnings'][proc] += 1
            # Numbers vary from one warning to the next: group by the words.
            text = re.sub(r'[-+]?\d+(\.\d+)?', '#', message)[:100]
            out['warning_texts'].setdefault(proc, Counter())[text] += 1
        elif level in ('ERROR', 'FATAL'):
            out['errors'][proc] += 1
        elif level is None and message.startswith('Traceback (most recent call last)'):
            out['tracebacks'][proc] += 1
        if level != 'INFO':
            continue
        if proc == 'virtual_room_node':
            if UTTERANCE.match(message):
                out['utterances_started'] += 1
            elif (found := ROOM_SUMMARY.match(message)):
                out['room'] = {k: int(v) for k, v in found.groupdict().items()}
                out['summary_lines'][proc] = message
        elif proc == 'ssl_node' and 'lost in transit' in message:
            found = {k: re.search(p, message) for k, p in SSL_FIELDS.items()}
            out['ssl'] = {k: int(m.group(1)) for k, m in found.items() if m is not None}
            out['summary_lines'][proc] = message
        elif proc == 'asr_bridge_node':
            if message.startswith('heard: '):
                out['results']['accepted'] += 1
            elif message.startswith('dropped'):
                out['results']['dropped'] += 1
            elif message.startswith('rejected') or message.startswith('error'):
                out['results']['rejected'] += 1
            elif ASR_COUNTS.match(message):
                out['asr'] = {name: int(n) for n, name in
                              (part.split(' ', 1) for part in message.split(', '))}
                out['summary_lines'][proc] = message
    return out


def cpu_percents(samples: list[Sample], name: str) -> list[float]:
    """Return a process's CPU share of one core (%) over each interval between samples."""
    shares = []
    for before, after in zip(samples, samples[1:]):
        used = (after.cpu_s.get(name), before.cpu_s.get(name))
        wall = after.t_s - before.t_s
        if None not in used and wall > 0:
            shares.append(100.0 * (used[0] - used[1]) / wall)
    return shares


def build_rows(samples: list[Sample], log: dict, exits: dict | None = None) -> list[dict]:
    """
    Return one row per process: RSS at start and end (MB), growth, CPU %, warnings, errors.

    ``samples[0]`` is taken at launch, ``samples[1]`` after the first minute (the start
    figures: the models are loaded by then); the CPU median is over the intervals after it.
    """
    exits = exits or {}
    names = []
    for sample in samples:
        names += [n for n in sample.rss_kb if n not in names]
    rows = []
    for name in names:
        rss = [s.rss_kb.get(name) for s in samples[1:] if s.rss_kb.get(name) is not None]
        shares = cpu_percents(samples[1:], name)
        start_mb = rss[0] / 1024 if rss else None
        end_mb = rss[-1] / 1024 if rss else None
        owner = name.split(' ')[0]
        rows.append({
            'process': name, 'rss_start_mb': start_mb, 'rss_end_mb': end_mb,
            'rss_growth_mb': None if start_mb is None else end_mb - start_mb,
            'rss_peak_mb': max(rss) / 1024 if rss else None,
            'cpu_median_percent': statistics.median(shares) if shares else None,
            'cpu_end_percent': shares[-1] if shares else None,
            'minutes': len(shares),
            'warnings': log['warnings'].get(name, 0) if owner == name else None,
            'errors': log['errors'].get(name, 0) if owner == name else None,
            'exit': exits.get(name)})
    return rows


def _cell(value, spec: str) -> str:
    """Format ``value`` by ``spec`` (a width first); None is a right-aligned dash."""
    if value is None:
        return '-'.rjust(int(re.match(r'[+]?(\d+)', spec).group(1)))
    return format(value, spec)


def format_report(rows: list[dict], log: dict, *, minutes: float) -> str:
    """Return the printed table and the loop's totals."""
    lines = [f'{"process":30s} {"RSS start":>9s} {"RSS end":>8s} {"growth":>7s} {"peak":>7s} '
             f'{"CPU med":>7s} {"CPU end":>7s} {"warn":>5s} {"error":>5s} {"exit":>4s}',
             f'{"":30s} {"MB":>9s} {"MB":>8s} {"MB":>7s} {"MB":>7s} {"%":>7s} {"%":>7s}']
    for row in rows:
        lines.append(
            f'{row["process"]:30s} {_cell(row["rss_start_mb"], "9.1f")} '
            f'{_cell(row["rss_end_mb"], "8.1f")} {_cell(row["rss_growth_mb"], "+7.1f")} '
            f'{_cell(row["rss_peak_mb"], "7.1f")} {_cell(row["cpu_median_percent"], "7.1f")} '
            f'{_cell(row["cpu_end_percent"], "7.1f")} {_cell(row["warnings"], "5d")} '
            f'{_cell(row["errors"], "5d")} {_cell(row["exit"], "4d")}')
    minutes_run = max((row['minutes'] for row in rows), default=0)
    lines.append(f'RSS start: after the first minute; CPU: share of one core, median over '
                 f'{minutes_run} one-minute intervals after the first, and the last one '
                 f'({minutes:g} min asked)')
    results = log['results']
    lines.append(f'loop: {log["utterances_started"]} utterances started by the room; '
                 f'/asr/result: {results["accepted"]} accepted, {results["rejected"]} rejected, '
                 f'{results["dropped"]} dropped (ASR log lines)')
    room, ssl, asr = log['room'], log['ssl'], log['asr']
    lines.append('virtual room: ' + (f'{room["chunks"]} chunks published, {room["skipped"]} '
                                     'skipped (behind real time)' if room else 'no summary'))
    lines.append('ssl_node: ' + (
        f'{ssl["chunks"]} chunks, {ssl["published"]} estimates, {ssl["lost_chunks"]} chunks '
        f'({ssl["lost_frames"]} frames) lost by the frame counter, '
        f'{ssl.get("estimated", 0)} frames estimated lost by the arrival rate, '
        f'{ssl["gaps"]} gaps' if ssl else 'no summary'))
    lines.append('asr_bridge_node: ' + (', '.join(f'{v} {k}' for k, v in asr.items())
                                        if asr else 'no summary'))
    tracebacks = sum(log['tracebacks'].values())
    if tracebacks:
        lines.append(f'tracebacks: {dict(log["tracebacks"])}')
    for proc, texts in sorted(log['warning_texts'].items()):
        for text, count in texts.most_common(3):
            lines.append(f'warning {proc} x{count}: {text}')
    return '\n'.join(lines)


def run_soak(minutes: float, *, out_dir: Path, per_speaker: int, engine: str | None,
             stream=None) -> dict:
    """Run the loop for ``minutes``, sampling every minute; return samples, log and exits."""
    from binaural_ssl.lab.demo.run import build_launcher, DemoOptions, private_domain_id

    stream = stream or sys.stdout
    out_dir.mkdir(parents=True, exist_ok=True)
    domain_id = private_domain_id()
    options = DemoOptions(out_dir=str(out_dir), utterances_per_speaker=per_speaker,
                          domain_id=domain_id, room_params=(('loop', True),),
                          **({} if engine is None else {'engine': engine}))
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    env.pop('ROS_LOCALHOST_ONLY', None)
    log_path = out_dir / 'nodes.log'
    print(f'benchmark soak: {minutes:g} min of the loop (talker from loudspeakers '
          f'{list(options.sequence)}, {per_speaker} utterances each, looped), recognizer '
          f'{options.engine}, ROS_DOMAIN_ID={domain_id}; node logs in {log_path}',
          file=stream, flush=True)
    samples, failure, exits = [], None, {}
    with open(log_path, 'w', buffering=1) as log:
        launcher = build_launcher(options, env=env, log=log)
        launcher.sigint_timeout_s = SIGINT_TIMEOUT_S
        started = time.monotonic()
        try:
            launcher.start()
            samples.append(take_sample(launcher, 0.0))
            for minute in range(1, int(round(minutes)) + 1):
                while time.monotonic() - started < minute * SAMPLE_S:
                    time.sleep(0.5)
                    dead = [p.name for p in launcher.processes if not p.running()]
                    if dead:
                        failure = f'{", ".join(dead)} exited'
                        break
                if failure:
                    break
                samples.append(take_sample(launcher, time.monotonic() - started))
                last = samples[-1]
                print(f'minute {minute}: ' + ', '.join(
                    f'{name} {rss / 1024:.0f} MB' for name, rss in last.rss_kb.items()
                    if rss is not None), file=stream, flush=True)
        except KeyboardInterrupt:
            failure = 'interrupted'
        finally:
            exits = launcher.stop()
    parsed = parse_log(log_path.read_text(errors='replace').splitlines())
    return {'samples': samples, 'log': parsed, 'exits': exits, 'failure': failure,
            'domain_id': domain_id, 'options': asdict(options),
            'wall_s': time.monotonic() - started}


@one_line_errors('benchmark soak')
def main(argv: list[str] | None = None) -> int:
    """Run the soak, print the table; return 0, or 1 when a node exited early."""
    parser = argparse.ArgumentParser(prog='binaural-ssl benchmark soak',
                                     description=__doc__.split('\n\n')[0])
    parser.add_argument('--minutes', type=int, default=60, help='length of the run (min)')
    parser.add_argument('--per-speaker', type=int, default=PER_SPEAKER,
                        help='utterances from each loudspeaker before the talker moves')
    parser.add_argument('--engine', default=None,
                        help="the ASR bridge's recognizer (default: the demo's)")
    parser.add_argument('--out-dir', default='out/benchmarks/soak', help='where nodes.log goes')
    parser.add_argument('--json', default=None, help='also write the figures to this file')
    args = parser.parse_args(argv)
    if args.minutes < 2 or args.per_speaker < 1:
        parser.error('--minutes must be at least 2 and --per-speaker at least 1')
    run = run_soak(args.minutes, out_dir=Path(args.out_dir), per_speaker=args.per_speaker,
                   engine=args.engine)
    rows = build_rows(run['samples'], run['log'], run['exits'])
    print(format_report(rows, run['log'], minutes=args.minutes), flush=True)
    print(f'wall time {run["wall_s"]:.0f} s; 1-min load {os.getloadavg()[0]:.1f} on '
          f'{os.cpu_count()} cores', flush=True)
    if run['failure']:
        print(f'benchmark soak: stopped early: {run["failure"]}', file=sys.stderr)
    if args.json:
        log = dict(run['log'], warning_texts={p: dict(c) for p, c in
                                              run['log']['warning_texts'].items()})
        Path(args.json).write_text(json.dumps(
            {'minutes': args.minutes, 'rows': rows, 'log': log, 'exits': run['exits'],
             'failure': run['failure'], 'wall_s': run['wall_s'], 'options': run['options'],
             'samples': [asdict(s) for s in run['samples']]}, indent=1, default=str))
    return 1 if run['failure'] else 0


if __name__ == '__main__':
    sys.exit(main())
