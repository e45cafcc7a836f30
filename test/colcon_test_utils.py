"""
colcon workspaces for tests: build one, and the environment its sourced setup would give.

- ``colcon_build(ws, cmake_args=...)``: ``colcon build`` of ``ws/src`` (colcon is in the test
  extra), failing the test with the build's last lines.
- ``dsv_environment(prefix, package, base)``: ``base`` plus what a package's colcon hooks set,
  the lines ``local_setup.sh`` applies, without a shell.
"""

import os
from pathlib import Path
import subprocess
import sys

import pytest


def colcon_build(ws: Path, *, cmake_args: list[str] = (), env: dict | None = None,
                 timeout_s: float = 600.0) -> Path:
    """Build every package under ``ws/src`` into ``ws/install``; return the install base."""
    colcon = Path(sys.executable).parent / 'colcon'
    if not colcon.is_file():
        pytest.fail(f'{colcon}: colcon is part of the test extra (bash .ci/setup installs it)')
    cmd = [str(colcon), '--log-base', str(ws / 'log'), 'build', '--base-paths', str(ws / 'src'),
           '--build-base', str(ws / 'build'), '--install-base', str(ws / 'install')]
    if cmake_args:
        cmd += ['--cmake-args', *cmake_args]
    build = subprocess.run(cmd, cwd=ws, capture_output=True, text=True, timeout=timeout_s,
                           env=env)
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    return ws / 'install'


def dsv_environment(prefix: Path, package: str, base: dict) -> dict:
    """
    Return ``base`` with the variables a package's colcon hooks set (its ``package.dsv``).

    Each line is ``TYPE;NAME;VALUE`` (VALUE relative to the package's prefix, empty for the
    prefix itself) or ``source;FILE`` of a further ``.dsv`` (other shells' files are the same
    hooks and are skipped), as colcon's ``_local_setup_util`` reads them.
    """
    env = dict(base)

    def read(dsv: Path) -> None:
        for line in dsv.read_text().splitlines():
            kind, _, rest = line.partition(';')
            if kind == 'source':
                if rest.endswith('.dsv'):
                    read(prefix / rest)
                continue
            name, _, value = rest.partition(';')
            values = [str(prefix / v) if v else str(prefix) for v in value.split(';')]
            if kind.endswith('-if-exists'):
                values = [v for v in values if Path(v).exists()]
            old = [p for p in env.get(name, '').split(os.pathsep) if p]
            if kind.startswith('prepend-non-duplicate'):
                env[name] = os.pathsep.join(values + [p for p in old if p not in values])
            elif kind.startswith('append-non-duplicate'):
                env[name] = os.pathsep.join(old + [v for v in values if v not in old])
            elif kind == 'set' or (kind == 'set-if-unset' and name not in env):
                env[name] = values[0]
    read(prefix / 'share' / package / 'package.dsv')
    return env
