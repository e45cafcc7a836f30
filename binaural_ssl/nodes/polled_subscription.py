"""
A subscription read in batches by a thread of its own, outside the executor.

For every message the rclpy executor rebuilds and waits on a wait set of all the node's
entities (subscriptions, parameter services, timers, QoS events) and runs the callback as a
task: for ``/joint_states`` at 100 Hz that wake-up costs far more CPU than the callback does.
``PolledSubscription`` keeps its subscription out of the executor (a callback group that no
executor runs) and takes every queued message every ``period_s`` on its own thread, or at once
in :meth:`PolledSubscription.drained`, which a callback that reads what the messages built up
enters first, so it never sees them late. Callbacks run under one re-entrant lock.

The same thread runs the node's periodic work (``every``: a watchdog, a status message) after
its drain, on the monotonic clock, so that a node whose inputs are quiet has no executor
timer waking it: each executor wake-up costs about a millisecond of CPU in rclpy.
"""

from contextlib import contextmanager
import threading
import time
from typing import Callable

from rclpy.callback_groups import CallbackGroup
from rclpy.exceptions import InvalidHandle
from rclpy.impl.implementation_singleton import rclpy_implementation


class _NotExecuted(CallbackGroup):
    """A callback group whose entities no executor waits on or runs."""

    def can_execute(self, entity) -> bool:
        """Return False: the entity is served by its PolledSubscription."""
        return False

    def beginning_execution(self, entity) -> bool:
        """Return False: never run by an executor."""
        return False

    def ending_execution(self, entity) -> None:
        """Do nothing (never run by an executor)."""


class PolledSubscription:
    """
    Take the messages of one subscription every ``period_s`` on a thread; stop with close().

    The queue (the QoS depth) must hold what arrives in ``period_s``: older messages are
    overwritten, as with any KEEP_LAST reader that falls behind. ``every`` holds (period,
    callback) pairs run on the thread after a drain, under the lock, at most once per
    ``period_s``; an exception in one is logged and the thread goes on.
    """

    def __init__(self, node, msg_type, topic: str, callback, qos, *, period_s: float,
                 every: tuple[tuple[float, Callable[[], None]], ...] = ()):
        self.lock = threading.RLock()
        self._callback = callback
        self._period_s = period_s
        self._every = every
        self._logger = node.get_logger()
        self._stop = threading.Event()
        self.subscription = node.create_subscription(
            msg_type, topic, callback, qos, callback_group=_NotExecuted())
        self._thread = threading.Thread(target=self._run, name=f'poll {topic}')
        self._thread.start()

    @contextmanager
    def drained(self):
        """Take every queued message, then hold the lock for the ``with`` block."""
        with self.lock:
            self._drain()
            yield

    def _drain(self) -> None:
        sub = self.subscription
        while True:
            with sub.handle:
                taken = sub.handle.take_message(sub.msg_type, sub.raw)
            if taken is None:
                return
            self._callback(taken[0])

    def _run(self) -> None:
        due_s = [time.monotonic() + period_s for period_s, _ in self._every]
        while not self._stop.wait(self._period_s):
            try:
                with self.lock:
                    self._drain()
                    now_s = time.monotonic()
                    for index, (period_s, callback) in enumerate(self._every):
                        if now_s >= due_s[index]:
                            due_s[index] = max(due_s[index] + period_s, now_s)
                            self._run_periodic(callback)
            except (InvalidHandle, rclpy_implementation.RCLError):
                return          # the context was shut down under the node

    def _run_periodic(self, callback) -> None:
        try:
            callback()
        except (InvalidHandle, rclpy_implementation.RCLError):
            raise
        except Exception as exc:    # noqa: B902 - a bug in one must not stop the thread
            self._logger.error(f'{getattr(callback, "__name__", callback)} failed: '
                               f'{type(exc).__name__}: {exc}', throttle_duration_sec=5.0)

    def close(self) -> None:
        """Stop the thread (before the node is destroyed)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
