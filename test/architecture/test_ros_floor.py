"""
Only the nodes (and the lab) import rclpy or ROS interfaces: every import, lazy ones included.

The runtime's algorithms, the CLI's runtime commands, the bag reader and the launcher run
without ROS (``pip install .``); ``binaural_ssl/nodes/`` holds the thin rclpy wrappers around
them, and the lab (virtual room, demo, node benchmarks) may start nodes of its own.
"""

import ast
from importlib import metadata
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / 'binaural_ssl'
# Where rclpy may be imported: the nodes, and the lab beside the runtime.
ALLOWED = ('binaural_ssl.nodes', 'binaural_ssl.lab')
# ROS 2's Python packages by name: rclpy and its client libraries, the middleware, rosidl,
# ament, launch, the message build's CMake helpers; interface packages end in _msgs, _srvs,
# _interfaces.
ROS_PREFIXES = ('rclpy', 'rcl', 'rmw', 'rosidl', 'rcutils', 'rcpputils', 'rpyutils', 'ament_',
                'launch', 'fastrtps', 'fastcdr', 'tracetools', 'ros_wheels', 'domain_coordinator',
                'python_cmake_module')
ROS_SUFFIXES = ('_msgs', '_srvs', '_interfaces', '_vendor')


def module_name(path: Path) -> str:
    """Return the dotted name of a module file of the package."""
    parts = list(path.relative_to(PACKAGE.parent).with_suffix('').parts)
    return '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)


def is_ros(name: str) -> bool:
    """Tell if a dotted module name is one of ROS 2's Python packages (or inside one)."""
    top = name.split('.')[0]
    return top.startswith(ROS_PREFIXES) or top.endswith(ROS_SUFFIXES)


def may_import_ros(module: str) -> bool:
    """Tell if a module of the package may import rclpy (the nodes and the lab)."""
    return any(module == allowed or module.startswith(allowed + '.') for allowed in ALLOWED)


def ros_imports(source: str) -> list[str]:
    """Return ``line: name`` for every import of a ROS package in a source, at any depth."""
    found = []
    for node in ast.walk(ast.parse(source)):
        names = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names = [node.module]             # relative imports stay inside the package
        elif (isinstance(node, ast.Constant) and isinstance(node.value, str)
              and ('.' in node.value or node.value == 'rclpy')
              and node.value.replace('.', '').replace('_', '').isalnum()):
            names = [node.value]               # importlib.import_module('std_msgs.msg')
        found += [f'{node.lineno}: {n}' for n in names if is_ros(n)]
    return found


def test_only_the_nodes_and_the_lab_import_ros():
    """No runtime module outside binaural_ssl/nodes/ imports (or names) rclpy or a ROS package."""
    modules = {module_name(p): p for p in sorted(PACKAGE.rglob('*.py'))}
    outside = {name: found for name, path in modules.items() if not may_import_ros(name)
               if (found := ros_imports(path.read_text(encoding='utf-8')))}
    assert outside == {}
    # The rule is not empty: the nodes do import rclpy.
    assert ros_imports((PACKAGE / 'nodes' / 'ssl_node.py').read_text(encoding='utf-8'))


def test_the_check_sees_a_planted_lazy_import():
    """A function-level rclpy import, a message import and an importlib path are caught."""
    source = ('import numpy as np\n'
              'from binaural_ssl.bag import read_raw\n'
              'def play(args):\n'
              '    from rclpy.parameter import Parameter\n'
              '    import std_msgs.msg\n'
              "    return importlib.import_module('sensor_msgs.msg'), 'ros_distro', 'rosbags'\n")
    assert ros_imports(source) == ['4: rclpy.parameter', '5: std_msgs.msg',
                                   '6: sensor_msgs.msg']
    assert not may_import_ros('binaural_ssl.cli.bag') and may_import_ros('binaural_ssl.nodes')
    assert not may_import_ros('binaural_ssl.nodesmith')


@pytest.mark.parametrize('name, ros', [
    ('rclpy.node', True), ('std_msgs.msg', True), ('rcl_interfaces.srv', True),
    ('builtin_interfaces', True), ('rosidl_runtime_py', True), ('launch_ros.actions', True),
    ('rosbags.rosbag2', False), ('binaural_ssl.launch', False), ('numpy', False),
    ('scipy.signal', False)])
def test_ros_names(name, ros):
    """The bag reader's rosbags (pure Python) and the package's own launcher are not ROS."""
    assert is_ros(name) is ros


def test_every_installed_ros_distribution_is_seen_as_ros():
    """What the ros-* distributions installed from PyPI provide, the rule names ROS."""
    provided = set()
    for dist in metadata.distributions():
        if (dist.metadata['Name'] or '').lower().startswith('ros-'):
            provided |= {file.parts[0].split('.')[0] for file in dist.files or ()
                         if file.suffix in ('.py', '.so')
                         and not file.parts[0].endswith(('.dist-info', '.data'))
                         and file.parts[0] not in ('..', 'bin')}
    if not provided:
        pytest.skip('ROS 2 is not installed from PyPI here')
    assert 'rclpy' in provided
    assert sorted(top for top in provided if not is_ros(top)) == []
