"""
The one ``main()`` body every node shares (the Jazzy pattern of ros2/demos).

The installed packages' versions are checked first (``binaural_ssl.dependencies``); then
``rclpy.init``; build the node; spin until Ctrl-C or an external shutdown; destroy the node
and ``try_shutdown``. Ctrl-C arrives as ``KeyboardInterrupt`` (rclpy's own signal handler is
off: the signal wakes the executor through a guard condition, whose callback raises it
between callbacks), so the node still logs its summary through a live context (with rclpy's
handler every shutdown printed "Failed to publish log message to rosout"). SIGTERM does the
same. A bad configuration (an ``AuditionError`` from the core's validators, or a
``ParameterException`` from rclpy) ends the process with one line and exit code 1.
"""

import os
import select
import signal
import sys
import threading
from typing import Callable

from binaural_ssl.dependencies import check_installed
from binaural_ssl.errors import AuditionError, missing_package
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_STOP = threading.Event()


def _request_stop(signum, frame) -> None:
    _STOP.set()        # the guard condition raises it between callbacks, never inside one


def _raise_if_stopped() -> None:
    if _STOP.is_set():
        raise KeyboardInterrupt


class _SignalWake:
    """
    Wake the executor when a stop signal arrives, with no timer polling for it.

    The executor waits in C, where Python's handler cannot run; the signal's byte on the
    wakeup fd (``signal.set_wakeup_fd``) releases a thread that sets the stop flag and
    triggers a guard condition, whose callback raises ``KeyboardInterrupt`` in the executor.
    """

    def __init__(self, node: Node):
        self._read_fd, self._write_fd = os.pipe()
        os.set_blocking(self._write_fd, False)
        self._guard = node.create_guard_condition(_raise_if_stopped)
        signal.set_wakeup_fd(self._write_fd, warn_on_full_buffer=False)
        self._thread = threading.Thread(target=self._watch, name='signal wake', daemon=True)
        self._thread.start()
        if _STOP.is_set():      # a signal came while the node was being built
            self._guard.trigger()

    def _watch(self) -> None:
        while True:
            select.select([self._read_fd], [], [])
            signals = os.read(self._read_fd, 64)
            if not signals:
                return
            if any(signum in signals for signum in STOP_SIGNALS):
                _STOP.set()
                self._guard.trigger()

    def close(self) -> None:
        """Stop watching (before the node is destroyed)."""
        signal.set_wakeup_fd(-1)
        os.close(self._write_fd)        # the watcher reads end-of-file and returns
        self._thread.join()
        os.close(self._read_fd)


def log_at_exit(node: Node, text: Callable[[], str]) -> None:
    """Log ``text()`` (a node's summary) at info; at interpreter exit logging may be gone."""
    try:
        node.get_logger().info(text())
    except Exception:   # noqa: B902 - logging may be gone at interpreter exit
        pass


def spin_node(make_node: Callable[[], Node], *, name: str, args: list[str] | None = None,
              before_spin: Callable[[Node], None] | None = None, **init_kwargs) -> int:
    """
    Run one node in this process and return the exit code.

    Parameters
    ----------
    make_node
        Builds the node (after ``rclpy.init``).
    name
        Node name used as the prefix of a start-up error line.
    args
        Command-line arguments for ``rclpy.init`` (``--ros-args ...``).
    before_spin
        Called with the node before spinning (e.g. to add a timer or a callback).
    init_kwargs
        Passed to ``rclpy.init`` (e.g. ``signal_handler_options``).

    """
    try:
        check_installed()       # before rclpy and any model: a package outside its range
    except AuditionError as exc:
        print(f'{name}: error: {exc}', flush=True)
        return 1
    init_kwargs.setdefault('signal_handler_options', SignalHandlerOptions.NO)
    # SIGINT and SIGTERM end the spin as KeyboardInterrupt, also when the shell that started
    # the node in the background left SIGINT ignored.
    for signum in STOP_SIGNALS:
        signal.signal(signum, _request_stop)
    rclpy.init(args=args, **init_kwargs)
    node = wake = None
    code = 0
    try:
        node = make_node()
        wake = _SignalWake(node)
        if before_spin is not None:
            before_spin(node)
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except AuditionError as exc:
        print(f'{name}: error: {exc}', flush=True)
        code = 1
    except ParameterException as exc:
        print(f'{name}: error: invalid parameter: {exc}', flush=True)
        code = 1
    except ModuleNotFoundError as exc:     # e.g. the virtual room without the lab extra
        print(f'{name}: error: {missing_package(exc, lab=True)}', flush=True)
        code = 1
    finally:
        if wake is not None:
            wake.close()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


def run_by_old_name(old: str, new: str, main: Callable[[], int]) -> int:
    """Say on stderr that console script ``old`` is now ``new``, then run ``main()``."""
    print(f'{old}: this name is deprecated and goes in the next release: use {new}',
          file=sys.stderr, flush=True)
    return main()
