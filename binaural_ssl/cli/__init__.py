"""
The ``binaural-ssl`` command: offline tools (simulate, train, localize, recognize, bag, ...).

Each sub-command lives in its own module exposing ``add_arguments(parser)`` and
``run(args) -> int``: the runtime's in ``binaural_ssl.cli`` (localize, recognize, bag), the
lab's in ``binaural_ssl.lab.cli`` (simulate, synthesize, train, experiment, benchmark, demo,
bag record). ``COMMANDS`` names each module by its path and only the chosen one is imported
(``command_module``), so ``binaural-ssl bag info`` does not pay for torch and the runtime never
imports the lab: a lab command whose packages are missing says which, in one line. Any
``AuditionError`` (and a missing file) is printed as one line on stderr with a non-zero exit,
never a traceback.
"""

import argparse
import importlib
import os
import sys

from binaural_ssl.dependencies import check_installed
from binaural_ssl.errors import AuditionError, missing_package

LAB = 'binaural_ssl.lab.cli.'
# name -> (module, one-line help)
COMMANDS = {
    'simulate': (LAB + 'simulate',
                 'render binaural audio with ground truth (one utterance or a scene)'),
    'synthesize': (LAB + 'synthesize',
                   'synthesize the domain corpus with offline TTS voices (cached)'),
    'train': (LAB + 'train',
              'train an SSL model (IC weights + MLP) on simulated or recorded data'),
    'localize': ('binaural_ssl.cli.localize',
                 'localize the talker in a stereo wav, one line per window'),
    'recognize': ('binaural_ssl.cli.recognize', 'recognize domain sentences in a stereo wav'),
    'calibrate': ('binaural_ssl.cli.calibrate',
                  'rejection thresholds for your own domain, from recordings'),
    'bag': ('binaural_ssl.cli.bag', 'rosbag2 tools: record a scene, play, info'),
    'experiment': (LAB + 'experiment',
                   "run the paper's experiments (listening angle, dynamic SSL)"),
    'benchmark': (LAB + 'benchmark', 'print speed and accuracy figures (ssl, asr, nodes)'),
    'demo': (LAB + 'demo', 'closed loop in the virtual room: turn, listen, recognize'),
}
# Sub-commands of runtime commands that are the lab's.
BAG_RECORD = LAB + 'bag_record'

EXIT_USAGE = 2
EXIT_ERROR = 1


def command_module(name: str):
    """
    Import a command's module by its path; a missing package is one ``AuditionError`` line.

    A lab command without the lab's packages (``pip install 'binaural_ssl[lab]'``) ends here.
    """
    try:
        return importlib.import_module(name)
    except ModuleNotFoundError as exc:
        raise missing_package(exc, lab=name.startswith(LAB)) from None


def _top_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='binaural-ssl',
        description='Biomimetic binaural sound source localization and ear-selected, '
                    'domain-constrained speech recognition.')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')
    for name, (_, help_text) in COMMANDS.items():
        sub.add_parser(name, help=help_text, add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``binaural-ssl`` console script."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] not in COMMANDS:
        parser = _top_parser()
        if argv and not argv[0].startswith('-'):
            parser.print_usage(sys.stderr)
            print(f'binaural-ssl: error: unknown command {argv[0]!r}', file=sys.stderr)
            return EXIT_USAGE
        parser.parse_args(argv)
        parser.print_help()
        return 0 if argv else EXIT_USAGE
    name, rest = argv[0], argv[1:]
    module_name, help_text = COMMANDS[name]
    try:
        check_installed()       # a package outside its tested range: one line, nothing loaded
        module = command_module(module_name)
    except AuditionError as exc:
        print(f'binaural-ssl {name}: error: {exc}', file=sys.stderr)
        return EXIT_ERROR
    parser = argparse.ArgumentParser(prog=f'binaural-ssl {name}', description=help_text)
    module.add_arguments(parser)
    args = parser.parse_args(rest)
    try:
        try:
            return int(module.run(args) or 0)
        except ModuleNotFoundError as exc:     # a package a lab command imports when it runs
            raise missing_package(exc, lab=module_name.startswith(LAB)) from None
    except AuditionError as exc:
        print(f'binaural-ssl {name}: error: {exc}', file=sys.stderr)
        return EXIT_ERROR
    except (FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        print(f'binaural-ssl {name}: error: {exc}', file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print(f'binaural-ssl {name}: interrupted', file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader went away (`binaural-ssl localize x.wav --json | head`): stop quietly.
        # Python's recipe: point stdout at devnull so its flush at exit cannot fail again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_ERROR


if __name__ == '__main__':
    sys.exit(main())
