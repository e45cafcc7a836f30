"""
A colcon build without ``--symlink-install`` works from its install, as a ROS workspace's does.

The source tree is copied into a temporary workspace's ``src/`` and built with colcon (from the
test extra); every command then runs from ``install/`` with the environment colcon's
generated setup would give it (read from the package's ``.dsv`` hooks: ``local_setup.sh``
applies the same lines), in a folder that is not the checkout, so nothing is found beside the
source.
"""

import json
import os
from pathlib import Path
import shutil
import subprocess
import sys

from binaural_ssl.audio import write_wav
from colcon_test_utils import colcon_build, dsv_environment
import numpy as np
import pytest
from ros_test_utils import wait_for
import soundfile

pytestmark = [pytest.mark.ros, pytest.mark.integration, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = 'binaural_ssl'
# What a checkout holds besides the package's sources: not part of the build
NOT_SOURCE = {'.git', '.venv', '.cache', '.pytest_cache', 'build', 'install', 'log', 'out',
              'docs', 'test', '__pycache__'}


def _copy_source(target: Path) -> None:
    """Copy the package's source tree (no venv, caches, outputs or egg-info) to ``target``."""
    def ignored(folder, names):
        top = Path(folder) == ROOT
        return [n for n in names if n == '__pycache__' or n.endswith('.egg-info')
                or (top and n in NOT_SOURCE)]
    shutil.copytree(ROOT, target, ignore=ignored)


@pytest.fixture(scope='module')
def workspace(tmp_path_factory):
    """Build the package with colcon (no --symlink-install); give (install prefix, env)."""
    ws = tmp_path_factory.mktemp('colcon_ws')
    _copy_source(ws / 'src' / PACKAGE)
    colcon_build(ws)
    prefix = ws / 'install' / PACKAGE
    env = dsv_environment(prefix, PACKAGE, {k: v for k, v in os.environ.items()
                                            if k not in ('PYTHONPATH', 'AMENT_PREFIX_PATH')})
    return prefix, env


def _run(cmd: list[str], env: dict, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True, timeout=240)


def test_the_install_holds_the_package_and_its_data(workspace, tmp_path):
    """The installed copy is the one imported; its data sit inside it, config/ under share/."""
    prefix, env = workspace
    out = _run([sys.executable, '-c', 'import binaural_ssl; print(binaural_ssl.__file__)'],
               env, tmp_path)
    assert out.returncode == 0, out.stderr
    assert Path(out.stdout.strip()).is_relative_to(prefix), out.stdout
    share = prefix / 'share' / PACKAGE
    for name in ('config/domain_sentences.txt', 'config/ssl_node.yaml',
                 'config/scenes', 'launch_scripts/robot.py', 'launch/robot.launch.py',
                 'package.xml'):
        assert (share / name).exists(), name
    for name in ('lib/binaural_ssl/binaural-ssl', 'lib/binaural_ssl/ssl_node'):
        assert os.access(prefix / name, os.X_OK), name


def test_recognize_runs_from_the_install(workspace, tmp_path):
    """`binaural-ssl recognize` from install/ finds its domain and models: the sentence."""
    prefix, env = workspace
    site = next((prefix / 'lib').glob('python3*/site-packages'))
    utterances = site / PACKAGE / 'data' / 'utterances'
    manifest = json.loads((utterances / 'manifest.json').read_text())
    entry = next(u for u in manifest['utterances']
                 if (u['voice'], u['text']) == ('flite_slt', 'pick up the green cup'))
    mono, rate = soundfile.read(str(utterances / entry['file']), dtype='float32')
    pad = np.zeros(int(0.4 * rate), np.float32)
    mono = np.concatenate([pad, mono, pad])
    noise = 0.001 * np.random.default_rng(1).standard_normal((mono.size, 2))
    write_wav(tmp_path / 'talker.wav', np.stack([mono, 0.5 * mono], axis=1) + noise, rate)
    out = _run([str(prefix / 'lib' / PACKAGE / 'binaural-ssl'), 'recognize',
                str(tmp_path / 'talker.wav'), '--json'], env, tmp_path)
    assert out.returncode == 0, out.stderr
    rows = [json.loads(line) for line in out.stdout.splitlines()]
    assert [row['sentence'] for row in rows] == ['pick up the green cup'], out.stdout


def test_a_node_starts_from_the_install_with_its_config(workspace, tmp_path, ros_harness,
                                                        node_processes):
    """robot.py from share/ gives ssl_node the installed YAML; the node comes up over DDS."""
    prefix, env = workspace
    config = prefix / 'share' / PACKAGE / 'config' / 'ssl_node.yaml'
    text = config.read_text()
    assert 'hop_s: 0.25' in text
    config.write_text(text.replace('hop_s: 0.25', 'hop_s: 0.3'))   # only this file says 0.3
    script = prefix / 'share' / PACKAGE / 'launch_scripts' / 'robot.py'
    out = _run([sys.executable, str(script), '--dry-run'], env, tmp_path)
    assert out.returncode == 0, out.stderr
    line = next(line for line in out.stdout.splitlines() if line.startswith('ssl_node: '))
    assert f'--params-file {config}' in line, out.stdout
    ssl = node_processes(cmd=[str(prefix / 'lib' / PACKAGE / 'ssl_node'), '--ros-args',
                              '--params-file', str(config)], env=env)
    ssl.wait_for_output('listening on', timeout_s=60.0)
    assert 'hop 0.3 s' in ssl.output(), ssl.output()
    probe = ros_harness.probe
    wait_for(lambda: probe.count_publishers('/ssl/azimuth') > 0
             and probe.count_subscribers('/audio/stereo') > 0, 30.0,
             what="ssl_node's /ssl/azimuth and /audio/stereo over DDS")
