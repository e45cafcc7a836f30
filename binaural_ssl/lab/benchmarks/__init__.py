"""
Benchmark scripts that print figures (not timed tests): ``binaural-ssl benchmark <name>``.

- ``ssl_benchmark``: the biomimetic Localizer against GCC-PHAT, SRP-PHAT and NormMUSIC on
  simulated audio in three conditions (accuracy, errors, front/back confusion, compute cost).
- ``asr_table``: the paper's Table I on our own material (speech recognition).
- ``node_latency``: latency and CPU of the ROS 2 nodes.
- ``activity_gate``: the SSL activity gate's threshold (speech and fan-noise windows published).
- ``ear_snr``: each ear's speech-band SNR as the head turns, in the fan, an external noise and
  babble: what the best yaw buys at most (the physical bound of turning).

Each module exposes ``main(argv: list[str] | None) -> int``.
"""

import functools
import sys

from binaural_ssl.errors import AuditionError


def one_line_errors(prog: str):
    """Wrap a benchmark's ``main``: a user error (``AuditionError``) is one line and exit 1."""
    def wrap(main):
        @functools.wraps(main)
        def run(argv: list[str] | None = None) -> int:
            try:
                return main(argv)
            except AuditionError as exc:
                print(f'{prog}: error: {exc}', file=sys.stderr)
                return 1
        return run
    return wrap
