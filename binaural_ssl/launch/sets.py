"""
The node sets of ``launch_scripts/`` (robot, replay, virtual room) and their shared options.

Every set takes ``--param NODE:NAME:=VALUE`` (one parameter of one node, YAML value),
``--remap FROM:=TO`` (for every node), ``--config-dir DIR`` (where ``<node>.yaml`` live) and
``--dry-run`` (print the commands, start nothing).
"""

import argparse
from pathlib import Path
import sys

from binaural_ssl.config_files import config_dir
from binaural_ssl.errors import AuditionError, ParameterError
from binaural_ssl.launch.launcher import Launcher
import yaml

ROBOT_NODES = ('ssl_node', 'head_controller_node', 'asr_bridge_node')


def common_parser(description: str) -> argparse.ArgumentParser:
    """Return a parser with the options every launch script shares."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument('--param', action='append', default=[], metavar='NODE:NAME:=VALUE',
                        help='override one parameter of one node (repeatable)')
    parser.add_argument('--remap', action='append', default=[], metavar='FROM:=TO',
                        help='remap a topic in every node (repeatable)')
    parser.add_argument('--config-dir', type=Path, default=None,
                        help='directory of the <node>.yaml parameter files (default config/)')
    parser.add_argument('--sigint-timeout-s', type=float, default=5.0,
                        help='after Ctrl-C, wait this long before SIGTERM (default 5)')
    parser.add_argument('--dry-run', action='store_true',
                        help='print the commands instead of starting them')
    return parser


def parse_params(items: list[str]) -> dict[str, dict[str, object]]:
    """Parse ``NODE:NAME:=VALUE`` items into ``{node: {name: value}}`` (values are YAML)."""
    out: dict[str, dict[str, object]] = {}
    for item in items:
        head, sep, value = item.partition(':=')
        node, colon, name = head.partition(':')
        if not sep or not colon or not node or not name:
            raise ParameterError(f'--param must look like NODE:NAME:=VALUE, got {item!r}')
        try:
            out.setdefault(node, {})[name] = yaml.safe_load(value)
        except yaml.YAMLError:
            raise ParameterError(f'--param {item!r}: the value is not valid YAML') from None
    return out


def parse_remaps(items: list[str]) -> dict[str, str]:
    """Parse ``FROM:=TO`` items."""
    out = {}
    for item in items:
        src, sep, dst = item.partition(':=')
        if not sep or not src or not dst:
            raise ParameterError(f'--remap must look like FROM:=TO, got {item!r}')
        out[src] = dst
    return out


class NodeSet:
    """Collect nodes with their parameters, then run (or print) them with a ``Launcher``."""

    def __init__(self, args: argparse.Namespace):
        self.args = args
        self.overrides = parse_params(args.param)
        self.remaps = parse_remaps(args.remap)
        self.config = args.config_dir or config_dir()
        if args.config_dir is not None and not args.config_dir.is_dir():
            raise ParameterError(f'--config-dir {args.config_dir} is not a directory')
        if args.sigint_timeout_s < 0:
            raise ParameterError(f'--sigint-timeout-s must be >= 0, got {args.sigint_timeout_s}')
        self.launcher = Launcher(sigint_timeout_s=args.sigint_timeout_s)
        self._names = []

    def add(self, executable: str, *, params: dict | None = None, remaps: dict | None = None,
            module: str | None = None, required: bool = False) -> None:
        """Add a node with its config file, the set's parameters, then the user's overrides."""
        merged = dict(params or {})
        merged.update(self.overrides.get(executable, {}))
        all_remaps = dict(remaps or {})
        all_remaps.update(self.remaps)
        path = self.config / f'{executable}.yaml' if self.config else None
        self.launcher.add_node(executable, params_file=path if path and path.is_file() else None,
                               params=merged, remaps=all_remaps, module=module,
                               required=required)
        self._names.append(executable)

    def run(self) -> int:
        """Start and watch the set (or print it with ``--dry-run``); return the exit code."""
        unknown = sorted(set(self.overrides) - set(self._names))
        if unknown:
            raise ParameterError(
                f'--param for node(s) not in this set: {", ".join(unknown)} '
                f'(the set has {", ".join(self._names)})')
        if self.args.dry_run:
            for proc in self.launcher.processes:
                print(f'{proc.name}: {" ".join(proc.cmd)}')
            return 0
        return self.launcher.run()


def main_guard(build) -> int:
    """Run ``build()`` -> exit code, printing an ``AuditionError`` as one line (exit 1)."""
    try:
        return build()
    except AuditionError as exc:
        print(f'{Path(sys.argv[0]).name}: error: {exc}', file=sys.stderr)
        return 1
