"""
The one ``main()`` body every node shares (the Jazzy pattern of ros2/demos).

The installed packages' versions are checked first (``binaural_ssl.dependencies``); then
``rclpy.init``; build the node; spin until Ctrl-C or an external shutdown; destroy the node
and ``try_shutdown``. A bad configuration (an ``AuditionError`` from the core's validators, or
a ``ParameterException`` from rclpy) ends the process with one line and exit code 1.
"""

from typing import Callable

from binaural_ssl.dependencies import check_installed
from binaural_ssl.errors import AuditionError, missing_package
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node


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
    rclpy.init(args=args, **init_kwargs)
    node = None
    code = 0
    try:
        node = make_node()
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
