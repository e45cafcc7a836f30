"""
Start-up timeline of a node process: process start, imports done, model loaded, ready.

Each node keeps a :class:`StartupTimer` and logs one INFO line when it is ready, e.g.
``ready in 3.21 s (imports 1.10 s, model 1.80 s, peers 0.31 s)``. The phases follow each
other: ``imports`` runs from the process start (read from ``/proc``, so the interpreter's own
start-up counts) to the node's constructor, ``model`` (or ``setup`` for nodes without one) to
the end of loading, ``peers`` to the moment the node's inputs are matched by a publisher (the
virtual room: its audio has the subscribers it waits for). ``binaural-ssl benchmark nodes
--startup`` reads these lines (:func:`parse_ready_line`) to print the timeline of a launch.
"""

import os
from pathlib import Path
import re
import time
from typing import Callable

READY_RE = re.compile(r'ready in (?P<total>[\d.]+) s \((?P<phases>[^)]*)\)')
PHASE_RE = re.compile(r'(?P<name>[a-z]+) (?P<seconds>[\d.]+) s')
MATCH_POLL_S = 0.02
MATCH_FAST_S = 3.0
MATCH_SLOW_POLL_S = 0.5
"""Poll every MATCH_POLL_S for MATCH_FAST_S, then every MATCH_SLOW_POLL_S: a node left
without a peer (the head controller at rest, with no SSL node) should not wake 50 times a
second for it."""


def process_start_time_s(pid: int | str = 'self') -> float | None:
    """
    Return when a process started, in seconds since the epoch (None if unknown).

    Linux gives the start in clock ticks since boot (``/proc/<pid>/stat`` field 22); the boot
    clock converts it to wall time, to 1/CLK_TCK (10 ms).
    """
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
        ticks = int(fields[19])
        since_start_s = time.clock_gettime(time.CLOCK_BOOTTIME) - ticks / os.sysconf('SC_CLK_TCK')
    except (OSError, IndexError, ValueError, AttributeError):
        return None
    return time.time() - since_start_s


class StartupTimer:
    """
    Record the phases of a node's start-up and format its ready line.

    Create it first thing in the node's constructor: the ``imports`` phase ends there.
    """

    def __init__(self) -> None:
        now = time.time()
        start = process_start_time_s()
        self.start_s = start if start is not None and start <= now else now
        self.phases: list[tuple[str, float]] = [('imports', now)]
        self.ready = False

    def mark(self, phase: str) -> None:
        """End ``phase`` now (the next phase starts here); a phase is only marked once."""
        if all(name != phase for name, _ in self.phases):
            self.phases.append((phase, time.time()))

    def ready_line(self) -> str:
        """End the ``peers`` phase, flag the node ready and return its one-line summary."""
        self.mark('peers')
        self.ready = True
        durations, previous = [], self.start_s
        for name, end_s in self.phases:
            durations.append(f'{name} {max(end_s - previous, 0.0):.2f} s')
            previous = end_s
        return f'ready in {previous - self.start_s:.2f} s ({", ".join(durations)})'


def log_when_matched(node, timer: StartupTimer, matched: Callable[[], bool],
                     on_ready: Callable[[], None] | None = None) -> None:
    """
    Log ``timer``'s ready line once ``matched()`` holds (e.g. every input has a publisher).

    Under ``use_sim_time`` the node's clock must also run (a ``/clock`` came; the bag player
    sends the bag's start while it waits): before, the node drops the audio it reads.
    ``on_ready`` is called then, just before ``~/ready`` says true.

    The same moment goes out on the node's latched ready state ``~/ready`` (std_msgs/Bool,
    reliable, transient local, depth 1: false from now, true once ready), which the bag
    player waits for before it plays (``nodes.bag_player``): it is set from the executor,
    so the node then reads its inputs. A steady-clock timer checks the counts (sim time may not
    run yet) and is destroyed as soon as the line is logged; until then it costs one count
    query and one executor wake-up per tick, so after ``MATCH_FAST_S`` it ticks every
    ``MATCH_SLOW_POLL_S`` (the ``peers`` phase of a node whose peers come that late is known
    to that precision).
    """
    from binaural_ssl.nodes.topics import READY, STATUS_QOS
    from rclpy.clock import Clock, ClockType
    from std_msgs.msg import Bool

    slow_after = time.monotonic() + MATCH_FAST_S
    ready_pub = node.create_publisher(Bool, READY, STATUS_QOS)
    ready_pub.publish(Bool(data=False))

    def check() -> None:
        if timer.ready or not matched() or not node.get_clock().now().nanoseconds:
            if poll.timer_period_ns < MATCH_SLOW_POLL_S * 1e9 and time.monotonic() > slow_after:
                poll.timer_period_ns = int(MATCH_SLOW_POLL_S * 1e9)
            return
        node.get_logger().info(timer.ready_line())
        if on_ready is not None:
            on_ready()
        ready_pub.publish(Bool(data=True))
        node.destroy_timer(poll)

    poll = node.create_timer(MATCH_POLL_S, check, clock=Clock(clock_type=ClockType.STEADY_TIME))


READY_GRACE_S = 2.0
"""A subscriber whose node offers no ready state within this long of being seen is another
package's, taken as ready once subscribed."""


class SubscribersReady:
    """
    Whether publishers have their subscribers and each subscribing node says it is ready.

    A matched subscription is not enough: a node may read its inputs seconds later (the ASR
    bridge loads its recognizer). So each subscribing node's latched ``<node>/ready``
    (``log_when_matched``) must say true; a node that offers none within ``READY_GRACE_S`` of
    being seen is taken as ready once subscribed. ``check()`` polls (the ready states arrive
    through ``node``'s executor); ``names`` and ``waiting`` say who was seen and who is awaited.
    """

    def __init__(self, node, publishers, min_subscribers: int) -> None:
        from binaural_ssl.nodes.topics import STATUS_QOS

        self._node, self._pubs, self._min = node, list(publishers), min_subscribers
        self._qos = STATUS_QOS
        self._ready: dict[str, list] = {}   # node -> [state (None: none seen), seen, sub]
        self.waiting: list[str] = []

    @property
    def names(self) -> list[str]:
        """Return the full names of the subscribing nodes seen so far."""
        return sorted(self._ready)

    def check(self) -> bool:
        """Return whether every publisher has its subscribers, each of whose node is ready."""
        from std_msgs.msg import Bool

        subscribed = all(p.get_subscription_count() >= self._min for p in self._pubs)
        nodes = self._subscriber_nodes()
        for name in (nodes or set()) - set(self._ready):
            entry = self._ready[name] = [None, time.monotonic(), None]
            entry[2] = self._node.create_subscription(
                Bool, f'{name}/ready', self._callback(entry), self._qos)
        self.waiting = sorted(name for name, (state, seen, sub) in self._ready.items()
                              if not state and (state is not None or sub.get_publisher_count()
                                                or time.monotonic() - seen < READY_GRACE_S))
        return subscribed and nodes is not None and not self.waiting

    def _subscriber_nodes(self) -> set[str] | None:
        """Return the full names of the nodes subscribing; None while unknown."""
        names = set()
        for pub in self._pubs:
            for info in self._node.get_subscriptions_info_by_topic(pub.topic_name):
                if info.node_name.startswith('_NODE_NAME_UNKNOWN'):
                    return None       # discovery has the endpoint, not yet its node
                names.add(f'{info.node_namespace.rstrip("/")}/{info.node_name}')
        return names

    @staticmethod
    def _callback(entry: list):
        def callback(msg) -> None:
            entry[0] = bool(msg.data)
        return callback


def parse_ready_line(line: str) -> dict | None:
    """
    Return the phases of a ready line as seconds after the process start, or None.

    ``{'imports': 1.1, 'model': 2.9, 'peers': 3.21}``: the end of each phase, cumulated.
    """
    found = READY_RE.search(line)
    if found is None:
        return None
    ends, total = {}, 0.0
    for phase in PHASE_RE.finditer(found.group('phases')):
        total += float(phase.group('seconds'))
        ends[phase.group('name')] = total
    return ends
