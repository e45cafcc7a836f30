"""
CPU of the neck-side nodes at rest: ``binaural-ssl benchmark rest [--seconds S]``.

Starts ``mock_neck_node`` and ``head_controller_node`` (their default parameters: joint states
at 100 Hz, nothing to localize) on a private domain, waits out their start-up, then prints
the CPU time each used over ``--seconds`` as a share of one core (from ``/proc/<pid>/stat``).
The target is 3 % each; docs/results.md has the figures.
"""

import argparse
import os
import signal
import subprocess
import sys
import time

from binaural_ssl.lab.benchmarks import one_line_errors

NODES = ('mock_neck_node', 'head_controller_node')
STARTUP_S = 8.0


@one_line_errors('benchmark rest')
def main(argv: list[str] | None = None) -> int:
    """Print each node's CPU share at rest; return 0."""
    from binaural_ssl.lab.demo.run import read_cpu_s
    from binaural_ssl.launch.launcher import node_command

    parser = argparse.ArgumentParser(prog='binaural-ssl benchmark rest',
                                     description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=20.0)
    parser.add_argument('--domain-id', type=int, default=140 + os.getpid() % 90)
    args = parser.parse_args(argv)
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    procs = {name: subprocess.Popen(node_command(name), env=env, stdout=subprocess.DEVNULL,
                                    stderr=subprocess.DEVNULL) for name in NODES}
    try:
        time.sleep(STARTUP_S)
        start = {name: read_cpu_s(p.pid) for name, p in procs.items()}
        t0 = time.monotonic()
        time.sleep(args.seconds)
        elapsed = time.monotonic() - t0
        for name, p in procs.items():
            share = 100.0 * (read_cpu_s(p.pid) - start[name]) / elapsed
            print(f'{name:22s} {share:5.1f} % of one core at rest (over {elapsed:.0f} s)')
    finally:
        for p in procs.values():
            p.send_signal(signal.SIGINT)
        for p in procs.values():
            try:
                p.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                p.kill()
    return 0


if __name__ == '__main__':
    sys.exit(main())
