"""
A small process launcher (there is no ``ros2 launch`` on PyPI).

Each node runs as its own process, started as
``<node executable> --ros-args --params-file config/<node>.yaml [-p k:=v] [-r from:=to]``.
Every line the children print is prefixed with ``[name]``. Ctrl-C (SIGINT) or SIGTERM to the
launcher is forwarded as SIGINT to every child; a child still running after
``sigint_timeout_s`` gets SIGTERM, then SIGKILL after ``sigterm_timeout_s``. A child that
exits on its own is reported; a ``required`` one brings the others down.
"""

from collections import deque
import ctypes
from dataclasses import dataclass, field
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import threading
import time
from typing import Iterable, Mapping, TextIO

from binaural_ssl.config_files import config_dir
from binaural_ssl.errors import ParameterError
import yaml

POLL_S = 0.05
PR_SET_PDEATHSIG = 1
try:  # looked up before any fork: the child only calls it
    _PRCTL = ctypes.CDLL(None, use_errno=True).prctl
except (OSError, AttributeError):
    _PRCTL = None


# Executables whose console script carries the package's prefix (a venv's bin/ is shared by
# every package); the old names stay as aliases for one release.
PREFIXED = {'bag_player': 'binaural_ssl_bag_player', 'teleop': 'binaural_ssl_teleop'}


def node_command(executable: str, *, module: str | None = None) -> list[str]:
    """
    Return the command that starts a node: its console script, or ``python -m``.

    The console script (``PREFIXED`` names for the generic ones) is looked up next to the
    running interpreter (a venv's ``bin/``) and in a colcon install's ``lib/binaural_ssl/``;
    otherwise the module ``binaural_ssl.nodes.<executable>`` (or ``module``) is run with this
    interpreter.
    """
    bin_dir = Path(sys.executable).parent
    name = PREFIXED.get(executable, executable)
    for script in (bin_dir / name, Path(sys.prefix) / 'lib' / 'binaural_ssl' / name):
        if module is None and script.is_file() and os.access(script, os.X_OK):
            return [str(script)]
    return [sys.executable, '-m', module or f'binaural_ssl.nodes.{executable}']


def cli_command(*args: str) -> list[str]:
    """Return the ``binaural-ssl`` command (console script, else this interpreter) plus args."""
    script = Path(sys.executable).parent / 'binaural-ssl'
    if script.is_file() and os.access(script, os.X_OK):
        base = [str(script)]
    else:
        base = [sys.executable, '-c', 'import sys; from binaural_ssl.cli import main; '
                'sys.exit(main())']
    return base + [str(a) for a in args]


def ros_value(value) -> str:
    """Return ``value`` as the YAML text of a ``-p name:=value`` argument."""
    if isinstance(value, (list, tuple)):
        value = list(value)
    text = yaml.safe_dump(value, default_flow_style=True, width=1 << 30).strip()
    if text.endswith('...'):
        text = text[:-3].strip()
    return text


def _set_parent_death_signal() -> None:
    """In the child: ask Linux to SIGTERM it if the launcher dies (no orphaned nodes)."""
    if _PRCTL is not None:
        _PRCTL(PR_SET_PDEATHSIG, int(signal.SIGTERM))


class RunningFlag(int):
    """A truth value that can also be called (``flag()`` returns it as bool)."""

    def __call__(self) -> bool:
        """Return the flag as bool."""
        return bool(self)


@dataclass
class ManagedProcess:
    """One child process: its name, command, environment and collected output."""

    name: str
    cmd: list[str]
    env: dict | None = None
    required: bool = False
    popen: subprocess.Popen | None = None
    lines: deque = field(default_factory=lambda: deque(maxlen=2000))
    stop_requested: bool = False
    needed_term: bool = False
    needed_kill: bool = False
    _reader: threading.Thread | None = None

    @property
    def pid(self) -> int | None:
        """Give the process id of the child (None before start)."""
        return self.popen.pid if self.popen else None

    @property
    def returncode(self) -> int | None:
        """Return the exit code (negative: killed by that signal), None while running."""
        return None if self.popen is None else self.popen.poll()

    @property
    def running(self) -> 'RunningFlag':
        """
        Tell if the child runs; works as a bare attribute and when called.

        Both idioms are in use, and a bound method would always be true as a bare attribute.
        """
        return RunningFlag(self.popen is not None and self.popen.poll() is None)

    def output(self) -> str:
        """Return everything the child printed so far (stdout and stderr, unprefixed)."""
        return ''.join(self.lines)

    def signal(self, signum: int) -> None:
        """Send ``signum`` to the child's process group, if it still runs."""
        if self.running():
            try:
                os.killpg(self.popen.pid, signum)
            except ProcessLookupError:
                pass


class Launcher:
    """
    Start, watch and stop a set of processes, prefixing their output with their names.

    Parameters
    ----------
    env
        Base environment of the children (default: this process's environment).
    out
        Where prefixed lines go (default ``sys.stdout``).
    sigint_timeout_s, sigterm_timeout_s
        How long to wait after SIGINT before SIGTERM, and after SIGTERM before SIGKILL.

    """

    def __init__(self, *, env: Mapping[str, str] | None = None, out: TextIO | None = None,
                 sigint_timeout_s: float = 5.0, sigterm_timeout_s: float = 3.0):
        if sigint_timeout_s < 0 or sigterm_timeout_s < 0:
            raise ParameterError(
                f'timeouts must be >= 0, got {sigint_timeout_s} and {sigterm_timeout_s}')
        self.env = dict(os.environ if env is None else env)
        self.out = out if out is not None else sys.stdout
        self.sigint_timeout_s = sigint_timeout_s
        self.sigterm_timeout_s = sigterm_timeout_s
        self.processes: list[ManagedProcess] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._reported: set[str] = set()

    # ---- building the set ------------------------------------------------------------
    def add_process(self, name: str, cmd: Iterable[str], *, env: Mapping[str, str] | None = None,
                    required: bool = False) -> ManagedProcess:
        """Add any command as a child named ``name`` (a prefix of its output lines)."""
        if any(p.name == name for p in self.processes):
            raise ParameterError(f'a process named {name!r} was added already')
        cmd = [str(c) for c in cmd]
        if not cmd:
            raise ParameterError(f'process {name!r} has an empty command')
        merged = dict(self.env)
        merged.update(env or {})
        merged.setdefault('PYTHONUNBUFFERED', '1')
        merged.setdefault('RCUTILS_COLORIZED_OUTPUT', '0')
        proc = ManagedProcess(name=name, cmd=cmd, env=merged, required=required)
        self.processes.append(proc)
        return proc

    def add_node(self, executable: str, *, name: str | None = None,
                 params_file: str | Path | None = 'default',
                 params: Mapping[str, object] | None = None,
                 remaps: Mapping[str, str] | None = None, args: Iterable[str] = (),
                 ros_args: Iterable[str] = (), module: str | None = None,
                 env: Mapping[str, str] | None = None,
                 required: bool = False) -> ManagedProcess:
        """
        Add a ROS node: ``<executable> [args] --ros-args --params-file F -p k:=v -r a:=b``.

        ``params_file='default'`` uses ``config_dir()/<executable>.yaml`` when it exists;
        ``None`` passes none. ``params`` override single parameters; ``remaps`` rename topics.
        """
        cmd = node_command(executable, module=module) + list(args) + ['--ros-args']
        if params_file == 'default':
            cfg = config_dir()
            path = cfg / f'{executable}.yaml' if cfg else None
            params_file = path if path is not None and path.is_file() else None
            if params_file is None:
                self._say(f'no config/{executable}.yaml found; {executable} uses its defaults')
        elif params_file is not None and not Path(params_file).is_file():
            raise ParameterError(f'parameter file {params_file} does not exist')
        if params_file is not None:
            cmd += ['--params-file', str(params_file)]
        for key, value in (params or {}).items():
            cmd += ['-p', f'{key}:={ros_value(value)}']
        for src, dst in (remaps or {}).items():
            cmd += ['-r', f'{src}:={dst}']
        cmd += list(ros_args)
        return self.add_process(name or executable, cmd, env=env, required=required)

    # ---- running -----------------------------------------------------------------------
    def _say(self, text: str) -> None:
        """Print a launcher line."""
        with self._lock:
            self.out.write(f'[launcher] {text}\n')
            self.out.flush()

    def _pump(self, proc: ManagedProcess) -> None:
        """Copy a child's output to ``out``, line by line, with its name in front."""
        stream = proc.popen.stdout
        for line in iter(stream.readline, ''):
            if not line.endswith('\n'):
                line += '\n'
            proc.lines.append(line)
            with self._lock:
                self.out.write(f'[{proc.name}] {line}')
                self.out.flush()
        stream.close()

    def start(self) -> None:
        """Start every added process that is not running yet."""
        for proc in self.processes:
            if proc.popen is not None:
                continue
            try:
                proc.popen = subprocess.Popen(
                    proc.cmd, env=proc.env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                    stderr=subprocess.STDOUT, text=True, errors='replace', bufsize=1,
                    start_new_session=True, preexec_fn=_set_parent_death_signal)
            except OSError as exc:
                self.stop()
                raise ParameterError(f'cannot start {proc.name} ({proc.cmd[0]}): {exc}') from None
            proc._reader = threading.Thread(target=self._pump, args=(proc,), daemon=True,
                                            name=f'launcher-{proc.name}')
            proc._reader.start()
            self._say(f'started {proc.name} (pid {proc.pid}): {" ".join(proc.cmd)}')

    def _report_exits(self) -> bool:
        """Report children that exited on their own; return True if a required one did."""
        required_died = False
        for proc in self.processes:
            code = proc.returncode
            if code is None or proc.name in self._reported or proc.stop_requested:
                continue
            self._reported.add(proc.name)
            how = f'was killed by signal {-code}' if code < 0 else f'exited with code {code}'
            self._say(f'{proc.name} {how}' + ('' if code == 0 else ' (died)')
                      + (' and is required: stopping all' if proc.required else ''))
            required_died |= proc.required
        return required_died

    def request_stop(self) -> None:
        """Ask ``wait()`` to return and stop everything (safe from a signal handler)."""
        self._stop.set()

    def wait(self, timeout_s: float | None = None) -> bool:
        """
        Watch the children until all ended, a required one ended, or a stop was requested.

        Returns True if it returned for one of those reasons, False on ``timeout_s``.
        """
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while not self._stop.is_set():
            if self._report_exits():
                return True
            if all(not p.running() for p in self.processes):
                return True
            if deadline is not None and time.monotonic() > deadline:
                return False
            self._stop.wait(POLL_S)
        return True

    def _wait_all(self, procs, timeout_s: float) -> list[ManagedProcess]:
        """Wait up to ``timeout_s`` for ``procs`` to end; return those still running."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and any(p.running() for p in procs):
            time.sleep(0.01)
        return [p for p in procs if p.running()]

    def stop(self) -> dict[str, int | None]:
        """Stop every child: SIGINT, then SIGTERM, then SIGKILL; return name -> exit code."""
        self._report_exits()
        alive = [p for p in self.processes if p.running()]
        for proc in alive:
            proc.stop_requested = True
            proc.signal(signal.SIGINT)
        if alive:
            self._say(f'sent SIGINT to {", ".join(p.name for p in alive)}')
        alive = self._wait_all(alive, self.sigint_timeout_s)
        if alive:
            self._say(f'still running after {self.sigint_timeout_s:g} s: SIGTERM to '
                      f'{", ".join(p.name for p in alive)}')
            for proc in alive:
                proc.needed_term = True
                proc.signal(signal.SIGTERM)
            alive = self._wait_all(alive, self.sigterm_timeout_s)
        if alive:
            names = ', '.join(p.name for p in alive)
            self._say(f'still running after SIGTERM: SIGKILL to {names}')
            for proc in alive:
                proc.needed_kill = True
                proc.signal(signal.SIGKILL)
            self._wait_all(alive, 5.0)
            clean_fastdds_shm()
        for proc in self.processes:
            if proc.popen is not None:
                try:
                    proc.popen.wait(timeout=5.0)
                except subprocess.TimeoutExpired:
                    pass
            if proc._reader is not None:
                proc._reader.join(timeout=2.0)
        return {p.name: p.returncode for p in self.processes}

    def run(self) -> int:
        """
        Start everything, forward Ctrl-C/SIGTERM, stop cleanly; return an exit code.

        0 when the children ended on request (or exited 0 on their own), 1 when one died.
        """
        previous = {}

        def handler(signum, frame):
            self.request_stop()
        for signum in (signal.SIGINT, signal.SIGTERM):
            previous[signum] = signal.signal(signum, handler)
        try:
            self.start()
            self.wait()
            if self._stop.is_set():
                self._say('stop requested')
        finally:
            codes = self.stop()
            for signum, old in previous.items():
                signal.signal(signum, old)
        died = [p.name for p in self.processes
                if not p.stop_requested and codes.get(p.name) not in (0, None)]
        return 1 if died else 0


def clean_fastdds_shm() -> None:
    """Remove Fast DDS shared-memory files left by killed processes (``fastdds shm clean``)."""
    tool = shutil.which('fastdds') or str(Path(sys.executable).parent / 'fastdds')
    if Path(tool).is_file():
        try:
            subprocess.run([tool, 'shm', 'clean'], stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL, timeout=20, check=False)
        except (OSError, subprocess.TimeoutExpired):
            pass
