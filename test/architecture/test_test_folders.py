"""
The tests mirror the floors: each folder imports only what its floor has.

``runtime/`` runs on ``pip install .`` alone (no rclpy, no ROS messages, no lab, none of the
lab's packages); ``nodes/`` adds ROS but not the lab; ``lab/``, ``integration/`` and
``architecture/`` may use everything. Every import counts, lazy ones included.
"""

import ast
from pathlib import Path

import pytest
from test_ros_floor import is_ros

TEST = Path(__file__).resolve().parents[1]
FOLDERS = ('runtime', 'nodes', 'lab', 'integration', 'architecture')
LAB_PACKAGES = ('slab', 'pyroomacoustics', 'h5py', 'matplotlib')


def is_lab(name: str) -> bool:
    """Tell if a dotted module name is the lab, inside it, or one of the lab's packages."""
    return (name == 'binaural_ssl.lab' or name.startswith('binaural_ssl.lab.')
            or name.split('.')[0] in LAB_PACKAGES)


def is_node(name: str) -> bool:
    """Tell if a dotted module name is one of the runtime's nodes (they import rclpy)."""
    return name == 'binaural_ssl.nodes' or name.startswith('binaural_ssl.nodes.')


def imports(source: str) -> list[tuple[int, str]]:
    """Return ``(line, name)`` of every absolute import in a source, at any depth."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            found += [(node.lineno, f'{node.module}.{alias.name}') for alias in node.names]
    return found


def off_floor(folder: str, source: str) -> list[str]:
    """Return ``line: name`` of the imports a source in ``folder`` may not make."""
    banned = {'runtime': lambda n: is_ros(n) or is_node(n) or is_lab(n),
              'nodes': is_lab}.get(folder, lambda n: False)
    return [f'{line}: {name}' for line, name in imports(source) if banned(name)]


@pytest.mark.parametrize('folder', ['runtime', 'nodes'])
def test_each_folder_imports_only_its_floor(folder):
    """runtime/ imports neither ROS nor the lab; nodes/ does not import the lab."""
    files = sorted((TEST / folder).glob('*.py'))
    assert files
    found = {path.name: bad for path in files
             if (bad := off_floor(folder, path.read_text(encoding='utf-8')))}
    assert found == {}


def test_the_check_sees_planted_imports():
    """A lazy rclpy import, a node, the simulator and matplotlib are caught where banned."""
    source = ('from binaural_ssl.audio import write_wav\n'
              'def test_x():\n'
              '    from binaural_ssl.lab.sim.render import render_source\n'
              '    import rclpy\n'
              '    from binaural_ssl.nodes.conversions import stereo_to_msg\n'
              '    import matplotlib.pyplot\n')
    assert off_floor('runtime', source) == [
        '3: binaural_ssl.lab.sim.render.render_source', '4: rclpy',
        '5: binaural_ssl.nodes.conversions.stereo_to_msg', '6: matplotlib.pyplot']
    assert off_floor('nodes', source) == ['3: binaural_ssl.lab.sim.render.render_source',
                                          '6: matplotlib.pyplot']
    assert off_floor('lab', source) == []


def test_every_test_file_sits_in_a_floor_folder_with_its_conftest():
    """No test module is left flat in test/; each floor's folder has its conftest.py."""
    assert sorted(p.name for p in TEST.glob('test_*.py')) == []
    assert sorted(p.name for p in TEST.iterdir() if p.is_dir() and p.name != 'data'
                  and not p.name.startswith(('.', '__'))) == sorted(FOLDERS)
    assert all((TEST / folder / 'conftest.py').is_file() for folder in FOLDERS)
    names = [p.name for folder in FOLDERS for p in (TEST / folder).glob('test_*.py')]
    assert len(names) == len(set(names)), 'two test modules share a name (no __init__.py)'
