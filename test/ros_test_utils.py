"""
Shared helpers for tests that talk DDS: a private domain, waiting, processes, in-process rclpy.

- ``unique_domain_env()``: a copy of the environment with a ``ROS_DOMAIN_ID`` that no other
  test run on this machine holds (a lock file per id, first choice from the pid) and
  ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``.
- ``wait_for(predicate, timeout_s)``: poll until true; never a fixed sleep.
- ``NodeProcess``: a child process (console script or ``python -m``) on the private domain,
  stopped with SIGINT (then SIGTERM, SIGKILL + ``fastdds shm clean``), its output collected.
- ``wait_until(predicate, timeout_s)``: poll until true; a falsy value on timeout, no raise
  (for ``assert wait_until(...)`` and for waits that may run out).
- ``RosHarness`` and the fixtures ``ros_domain``, ``ros_harness``, ``ros``, ``node_processes``: a
  private rclpy ``Context`` with an executor spinning in a thread, shut down and joined at
  teardown. In-process node tests ``add()`` the nodes under test and use its ``probe`` node
  (``collect()``, ``publisher()``, ``now_s()``).

The ``conftest.py`` of ``nodes/``, ``lab/``, ``integration/`` and ``architecture/`` import the
fixtures their tests use, so a test names a fixture as an argument and nothing else.
"""

import os
from pathlib import Path
import sys
import threading
import time

from binaural_ssl.launch import clean_fastdds_shm, cli_command, Launcher, node_command
from binaural_ssl.launch.domains import reserve_domain_id
import pytest

DOMAIN_MIN, DOMAIN_MAX = 1, 101


def domain_id() -> int:
    """Return this test run's ROS_DOMAIN_ID, reserved with a lock file for the process."""
    return reserve_domain_id(DOMAIN_MIN, DOMAIN_MAX)


def unique_domain_env(base: dict | None = None) -> dict:
    """Return a copy of ``base`` (default ``os.environ``) on this run's private domain."""
    env = dict(os.environ if base is None else base)
    env['ROS_DOMAIN_ID'] = str(domain_id())
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.pop('ROS_LOCALHOST_ONLY', None)
    env.pop('ROS_STATIC_PEERS', None)
    env['PYTHONUNBUFFERED'] = '1'
    env['RCUTILS_COLORIZED_OUTPUT'] = '0'
    return env


def wait_for(predicate, timeout_s: float, *, poll_s: float = 0.01, what: str = 'condition'):
    """Poll ``predicate()`` until it returns a truthy value (returned); fail after timeout."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out after {timeout_s:g} s waiting for {what}')
        time.sleep(poll_s)


def wait_until(predicate, timeout_s: float = 10.0, *, poll_s: float = 0.005):
    """Poll ``predicate()`` until it returns a truthy value (returned); else its last value."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(poll_s)
    return predicate()


class NodeProcess:
    """
    A node (or any command) in its own process on the private domain.

    ``NodeProcess('ssl_node', params={...})`` runs the console script (or ``python -m
    binaural_ssl.nodes.ssl_node``) with ``--ros-args``; ``NodeProcess(cmd=[...])`` runs a
    command as is. ``stop()`` sends SIGINT, then SIGTERM, then SIGKILL (and cleans Fast DDS
    shared memory after a kill) and returns the exit code; ``output()`` returns the log.
    """

    def __init__(self, executable: str | None = None, *, cmd: list[str] | None = None,
                 name: str | None = None, params_file='default', params=None, remaps=None,
                 args=(), env: dict | None = None, sigint_timeout_s: float = 10.0,
                 echo: bool = False):
        if (executable is None) == (cmd is None):
            raise ValueError('give either an executable or a cmd')
        self._launcher = Launcher(env=unique_domain_env(env),
                                  out=sys.stdout if echo else _NullOut(),
                                  sigint_timeout_s=sigint_timeout_s, sigterm_timeout_s=5.0)
        if cmd is not None:
            self.proc = self._launcher.add_process(name or Path(cmd[0]).name, cmd)
        else:
            self.proc = self._launcher.add_node(executable, name=name, params_file=params_file,
                                                params=params, remaps=remaps, args=args)
        self._launcher.start()

    @property
    def returncode(self):
        """Return the exit code, None while running."""
        return self.proc.returncode

    def running(self) -> bool:
        """Return True while the process runs."""
        return self.proc.running()

    def output(self) -> str:
        """Return what the process printed so far."""
        return self.proc.output()

    def wait_for_output(self, text: str, timeout_s: float = 20.0) -> None:
        """Wait until ``text`` appears in the output (fails early if the process ended)."""
        def seen():
            if text in self.output():
                return True
            if not self.running():
                raise AssertionError(f'{self.proc.name} exited ({self.returncode}) before '
                                     f'printing {text!r}:\n{self.output()}')
            return False
        wait_for(seen, timeout_s, what=f'{text!r} from {self.proc.name}')

    def wait(self, timeout_s: float) -> int:
        """Wait for the process to exit by itself and return its code."""
        wait_for(lambda: not self.running(), timeout_s, what=f'{self.proc.name} to exit')
        self._launcher.stop()
        return self.returncode

    def stop(self) -> int | None:
        """Stop the process (SIGINT, then SIGTERM, then SIGKILL) and return its exit code."""
        self._launcher.stop()
        if self.proc.needed_kill:
            clean_fastdds_shm()
        return self.returncode


class _NullOut:
    """A text sink that drops everything (the output is still collected per process)."""

    def write(self, text: str) -> int:
        """Drop ``text``."""
        return len(text)

    def flush(self) -> None:
        """Do nothing."""


class RosHarness:
    """
    A private rclpy Context on the private domain with an executor spinning in a thread.

    ``create_node(name)`` adds a node to the executor; ``add(node)`` spins a node built
    elsewhere (``context=harness.context``); ``probe`` is a node of its own (made on first
    use) that ``collect()`` subscribes with; ``close()`` shuts the executor down, joins the
    thread, destroys the nodes and the context (no daemon thread left spinning).
    """

    wait_until = staticmethod(wait_until)

    def __init__(self):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions
        self._rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id(),
                   signal_handler_options=SignalHandlerOptions.NO)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.nodes = []
        self._probe = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True, name='ros-harness')
        self._thread.start()

    def _spin(self) -> None:
        """Spin until ``close()``."""
        while not self._stop.is_set() and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.02)
            except Exception:  # the context was shut down under us
                if self._stop.is_set() or not self.context.ok():
                    break
                raise

    def create_node(self, name: str, **kwargs):
        """Create a node in the private context and spin it."""
        from rclpy.node import Node
        return self.add(Node(name, context=self.context, **kwargs))

    def add(self, node):
        """Spin ``node`` (made in ``self.context``) too, destroy it at close; return it."""
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    @property
    def probe(self):
        """Return the test's own node ``probe`` (publishers, clients, subscriptions)."""
        if self._probe is None:
            self._probe = self.create_node('probe')
        return self._probe

    def collect(self, msg_type, topic: str, qos=10) -> list:
        """Subscribe the probe to ``topic``; return the list the messages are appended to."""
        received = []
        self.probe.create_subscription(msg_type, topic, received.append, qos)
        return received

    def publisher(self, msg_type, topic: str, qos=10):
        """
        Return a probe publisher of ``topic`` once both ends of every match are up.

        Discovery is not symmetric: the probe's writer may see a node's reader before that
        reader has matched the writer, and best-effort samples sent in between are lost.
        """
        pub = self.probe.create_publisher(msg_type, topic, qos)
        readers = [sub for node in self.nodes if node is not self.probe
                   for sub in node.subscriptions if sub.topic_name == pub.topic_name]
        # Another process's reader may appear late on a busy machine (a node that subscribes
        # after loading its model): wait on the match itself, generously.
        assert wait_until(lambda: pub.get_subscription_count() > 0
                          and all(sub.get_publisher_count() > 0 for sub in readers), 60.0), \
            f'no subscriber matched the probe on {topic}'
        return pub

    def now_s(self) -> float:
        """Return the probe's clock in seconds."""
        return self.probe.get_clock().now().nanoseconds * 1e-9

    def close(self) -> None:
        """Stop spinning, join the thread, destroy the nodes, shut the context down."""
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.executor.shutdown(timeout_sec=1.0)
        for node in self.nodes:
            node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


@pytest.fixture
def ros_domain(monkeypatch) -> int:
    """Put this process on the private domain (env vars rmw reads at init); give its id."""
    for key, value in unique_domain_env().items():
        if key.startswith('ROS_') or key in ('PYTHONUNBUFFERED', 'RCUTILS_COLORIZED_OUTPUT'):
            monkeypatch.setenv(key, value)
    monkeypatch.delenv('ROS_LOCALHOST_ONLY', raising=False)
    return domain_id()


def _closing_harness():
    """Yield a ``RosHarness`` and close it (the body of the harness fixtures)."""
    harness = RosHarness()
    try:
        yield harness
    finally:
        harness.close()


@pytest.fixture
def ros_harness(ros_domain):
    """Give a ``RosHarness`` on the private domain, closed after the test."""
    yield from _closing_harness()


@pytest.fixture
def ros(ros_domain):
    """Give the ``RosHarness`` of an in-process node test (``add``, ``probe``, ``collect``)."""
    yield from _closing_harness()


@pytest.fixture
def node_processes():
    """Give a factory of ``NodeProcess`` (same arguments); every one is stopped afterwards."""
    started = []

    def start(*args, **kwargs) -> NodeProcess:
        proc = NodeProcess(*args, **kwargs)
        started.append(proc)
        return proc
    try:
        yield start
    finally:
        for proc in reversed(started):
            proc.stop()


def python_command(code: str) -> list[str]:
    """Return ``python -c code`` with this interpreter (for trivial child processes)."""
    return [sys.executable, '-c', code]


__all__ = ['NodeProcess', 'RosHarness', 'cli_command', 'domain_id', 'node_command',
           'node_processes', 'python_command', 'ros', 'ros_domain', 'ros_harness',
           'unique_domain_env', 'wait_for', 'wait_until']
