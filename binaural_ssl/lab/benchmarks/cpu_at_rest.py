"""
CPU of the neck-side nodes at rest: ``binaural-ssl benchmark rest [--seconds S] [--repeats N]``.

Starts ``mock_neck_node`` and ``head_controller_node`` (their default parameters: joint states
at 100 Hz, nothing to localize) on a private domain, waits out their start-up, then measures
the CPU time each used over ``--seconds`` as a share of one core (from ``/proc/<pid>/stat``).
Each of ``--repeats`` runs starts the pair afresh; the median and the range over the runs are
printed beside the target (3 % each) and the machine's load, which moves the figures (a busy
machine evicts the nodes' caches between ticks). The figures: docs/results.md, 'The nodes:
latency and CPU'.
"""

import argparse
import os
import signal
import statistics
import subprocess
import sys
import time

from binaural_ssl.lab.benchmarks import one_line_errors

NODES = ('mock_neck_node', 'head_controller_node')
STARTUP_S = 8.0
TARGET_PERCENT = 3.0


def measure_once(seconds: float, env: dict) -> dict[str, float]:
    """Start the nodes, return each one's CPU share (% of one core) over ``seconds``."""
    from binaural_ssl.lab.demo.run import read_cpu_s
    from binaural_ssl.launch.launcher import node_command

    procs = {name: subprocess.Popen(node_command(name), env=env, stdout=subprocess.DEVNULL,
                                    stderr=subprocess.DEVNULL) for name in NODES}
    try:
        time.sleep(STARTUP_S)
        start = {name: read_cpu_s(p.pid) for name, p in procs.items()}
        t0 = time.monotonic()
        time.sleep(seconds)
        elapsed = time.monotonic() - t0
        used = {name: read_cpu_s(p.pid) for name, p in procs.items()}
    finally:
        for p in procs.values():
            p.send_signal(signal.SIGINT)
        for p in procs.values():
            try:
                p.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                p.kill()
    if any(value is None for value in used.values()):
        raise RuntimeError('a node exited during the measurement')
    return {name: 100.0 * (used[name] - start[name]) / elapsed for name in NODES}


@one_line_errors('benchmark rest')
def main(argv: list[str] | None = None) -> int:
    """Print each node's CPU share at rest (median and range over the runs); return 0."""
    parser = argparse.ArgumentParser(prog='binaural-ssl benchmark rest',
                                     description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=20.0, help='measured time per run')
    parser.add_argument('--repeats', type=int, default=3, help='runs (fresh nodes each)')
    parser.add_argument('--domain-id', type=int, default=140 + os.getpid() % 90)
    args = parser.parse_args(argv)
    if args.seconds <= 0 or args.repeats < 1:
        parser.error('--seconds must be positive and --repeats at least 1')
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    runs, loads = [], []
    for run in range(args.repeats):
        runs.append(measure_once(args.seconds, env))
        loads.append(os.getloadavg()[0])
        shares = ', '.join(f'{name} {share:.2f} %' for name, share in runs[-1].items())
        print(f'run {run + 1}: {shares}', flush=True)
    print(f'{args.repeats} runs of {args.seconds:.0f} s, 1-min load {min(loads):.1f}-'
          f'{max(loads):.1f} on {os.cpu_count()} cores')
    for name in NODES:
        shares = [run[name] for run in runs]
        median = statistics.median(shares)
        verdict = 'met' if max(shares) < TARGET_PERCENT else (
            'median met' if median < TARGET_PERCENT else 'missed')
        print(f'{name:22s} {median:5.2f} % of one core at rest (range {min(shares):.2f}-'
              f'{max(shares):.2f}; target < {TARGET_PERCENT:g} %: {verdict})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
