"""
A subscription read in batches by a thread of its own, outside the executor.

For every message the rclpy executor rebuilds and waits on a wait set of all the node's
entities (subscriptions, parameter services, timers, QoS events) and runs the callback as a
task: for ``/joint_states`` at 100 Hz that wake-up costs far more CPU than the callback does.
``PolledSubscription`` keeps its subscription out of the executor (a callback group that no
executor runs) and takes every queued message every ``period_s`` on its own thread, or at once
in :meth:`PolledSubscription.drained`, which a callback that reads what the messages built up
enters first, so it never sees them late. Callbacks run under one re-entrant lock.
"""

from contextlib import contextmanager
import threading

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
    overwritten, as with any KEEP_LAST reader that falls behind.
    """

    def __init__(self, node, msg_type, topic: str, callback, qos, *, period_s: float):
        self.lock = threading.RLock()
        self._callback = callback
        self._period_s = period_s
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
        while not self._stop.wait(self._period_s):
            try:
                with self.lock:
                    self._drain()
            except (InvalidHandle, rclpy_implementation.RCLError):
                return          # the context was shut down under the node

    def close(self) -> None:
        """Stop the thread (before the node is destroyed)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
