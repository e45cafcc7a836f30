"""
``binaural-ssl benchmark ssl|asr|nodes [args]``: print speed and accuracy figures.

Each benchmark is a module ``binaural_ssl.lab.benchmarks.<module>`` with ``main(argv) -> int``;
the arguments after the benchmark's name are passed to it unchanged (``binaural-ssl benchmark
ssl --help`` lists them).
"""

import argparse
import importlib

from binaural_ssl.errors import AuditionError

BENCHMARKS = {
    'ssl': ('ssl_benchmark', 'biomimetic SSL against GCC-PHAT, SRP-PHAT and NormMUSIC'),
    'ssl-noise': ('ssl_noise_source', 'the localizer against a steady directional noise source '
                                      '(capture of the estimate; channel SNR masking)'),
    'rooms': ('room_benchmark', 'the localizer in rooms drawn from a region no training '
                                'recipe renders'),
    'asr': ('asr_table', "the paper's Table I on our material (WER, SER, rejection, RTF)"),
    'nodes': ('node_latency', 'latency, CPU and start-up timeline of the ROS 2 nodes'),
    'asr-latency': ('asr_latency', 'end of speech to /asr/sentence in the loop, split by '
                                   'stage; no loss at 2x and 4x real time'),
    'gate': ('activity_gate', "the SSL activity gate's threshold: speech and fan-noise windows "
                              'published'),
    'domain': ('domain_scaling', 'recognition time and memory for domains of 1k to 100k '
                                 'sentences'),
    'faults': ('faults', 'hostile files and a killed recognizer: one line, no hang, no loss'),
    'rear': ('rear_talkers', 'talkers all around the head over DDS: the head ends on their side, '
                             'time to face them'),
    'rest': ('cpu_at_rest', 'CPU of the mock neck and the head controller at rest'),
    'ear-snr': ('ear_snr', "each ear's speech-band SNR as the head turns, in three noise fields: "
                           'what the best yaw buys'),
    'far-hour': ('far_per_hour', 'false accepts per hour of continuous non-domain audio '
                                 '(speech, babble, music, the fan) through the detector and '
                                 'the recognizer'),
    'soak': ('soak', 'an hour of the looped virtual-room loop: RSS and CPU per node, losses, '
                     'warnings'),
}


class BenchmarkUnavailable(AuditionError):
    """The module of a benchmark is not installed in this tree."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the benchmark's name and pass everything after it through."""
    parser.add_argument('benchmark', choices=list(BENCHMARKS),
                        help='; '.join(f'{k}: {v[1]}' for k, v in BENCHMARKS.items()))
    parser.add_argument('args', nargs=argparse.REMAINDER,
                        help="the benchmark's own arguments (see binaural-ssl benchmark NAME -h)")


def run(args: argparse.Namespace) -> int:
    """Import the chosen benchmark module and run its ``main``."""
    module_name = BENCHMARKS[args.benchmark][0]
    qualified = f'binaural_ssl.lab.benchmarks.{module_name}'
    try:
        module = importlib.import_module(qualified)
    except ModuleNotFoundError as exc:
        if exc.name == qualified:
            raise BenchmarkUnavailable(
                f'the {args.benchmark!r} benchmark ({qualified}) is not part of this '
                'installation') from None
        raise BenchmarkUnavailable(
            f'the {args.benchmark!r} benchmark needs {exc.name}, which is missing') from None
    return int(module.main(list(args.args)) or 0)
