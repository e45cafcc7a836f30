"""
``binaural-ssl experiment listening-angle|dynamic-ssl [--quick|--full] [...]``.

Runs one of the paper's experiments (Sec. IV) on the simulator, shows progress, writes a CSV
of every trial and a PNG figure to ``out/experiments/<name>/`` and prints a summary.
``binaural-ssl experiment NAME --help`` lists each experiment's options.
"""

import argparse
import importlib

from binaural_ssl.lab.experiments import EXPERIMENTS

HELP = {
    'listening-angle': 'Sec. IV-A, Figs. 8/9: SER and phoneme distance by loudspeaker angle '
                       'per ear; prints the listening offset',
    'dynamic-ssl': 'Sec. IV-B, Figs. 10/11: closed-loop SSL with the simulated neck; error by '
                   'iteration and iterations to converge',
    'ear-policy': 'the real nodes over DDS, talker at 13 positions: head still (mix or louder '
                  'ear), track, listen (offset or snr); sentences right, false accepts, time to '
                  'sentence',
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add one sub-command per experiment, each with its own options."""
    sub = parser.add_subparsers(dest='experiment', metavar='EXPERIMENT', required=True)
    for name, module_name in EXPERIMENTS.items():
        module = importlib.import_module(f'binaural_ssl.lab.experiments.{module_name}')
        child = sub.add_parser(name, help=HELP[name], description=HELP[name])
        module.add_arguments(child)


def run(args: argparse.Namespace) -> int:
    """Run the chosen experiment."""
    name = EXPERIMENTS[args.experiment]
    module = importlib.import_module(f'binaural_ssl.lab.experiments.{name}')
    return int(module.run(args) or 0)
