"""The runtime never imports the lab: every import statement, lazy ones included."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / 'binaural_ssl'
LAB = 'binaural_ssl.lab'
# The one runtime module that names lab modules: the CLI's command registry, which imports a
# lab command's module by its path only when the user runs that command.
REGISTRY = 'binaural_ssl.cli'
# Run first in a child interpreter: the lab's packages then cannot be imported.
HIDE_LAB = ('import sys\n'
            'class Hide:\n'
            '    def find_spec(self, name, path=None, target=None):\n'
            "        if name.split('.')[0] in ('slab', 'pyroomacoustics', 'h5py', 'matplotlib'):\n"
            "            raise ModuleNotFoundError(f'No module named {name!r}', name=name)\n"
            'sys.meta_path.insert(0, Hide())\n')


def module_name(path: Path) -> str:
    """Return the dotted name of a module file of the package."""
    parts = list(path.relative_to(PACKAGE.parent).with_suffix('').parts)
    return '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)


def is_lab(name: str) -> bool:
    """Tell if a dotted name is the lab or inside it."""
    return name == LAB or name.startswith(LAB + '.')


def uphill_imports(source: str, module: str) -> list[str]:
    """Return ``line: name`` for every import of the lab in a module's source, at any depth."""
    tree = ast.parse(source)
    found = []
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            names = [node.module] + [f'{node.module}.{alias.name}' for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level:     # relative: resolve it
            names = [alias.name for alias in node.names]
        elif (isinstance(node, ast.Constant) and isinstance(node.value, str)
              and module != REGISTRY):
            names = [node.value]                   # importlib.import_module('binaural_ssl.lab')
        found += [f'{node.lineno}: {n}' for n in names if is_lab(n)]
    return found


def runtime_modules() -> list[Path]:
    """Return every module of the package outside the lab."""
    return sorted(p for p in PACKAGE.rglob('*.py') if not is_lab(module_name(p)))


def test_the_runtime_never_imports_the_lab():
    """No runtime module imports (or names for importlib) a module of the lab."""
    uphill = {module_name(p): found for p in runtime_modules()
              if (found := uphill_imports(p.read_text(encoding='utf-8'), module_name(p)))}
    assert uphill == {}


def test_the_check_sees_a_planted_lazy_import():
    """A function-level import of the simulator in a runtime module is caught, and a path."""
    source = ('def f():\n    from binaural_ssl.lab.sim.head import load_head\n'
              "    return importlib.import_module('binaural_ssl.lab.demo.run')\n")
    assert uphill_imports(source, 'binaural_ssl.localization.localizer') == [
        '2: binaural_ssl.lab.sim.head', '2: binaural_ssl.lab.sim.head.load_head',
        '3: binaural_ssl.lab.demo.run']


@pytest.mark.parametrize('module', ['binaural_ssl.nodes.ssl_node', 'binaural_ssl.cli.localize',
                                    'binaural_ssl.speech.pipeline', 'binaural_ssl.cli.bag'])
def test_runtime_modules_import_without_the_labs_packages(module):
    """With slab, pyroomacoustics, h5py and matplotlib hidden, the runtime still imports."""
    import subprocess
    import sys

    code = (HIDE_LAB +
            f'import {module}\n'
            "assert not any(m.startswith('binaural_ssl.lab') for m in sys.modules), "
            "sorted(m for m in sys.modules if m.startswith('binaural_ssl.lab'))\n")
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr


def test_a_lab_command_without_the_lab_packages_is_one_line(tmp_path):
    """binaural-ssl demo with the lab's packages missing: one line, before any node starts."""
    import subprocess
    import sys

    code = HIDE_LAB + ('from binaural_ssl.cli import main\n'
                       f"sys.exit(main(['demo', '--quick', '--out', {str(tmp_path)!r}]))\n")
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 1
    assert result.stderr == ("binaural-ssl demo: error: the Python package 'slab' is not "
                             "installed (the lab's: pip install 'binaural_ssl[lab]'): No module "
                             "named 'slab'\n")
    assert not (tmp_path / 'nodes.log').exists()


@pytest.mark.ros
def test_a_node_missing_a_package_ends_in_one_line(capsys):
    """A node whose construction needs a missing package (the room without slab): one line."""
    from binaural_ssl.nodes.node_main import spin_node

    def make_node():
        raise ModuleNotFoundError('the KEMAR head needs the slab package', name='slab')

    assert spin_node(make_node, name='virtual_room_node', args=[]) == 1
    assert capsys.readouterr().out == (
        "virtual_room_node: error: the Python package 'slab' is not installed (the lab's: pip "
        "install 'binaural_ssl[lab]'): the KEMAR head needs the slab package\n")
