"""
The ``ros2 launch`` files start what the package's launcher starts, for the same options.

``launch_ros`` is not on the package index, so the launch API is a recording stand-in: fake
``launch``, ``launch.actions``, ``launch.substitutions`` and ``launch_ros.actions`` modules in
``sys.modules``, with the signatures the files use. Each ``launch/<set>.launch.py`` is built,
its launch arguments set as ``ros2 launch`` would (given values over the declared defaults),
its ``OpaqueFunction`` run, and every ``Node`` compared with the command that
``launch_scripts/<set>.py`` gives its ``Launcher`` for the same options written as a command
line: the executable (a console script of setup.py whose module the launcher runs), the parameter
file, every parameter and every remap. The files were never run under ``ros2 launch`` here.
"""

from pathlib import Path
import re
import runpy
import sys
from types import ModuleType, SimpleNamespace

from audio_common_test_utils import write_bag
from binaural_ssl.lab.bag_record import record_scene
from binaural_ssl.launch import Launcher
from binaural_ssl.launch.sets import _load_script
import numpy as np
import pytest
from scene_test_utils import T0_NS, TinyScene
import yaml

ROOT = Path(__file__).resolve().parents[2]


class _Recorded:
    """A launch action or description that keeps what it was built with."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class _LaunchConfiguration:
    """``launch.substitutions.LaunchConfiguration``: the context's value of the argument."""

    def __init__(self, variable_name, *, default=None):
        self.name = variable_name

    def perform(self, context):
        return context.launch_configurations[self.name]


@pytest.fixture
def fake_launch(monkeypatch):
    """Put the recording stand-in of the launch API in ``sys.modules``."""
    modules = {name: ModuleType(name) for name in (
        'launch', 'launch.actions', 'launch.substitutions', 'launch_ros', 'launch_ros.actions')}
    modules['launch'].LaunchDescription = type('LaunchDescription', (_Recorded,), {})
    for name in ('DeclareLaunchArgument', 'OpaqueFunction', 'Shutdown'):
        setattr(modules['launch.actions'], name, type(name, (_Recorded,), {}))
    modules['launch.substitutions'].LaunchConfiguration = _LaunchConfiguration
    modules['launch_ros.actions'].Node = type('Node', (_Recorded,), {})
    for name, module in modules.items():
        monkeypatch.setitem(sys.modules, name, module)


def console_scripts(monkeypatch) -> dict[str, str]:
    """Return setup.py's console scripts (name -> module) and check its launch data_files."""
    import setuptools
    found = {}
    monkeypatch.setattr(setuptools, 'setup', lambda **kwargs: found.update(kwargs))
    runpy.run_path(str(ROOT / 'setup.py'))
    installed = dict(found['data_files'])['share/binaural_ssl/launch']
    assert sorted(installed) == sorted(f'launch/{p.name}' for p in (ROOT / 'launch').iterdir()
                                       if p.name.endswith('.launch.py'))
    return dict(entry.split(':')[0].split('=') for entry in
                found['entry_points']['console_scripts'])


def launched(name: str, arguments: dict[str, str]) -> tuple[dict, list[dict]]:
    """Return the declared launch arguments (name -> default) and the nodes' keywords."""
    entities = runpy.run_path(str(ROOT / 'launch' / f'{name}.launch.py'))[
        'generate_launch_description']().args[0]
    declared = {e.args[0]: e.kwargs['default_value'] for e in entities
                if type(e).__name__ == 'DeclareLaunchArgument'}
    assert all(default is not None or key in arguments for key, default in declared.items())
    values = {key: default for key, default in declared.items() if default is not None}
    context = SimpleNamespace(launch_configurations={**values, **arguments})
    return declared, [node.kwargs for node in entities[-1].kwargs['function'](context)]


def launcher_commands(name: str, argv: list[str], monkeypatch) -> dict[str, dict]:
    """Return per node what ``launch_scripts/<name>.py`` runs: module, file, params, remaps."""
    started = []
    monkeypatch.setattr(Launcher, 'run', lambda self: started.extend(self.processes) or 0)
    assert _load_script(ROOT / 'launch_scripts' / f'{name}.py').build(argv) == 0
    out = {}
    for proc in started:
        head = proc.cmd[:proc.cmd.index('--ros-args')]
        tail = proc.cmd[proc.cmd.index('--ros-args') + 1:]
        pairs = list(zip(tail[::2], tail[1::2]))
        out[proc.name] = {
            'run': head[head.index('-m') + 1] if '-m' in head else Path(head[0]).name,
            'file': next((v for k, v in pairs if k == '--params-file'), None),
            'params': {k: yaml.safe_load(v) for k, v in
                       (p.split(':=', 1) for f, p in pairs if f == '-p')},
            'remaps': [tuple(p.split(':=', 1)) for f, p in pairs if f == '-r']}
    return out


def long_options(name: str, capsys) -> set[str]:
    """Return the script's options from its --help, as launch argument names."""
    capsys.readouterr()
    with pytest.raises(SystemExit):
        _load_script(ROOT / 'launch_scripts' / f'{name}.py').build(['--help'])
    found = set(re.findall(r'--([a-z][a-z-]+)', capsys.readouterr().out))
    return {option.replace('-', '_') for option in found} - {'help', 'dry_run'}


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    """Give a bag of /audio/stereo (binaural-ssl's own) and one of mgonzs13's AudioStamped."""
    root = tmp_path_factory.mktemp('launch_bags')
    pcm = np.zeros((16000, 2), np.int16)
    return {'own': str(record_scene(TinyScene(np.random.default_rng(1)), root / 'own',
                                    start_time_ns=T0_NS)),
            'audio_common': str(write_bag('mgonzs13', root / 'ac', pcm, rate_hz=16000,
                                          t0_ns=T0_NS))}


CASES = [
    ('robot', {}, []),
    ('robot', {'use_sim_time': 'true', 'audio_common': 'AudioStamped', 'sigint_timeout_s': '2',
               'param': 'head_controller_node:mode:=listen; ssl_node:sample_rate_hz:=48000',
               'remap': '/audio:=/mic/audio'},
     ['--use-sim-time', '--audio-common', 'AudioStamped', '--sigint-timeout-s', '2', '--param',
      'head_controller_node:mode:=listen', '--param', 'ssl_node:sample_rate_hz:=48000',
      '--remap', '/audio:=/mic/audio']),
    ('robot', {'audio_common': 'AudioDataStamped', 'sample_rate_hz': '48000'},
     ['--audio-common', 'AudioDataStamped', '--sample-rate-hz', '48000']),
    ('virtual_room', {}, []),
    ('virtual_room', {'param': 'virtual_room_node:speed:=2.0', 'config_dir': str(ROOT / 'config')},
     ['--param', 'virtual_room_node:speed:=2.0', '--config-dir', str(ROOT / 'config')]),
    ('replay', {'bag': 'own'}, ['--bag', 'own']),
    ('replay', {'bag': 'own', 'neck': 'mock', 'rate': '2.0', 'exit_with_bag': 'true'},
     ['--bag', 'own', '--neck', 'mock', '--rate', '2.0', '--exit-with-bag']),
    ('replay', {'bag': 'audio_common', 'audio_common': 'AudioStamped', 'loop': 'true'},
     ['--bag', 'audio_common', '--audio-common', 'AudioStamped', '--loop']),
]


@pytest.mark.parametrize('name, arguments, argv', CASES)
def test_each_launch_file_starts_what_its_script_starts(name, arguments, argv, bags,
                                                        fake_launch, monkeypatch, capsys):
    """Same nodes, executables, parameter files, parameters and remaps; same options."""
    arguments = {k: bags.get(v, v) if k == 'bag' else v for k, v in arguments.items()}
    argv = [bags.get(a, a) for a in argv]
    scripts = console_scripts(monkeypatch)
    declared, nodes = launched(name, arguments)
    assert set(declared) == long_options(name, capsys)
    expected = launcher_commands(name, argv, monkeypatch)
    assert len(nodes) == len(expected)
    got = {}
    for node in nodes:
        assert node['package'] == 'binaural_ssl' and node['executable'] in scripts
        files = [p for p in node['parameters'] if isinstance(p, str)]
        values = [p for p in node['parameters'] if isinstance(p, dict)]
        got[scripts[node['executable']]] = {
            'file': files[0] if files else None, 'params': values[0] if values else {},
            'remaps': node['remappings']}
        assert node['sigterm_timeout'] == str(sigint_timeout_s(name, arguments))
    runs = {v['run']: v for v in expected.values()}
    runs = {scripts.get(run, run): v for run, v in runs.items()}   # console script -> module
    assert got == {module: {k: v for k, v in spec.items() if k != 'run'}
                   for module, spec in runs.items()}


def sigint_timeout_s(name: str, arguments: dict) -> float:
    """Return the SIGINT timeout a launch should give: replay --exit-with-bag leaves the drain."""
    given = float(arguments.get('sigint_timeout_s', 5))
    if name == 'replay' and arguments.get('exit_with_bag') == 'true':
        return max(given, 30.0 + 5.0)        # replay.py: --drain-timeout-s 30, plus 5 s
    return given


def test_required_nodes_end_the_launch(bags, fake_launch):
    """As the launcher's required nodes: the robot's nodes always, the player with the bag."""
    _, nodes = launched('replay', {'bag': bags['own'], 'exit_with_bag': 'true'})
    assert all(type(n['on_exit']).__name__ == 'Shutdown' for n in nodes)
    _, nodes = launched('replay', {'bag': bags['own']})
    assert [n['executable'] for n in nodes if n['on_exit'] is None] == ['bag_player']
