"""
The node sets of ``launch_scripts/`` (robot, replay, virtual room) and their shared options.

Every set takes ``--param NODE:NAME:=VALUE`` (one parameter of one node, YAML value),
``--remap FROM:=TO`` (for every node), ``--config-dir DIR`` (where ``<node>.yaml`` live) and
``--dry-run`` (print the commands, start nothing); the robot and replay sets also
``--audio-common TYPE`` (add ``audio_common_relay`` for a driver of audio_common messages).

The ``ros2 launch`` files of ``launch/`` run the same scripts: ``script_parser`` gives a
script's options (its parser stops the script at parsing) and ``script_nodes`` the nodes it
adds (its ``NodeSet.run()`` starts nothing), as ``NodeSpec``s.
"""

import argparse
from contextlib import contextmanager
from dataclasses import dataclass, field
import importlib.util
from pathlib import Path
import sys
from typing import Callable, Iterator

from binaural_ssl.config_files import config_dir
from binaural_ssl.errors import AuditionError, ParameterError
from binaural_ssl.launch.launcher import Launcher
import yaml

ROBOT_NODES = ('ssl_node', 'head_controller_node', 'asr_bridge_node')
# audio_common_relay's inputs -> the driver's topics it reads (binaural_ssl/nodes/topics.py)
AUDIO_COMMON_TOPICS = {'AudioDataStamped': ['/audio_stamped', '/audio_info'],
                       'AudioStamped': ['/audio']}
RELAY = 'audio_common_relay'
RELAY_SCRIPT = 'binaural_ssl_audio_common_relay'
_MODE: dict[str, list | None] = {'collect': None, 'describe': None}


class ScriptParser(argparse.ArgumentParser):
    """A script's parser; while ``script_parser`` reads it, parsing hands it over instead."""

    def parse_args(self, args=None, namespace=None):
        """Parse as usual, or give this parser to ``script_parser``."""
        if _MODE['describe'] is not None:
            _MODE['describe'].append(self)
            raise _Described
        return super().parse_args(args, namespace)


class _Described(Exception):
    """Ends a launch script at parsing (``script_parser``)."""


def common_parser(description: str) -> argparse.ArgumentParser:
    """Return a parser with the options every launch script shares."""
    parser = ScriptParser(description=description)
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


def add_audio_common_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--audio-common TYPE``: the robot's driver publishes audio_common messages."""
    parser.add_argument('--audio-common', choices=sorted(AUDIO_COMMON_TOPICS), default=None,
                        help="relay the driver's audio_common messages to /audio/stereo "
                             '(audio_common_relay; its audio_common_msgs must be installed)')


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


@dataclass
class NodeSpec:
    """One node of a set: what a ``ros2 launch`` file needs to start it as the launcher does."""

    name: str
    executable: str
    params_file: Path | None
    params: dict = field(default_factory=dict)
    remaps: dict = field(default_factory=dict)
    required: bool = False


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
        self.nodes: list[NodeSpec] = []

    @property
    def _names(self) -> list[str]:
        return [node.name for node in self.nodes]

    def add(self, executable: str, *, name: str | None = None, params: dict | None = None,
            remaps: dict | None = None, module: str | None = None,
            required: bool = False) -> None:
        """
        Add a node with its config file, the set's parameters, then the user's overrides.

        ``name`` (default ``executable``) is the node's name, of its ``<name>.yaml`` and of
        ``--param NAME:...``.
        """
        name = name or executable
        merged = dict(params or {})
        merged.update(self.overrides.get(name, {}))
        all_remaps = dict(remaps or {})
        all_remaps.update(self.remaps)
        path = self.config / f'{name}.yaml' if self.config else None
        path = path if path and path.is_file() else None
        self.launcher.add_node(executable, name=name, params_file=path, params=merged,
                               remaps=all_remaps, module=module, required=required)
        self.nodes.append(NodeSpec(name, executable, path, merged, all_remaps, required))

    def add_audio_common_relay(self, input_type: str, *, min_subscribers: int = 0) -> None:
        """
        Add ``audio_common_relay`` for ``input_type`` at the rate the set gives ``ssl_node``.

        ``min_subscribers``: it reads the driver once ``/audio/stereo`` has that many.
        """
        rate = next((node.params['sample_rate_hz'] for node in self.nodes
                     if node.name == 'ssl_node' and 'sample_rate_hz' in node.params), None)
        self.add(RELAY_SCRIPT, name=RELAY, module='binaural_ssl.nodes.audio_common_relay',
                 params={'input': input_type, 'min_subscribers': min_subscribers,
                         **({'sample_rate_hz': rate} if rate is not None else {})},
                 required=True)

    def run(self) -> int:
        """Start and watch the set (or print it with ``--dry-run``); return the exit code."""
        unknown = sorted(set(self.overrides) - set(self._names))
        if unknown:
            raise ParameterError(
                f'--param for node(s) not in this set: {", ".join(unknown)} '
                f'(the set has {", ".join(self._names)})')
        if _MODE['collect'] is not None:
            _MODE['collect'].append(self)
            return 0
        if self.args.dry_run:
            for proc in self.launcher.processes:
                print(f'{proc.name}: {" ".join(proc.cmd)}')
            return 0
        return self.launcher.run()


def _load_script(path: Path):
    """Import a launch script (``launch_scripts/<set>.py``) as a module."""
    spec = importlib.util.spec_from_file_location(f'_binaural_ssl_set_{path.stem}', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@contextmanager
def _mode(name: str) -> Iterator[list]:
    found = []
    _MODE[name] = found
    try:
        yield found
    finally:
        _MODE[name] = None


def script_parser(path: Path) -> argparse.ArgumentParser:
    """Return the parser of the launch script at ``path`` (its ``build`` stops at parsing)."""
    with _mode('describe') as found:
        try:
            _load_script(path).build([])
        except _Described:
            pass
    return found[0]


def script_nodes(path: Path, argv: list[str]) -> tuple[argparse.Namespace, list[NodeSpec]]:
    """Return the options and the nodes that the launch script at ``path`` adds for ``argv``."""
    with _mode('collect') as found:
        _load_script(path).build(argv)
    return found[0].args, found[0].nodes


def main_guard(build: Callable[[], int]) -> int:
    """Run ``build()`` -> exit code, printing an ``AuditionError`` as one line (exit 1)."""
    try:
        return build()
    except AuditionError as exc:
        print(f'{Path(sys.argv[0]).name}: error: {exc}', file=sys.stderr)
        return 1
