"""
The one ``main()`` body every node shares (the Jazzy pattern of ros2/demos).

The installed packages' versions are checked first (``binaural_ssl.dependencies``); then
``rclpy.init``; build the node; spin until Ctrl-C or an external shutdown; destroy the node
and ``try_shutdown``. Ctrl-C arrives as ``KeyboardInterrupt`` (rclpy's own signal handler is
off: ours asks a steady wake-up timer to raise it between callbacks), so the node still logs
its summary through a live context (with rclpy's handler every shutdown printed "Failed to
publish log message to rosout"). SIGTERM does the same. A bad configuration (an
``AuditionError`` from the core's validators, or a ``ParameterException`` from rclpy) ends the
process with one line and exit code 1.
"""

import signal
import threading
from typing import Callable

from binaural_ssl.dependencies import check_installed
from binaural_ssl.errors import AuditionError, missing_package
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

WAKE_S = 0.25
"""How often the executor wakes, so that a Ctrl-C is seen within this time."""


_STOP = threading.Event()


def _request_stop(signum, frame) -> None:
    _STOP.set()        # the wake-up timer raises it between callbacks, never inside one


def _wake() -> None:
    if _STOP.is_set():
        raise KeyboardInterrupt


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
        Called with the node before spinning (e.g. to add a wake-up timer).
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
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, _request_stop)
    rclpy.init(args=args, **init_kwargs)
    node = None
    code = 0
    try:
        node = make_node()
        node.create_timer(WAKE_S, _wake, clock=Clock(clock_type=ClockType.STEADY_TIME))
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
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code
