"""
bag_player: replay a rosbag2 over DDS with faithful timing and a ``/clock`` for use_sim_time.

Messages go out at ``t_wall = t_start + (t_bag - t_bag_first) / rate``; a late message is
published at once, never skipped. The serialized CDR bytes of the bag are published as they
are (rclpy's raw publishing), so a subscriber receives bit-identical messages; the ``convert``
mode deserializes with rosbags and fills rclpy messages instead (slower; kept for
comparison). ``/clock`` carries the bag time: before every message its stamp, and in between
every 1/``clock_rate_hz`` of wall time the interpolated bag time. One change: an audio chunk
(``std_msgs/Int16MultiArray`` in ``/audio/stereo``'s layout) that has no frame counter (another
robot's bag) gets one, the frames played before it on its topic (``conversions.number_chunk``),
so that its readers count every chunk they lose, also at a rate faster than real time.

Parameters (``config/bag_player.yaml``): ``bag``, ``rate``, ``loop``, ``topics``, ``paused``
(runtime: set it false to start a player started paused), ``publish_clock``,
``clock_rate_hz``, ``wait_for_subscribers``, ``wait_topics``, ``wait_timeout_s``, ``qos``,
``publish_mode``.
"""

import array
from dataclasses import dataclass
import importlib
import signal
import sys
import threading
import time

from binaural_ssl.bag.read import check_types, open_bag, read_raw
from binaural_ssl.bag.topics import CLOCK_TOPIC, jazzy_typestore
from binaural_ssl.errors import AuditionError, DataFormatError, ParameterError
from binaural_ssl.nodes.conversions import number_chunk
from binaural_ssl.nodes.parameters import descriptor
from binaural_ssl.nodes.startup import SubscribersReady
from binaural_ssl.ranges import Range
import numpy as np
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.duration import Duration
from rclpy.exceptions import ParameterUninitializedException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Int16MultiArray

# /clock: reliable depth 1 (matches rclpy's best-effort TimeSource subscription and reliable
# ones); only the latest time matters.
CLOCK_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
# With qos='reliable', every topic is offered RELIABLE (both best-effort and reliable
# subscribers match) with at least this depth, so a briefly slow subscriber loses nothing.
MIN_RELIABLE_DEPTH = 100
# The player's numeric parameters (``binaural_ssl.ranges``; ``binaural-ssl bag play`` checks
# its options against them too).
RANGES = {
    'rate': Range(0.01, 100.0, '', 'playback speed factor'),
    'clock_rate_hz': Range(0.0, 1000.0, 'Hz', '/clock rate between messages (0: only at '
                           'message times)'),
    'wait_for_subscribers': Range(0, 100, '', 'before playing, wait until each wait topic has '
                                  'this many subscribers'),
    'wait_timeout_s': Range(0.0, 3600.0, 's', 'give up waiting for subscribers after this '
                            'long (0: wait forever)'),
}
POLL_S = 0.01
WAIT_CLOCK_PERIOD_S = 0.1     # /clock = the bag's start this often while waiting to play
# At the end, wait this long for reliable subscribers to acknowledge the last messages, so
# that exiting does not destroy data still in flight.
ACK_TIMEOUT_S = 5.0


@dataclass
class PlayStats:
    """What one ``play()`` did: messages sent and how late they went out (wall clock)."""

    messages: int = 0
    loops: int = 0
    wall_s: float = 0.0
    lateness_ms: tuple = ()

    def summary(self) -> str:
        """Return one line: count, duration and lateness percentiles."""
        if not self.lateness_ms:
            return f'played {self.messages} messages'
        late = np.asarray(self.lateness_ms)
        return (f'played {self.messages} messages in {self.wall_s:.2f} s ({self.loops} '
                f'pass(es)); lateness p50 {np.percentile(late, 50):.2f} ms, '
                f'p99 {np.percentile(late, 99):.2f} ms, max {late.max():.2f} ms')


def message_class(msgtype: str):
    """Return the rclpy message class of ``'pkg/msg/Name'`` or raise ``DataFormatError``."""
    try:
        package, kind, name = msgtype.split('/')
        return getattr(importlib.import_module(f'{package}.{kind}'), name)
    except (ValueError, ImportError, AttributeError):
        raise DataFormatError(
            f'message type {msgtype} is not installed for rclpy; leave its topic out '
            f'with --topics') from None


def split_playable(connections, *, convert: bool = False) -> tuple[list, list[str]]:
    """
    Split a bag's connections into those this player can publish and one line per other topic.

    A topic whose type rclpy cannot import here (every robot bag has ``/tf``, and
    ``tf2_msgs`` may not be installed) is skipped, as ``ros2 bag play`` does, not a refusal of
    the whole bag; with ``convert`` so is a type outside ROS 2 Jazzy's interfaces.
    """
    typestore = jazzy_typestore() if convert else None
    playable, skipped = [], {}
    for c in connections:
        try:
            message_class(c.msgtype)
            if typestore is not None:
                check_types([c], typestore)
            playable.append(c)
        except DataFormatError:
            skipped[c.topic] = (f'skipping {c.topic}: its type {c.msgtype} is not installed '
                                'for rclpy')
    return playable, [skipped[t] for t in sorted(skipped)]


def check_playable(bag: str, topics: list[str] | None = None) -> list[str]:
    """
    Check, without rclpy running, that ``bag`` opens and holds topics it can play.

    Returns the topics that would be played (topics of types not installed are skipped);
    raises ``DataFormatError`` otherwise.
    """
    with open_bag(bag) as reader:
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        missing = sorted(set(topics or ()) - {c.topic for c in conns})
        if missing:
            raise DataFormatError(
                f'topic(s) {", ".join(missing)} not in bag {bag} (it has '
                f'{", ".join(sorted({c.topic for c in reader.connections}))})')
        playable, skipped = split_playable(conns)
        if not playable:
            raise DataFormatError(f'bag {bag} holds no topics to play' + (
                f' ({"; ".join(skipped)})' if skipped else ''))
        return sorted({c.topic for c in playable})


def to_rclpy(src, cls):
    """Copy a rosbags message dataclass into a new rclpy message of class ``cls``."""
    dst = cls()
    for name in cls.get_fields_and_field_types():
        value = getattr(src, name)
        current = getattr(dst, name)
        if isinstance(current, array.array):
            value = array.array(current.typecode,
                                np.asarray(value, dtype=current.typecode).tobytes())
        elif hasattr(current, 'get_fields_and_field_types'):
            value = to_rclpy(value, type(current))
        elif isinstance(current, np.ndarray):
            value = np.asarray(value, dtype=current.dtype)
        elif isinstance(value, (list, tuple)) and value and hasattr(value[0], '__msgtype__'):
            value = [to_rclpy(v, message_class(v.__msgtype__)) for v in value]
        elif isinstance(value, np.ndarray):
            value = value.tolist()
        setattr(dst, name, value)
    return dst


def _qos_from_recorded(profiles, *, reliable: bool) -> QoSProfile:
    """Return the QoS to offer for a topic from its recorded offers (rosbags ``Qos``)."""
    depth = max([p.depth for p in profiles] + [1])
    if reliable:
        # Latched as recorded: a transient-local subscriber (ground truth, a status) matches
        # only a transient-local publisher.
        latched = any(p.durability.name == 'TRANSIENT_LOCAL' for p in profiles)
        return QoSProfile(depth=max(depth, MIN_RELIABLE_DEPTH),
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                      else DurabilityPolicy.VOLATILE))
    if not profiles:
        return QoSProfile(depth=10)
    p = profiles[0]
    return QoSProfile(
        history=(HistoryPolicy.KEEP_ALL if p.history.name == 'KEEP_ALL'
                 else HistoryPolicy.KEEP_LAST),
        depth=max(p.depth, 1),
        reliability=(ReliabilityPolicy.BEST_EFFORT if p.reliability.name == 'BEST_EFFORT'
                     else ReliabilityPolicy.RELIABLE),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if p.durability.name == 'TRANSIENT_LOCAL'
                    else DurabilityPolicy.VOLATILE))


class BagPlayer(Node):
    """Publish a bag's messages at their recorded pace, scaled by ``rate``, plus ``/clock``."""

    def __init__(self, **kwargs):
        super().__init__('bag_player', **kwargs)
        self._declare()
        p = self.get_parameter
        self.bag = p('bag').value
        self.rate = float(p('rate').value)
        self.loop = bool(p('loop').value)
        self.topics = self._string_array('topics') or None
        self.publish_clock = bool(p('publish_clock').value)
        self.clock_period_s = (1.0 / p('clock_rate_hz').value
                               if p('clock_rate_hz').value > 0 else None)
        self.wait_for_subscribers = int(p('wait_for_subscribers').value)
        self.wait_topics = self._string_array('wait_topics')
        self.wait_timeout_s = float(p('wait_timeout_s').value)
        self.reliable = p('qos').value == 'reliable'
        self.convert = p('publish_mode').value == 'convert'
        self._paused = threading.Event()
        if p('paused').value:
            self._paused.set()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        if not self.bag:
            raise ParameterError('parameter bag is empty: give the bag directory to play')

        with open_bag(self.bag) as reader:
            conns = reader.connections if self.topics is None else [
                c for c in reader.connections if c.topic in self.topics]
            missing = sorted(set(self.topics or ()) - {c.topic for c in conns})
            if missing:
                raise DataFormatError(f'topic(s) {", ".join(missing)} not in bag {self.bag}')
            conns, skipped = split_playable(conns, convert=self.convert)
            self._first_stamp_ns = reader.start_time if reader.message_count else 0
            by_topic = {}
            for c in conns:
                by_topic.setdefault(c.topic, []).append(c)
        for line in skipped:
            self.get_logger().warning(line)
        if not by_topic:
            raise DataFormatError(f'bag {self.bag} holds no messages to play')
        self._pubs = {}
        self._types = {}
        for topic, topic_conns in sorted(by_topic.items()):
            msgtype = topic_conns[0].msgtype
            profiles = [q for c in topic_conns for q in c.ext.offered_qos_profiles]
            self._types[topic] = (msgtype, message_class(msgtype))
            self._pubs[topic] = self.create_publisher(
                self._types[topic][1], topic, _qos_from_recorded(profiles, reliable=self.reliable))
        # Frames played so far on each audio topic: the counter of a chunk that has none.
        self._frames = {topic: 0 for topic, (msgtype, _) in self._types.items()
                        if msgtype == 'std_msgs/msg/Int16MultiArray'}
        bad_wait = sorted(set(self.wait_topics) - set(self._pubs))
        if bad_wait:
            raise ParameterError(f'wait_topics {", ".join(bad_wait)} are not played topics')
        self._clock_pub = (self.create_publisher(Clock, CLOCK_TOPIC, CLOCK_QOS)
                           if self.publish_clock else None)
        self._last_clock_ns = -1
        self._typestore = jazzy_typestore() if self.convert else None
        self.get_logger().info(
            f'playing {self.bag} at rate {self.rate:g}: {", ".join(self._pubs)}'
            + (' (paused: set parameter paused to false to start)' if self._paused.is_set()
               else ''))

    def _declare(self) -> None:
        """Declare every parameter with its description and range."""
        self.declare_parameter('bag', '', descriptor(
            description='bag directory (or .mcap/.db3) to play', read_only=True))
        self.declare_parameter('rate', 1.0, descriptor(RANGES['rate'], read_only=True))
        self.declare_parameter('loop', False, descriptor(
            description='start again at the end', read_only=True))
        self.declare_parameter('topics', Parameter.Type.STRING_ARRAY, descriptor(
            description='topics to play (unset or empty: all)', read_only=True))
        self.declare_parameter('paused', False, descriptor(
            description='hold playback (runtime: set false to start a paused player)'))
        self.declare_parameter('publish_clock', True, descriptor(
            description='publish /clock with the bag time', read_only=True))
        for name, default in (('clock_rate_hz', 100.0), ('wait_for_subscribers', 0)):
            self.declare_parameter(name, default, descriptor(RANGES[name], read_only=True))
        self.declare_parameter('wait_topics', Parameter.Type.STRING_ARRAY, descriptor(
            description='topics that wait_for_subscribers applies to (unset: all played '
                        'topics)', read_only=True))
        self.declare_parameter('wait_timeout_s', 0.0, descriptor(
            RANGES['wait_timeout_s'], read_only=True))
        self.declare_parameter('qos', 'reliable', descriptor(
            description="'reliable': offer RELIABLE on every topic (matches any subscriber); "
                        "'recorded': offer exactly the QoS recorded in the bag", read_only=True,
            choices=('reliable', 'recorded')))
        self.declare_parameter('publish_mode', 'raw', descriptor(
            description="'raw': publish the recorded CDR bytes; 'convert': deserialize then "
                        'publish', read_only=True, choices=('raw', 'convert')))
        for name, allowed in (('qos', ('reliable', 'recorded')),
                              ('publish_mode', ('raw', 'convert'))):
            value = self.get_parameter(name).value
            if value not in allowed:
                raise ParameterError(f'{name} must be one of {allowed}, got {value!r}')

    def _string_array(self, name: str) -> list[str]:
        """Return a string-array parameter, [] when it was left unset."""
        try:
            return list(self.get_parameter(name).value or [])
        except ParameterUninitializedException:
            return []

    def _on_set_parameters(self, params) -> SetParametersResult:
        """Apply the runtime parameter ``paused``."""
        for param in params:
            if param.name == 'paused':
                if param.value:
                    self._paused.set()
                else:
                    self._paused.clear()
                self.get_logger().info('paused' if param.value else 'playing')
        return SetParametersResult(successful=True)

    def wait_for_subscriptions(self) -> bool:
        """
        Block until each wait topic has its subscribers and each of their nodes is ready.

        Ready as ``nodes.startup.SubscribersReady`` says (the node's latched ``<node>/ready``);
        False on ``wait_timeout_s``.
        """
        if self.wait_for_subscribers <= 0:
            return True
        topics = self.wait_topics or list(self._pubs)
        deadline = time.monotonic() + self.wait_timeout_s if self.wait_timeout_s else None
        self.get_logger().info(
            f'waiting for {self.wait_for_subscribers} subscriber(s) on {", ".join(topics)}, '
            'and for their nodes to be ready')
        ready = SubscribersReady(self, [self._pubs[t] for t in topics],
                                 self.wait_for_subscribers)
        next_clock = 0.0
        while self.context.ok():
            if time.monotonic() >= next_clock:
                # Sim-time nodes see bag time, not 0, and every node that came up while the
                # player waited has it before the first message (the chunk of a node whose
                # clock still reads 0 is dropped): /clock keeps no history for late joiners.
                self._last_clock_ns = -1
                self._publish_clock(self._first_stamp_ns)
                next_clock = time.monotonic() + WAIT_CLOCK_PERIOD_S
            if ready.check():
                self.get_logger().info(f'{", ".join(ready.names) or "subscribers"} ready: '
                                       'playing')
                return True
            if deadline is not None and time.monotonic() > deadline:
                self.get_logger().error(f'not ready within {self.wait_timeout_s:g} s: '
                                        f'{", ".join(ready.waiting) or "subscribers missing"}')
                return False
            time.sleep(POLL_S)
        return False

    def _publish_clock(self, stamp_ns: int) -> None:
        """Publish ``/clock`` = ``stamp_ns`` unless time would not advance."""
        if self._clock_pub is None or stamp_ns <= self._last_clock_ns:
            return
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(int(stamp_ns), 1_000_000_000)
        self._clock_pub.publish(msg)
        self._last_clock_ns = stamp_ns

    def _wait_until(self, target_ns: int, wall0_ns: int, bag0_ns: int) -> int:
        """
        Sleep until ``target_ns`` (monotonic), publishing ``/clock`` and honouring pause.

        Returns the nanoseconds spent paused (the caller shifts its wall-clock origin).
        """
        paused_ns = 0
        next_clock = time.monotonic_ns()
        while self.context.ok():
            if self._paused.is_set():
                t_pause = time.monotonic_ns()
                while self._paused.is_set() and self.context.ok():
                    time.sleep(POLL_S)
                shift = time.monotonic_ns() - t_pause
                paused_ns += shift
                target_ns += shift
                wall0_ns += shift
                continue
            now = time.monotonic_ns()
            if now >= target_ns:
                break
            if self.clock_period_s is not None and now >= next_clock:
                self._publish_clock(bag0_ns + int((now - wall0_ns) * self.rate))
                next_clock = now + int(self.clock_period_s * 1e9)
            wake = target_ns if self.clock_period_s is None else min(target_ns, next_clock)
            time.sleep(min(max(wake - now, 0) / 1e9, 0.05))
        return paused_ns

    def play(self) -> PlayStats:
        """Play the bag (forever with ``loop``) until done or Ctrl-C; return the statistics."""
        stats = PlayStats()
        lateness = []
        t_start = time.monotonic()
        try:
            self._play(stats, lateness)
            self.flush()
        except KeyboardInterrupt:
            pass
        except Exception:
            # Ctrl-C shuts the context down asynchronously (rclpy's signal handler), so a
            # publish already under way can fail: that is a stop, not an error.
            if self.context.ok():
                raise
        stats.wall_s = time.monotonic() - t_start
        stats.lateness_ms = tuple(lateness)
        return stats

    def _play(self, stats: PlayStats, lateness: list) -> None:
        """Run the playback loop, appending to ``stats`` and ``lateness`` (ms)."""
        while self.context.ok():
            bag0 = wall0 = None
            for topic, msgtype, stamp, data in read_raw(self.bag, topics=self._pubs):
                if not self.context.ok():
                    break
                if bag0 is None:
                    bag0, wall0 = stamp, time.monotonic_ns()
                    if stats.loops:          # /clock jumps back to the bag's start
                        self._last_clock_ns = -1
                target = wall0 + int((stamp - bag0) / self.rate)
                shift = self._wait_until(target, wall0, bag0)
                wall0 += shift
                target += shift
                if not self.context.ok():
                    break
                self._publish_clock(stamp)
                if self.convert:
                    data = to_rclpy(self._typestore.deserialize_cdr(data, msgtype),
                                    self._types[topic][1])
                self._pubs[topic].publish(self._numbered(topic, data))
                lateness.append((time.monotonic_ns() - target) / 1e6)
                stats.messages += 1
            stats.loops += 1
            if not self.loop:
                break

    def _numbered(self, topic: str, data):
        """Return the message to publish: an audio chunk without a counter gets one."""
        if topic not in self._frames:
            return data
        msg = data if self.convert else deserialize_message(data, Int16MultiArray)
        if number_chunk(msg, self._frames[topic]) and not self.convert:
            data = serialize_message(msg)
        self._frames[topic] += msg.layout.dim[0].size if msg.layout.dim else 0
        return data

    def flush(self, timeout_s: float = ACK_TIMEOUT_S) -> bool:
        """Wait until reliable subscribers acknowledged everything (before the process ends)."""
        acked = True
        for topic, pub in list(self._pubs.items()) + [(CLOCK_TOPIC, self._clock_pub)]:
            if pub is not None and self.context.ok():
                ok = pub.wait_for_all_acked(Duration(nanoseconds=int(timeout_s * 1e9)))
                if not ok:
                    self.get_logger().warning(
                        f'{topic}: not every subscriber acknowledged within {timeout_s:g} s')
                acked &= ok
        return acked


def run(*, ros_args: list[str] | None = None, parameters: dict | None = None) -> int:
    """
    Initialise rclpy, play the bag, shut down; return the exit code.

    ``parameters`` maps a parameter's name to its value (turned into rclpy Parameters here, so
    that ``binaural-ssl bag play`` needs no rclpy of its own). Raises the player's
    ``AuditionError`` (bad bag or parameter) after a clean shutdown.
    """
    # Ctrl-C (and SIGTERM) as KeyboardInterrupt in the playback loop of this thread, then an
    # orderly stop: rclpy's own handler shut the context down under a publish under way, and
    # the process sometimes died of it (SIGSEGV).
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    rclpy.init(args=ros_args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    executor = None
    spinner = None
    try:
        node = BagPlayer(parameter_overrides=[Parameter(name, value=value) for name, value
                                              in (parameters or {}).items()])
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        spinner = threading.Thread(target=_spin, args=(executor,), daemon=True)
        spinner.start()
        if not node.wait_for_subscriptions():
            if node.context.ok():
                raise DataFormatError(
                    f'no {node.wait_for_subscribers} subscriber(s) within '
                    f'{node.wait_timeout_s:g} s; not playing')
            return 0
        stats = node.play()
        node.get_logger().info(stats.summary())
        return 0
    except KeyboardInterrupt:
        return 0
    finally:
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        # A Ctrl-C during spinner.start() can leave it unflagged as started: join only a
        # thread that runs (a daemon, it cannot outlive the process).
        if spinner is not None and spinner.is_alive():
            spinner.join(timeout=2.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


def _spin(executor) -> None:
    """Spin the parameter services until shutdown."""
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass


def main(args=None) -> int:
    """Console entry: ``bag_player --ros-args -p bag:=BAG [-p rate:=2.0 ...]``."""
    try:
        return run(ros_args=sys.argv if args is None else args)
    except AuditionError as exc:
        print(f'bag_player: error: {exc}', file=sys.stderr)
        return 1


def main_by_old_name() -> int:
    """Console script ``bag_player``, the old name of ``binaural_ssl_bag_player``."""
    from binaural_ssl.nodes.node_main import run_by_old_name
    return run_by_old_name('bag_player', 'binaural_ssl_bag_player', main)


if __name__ == '__main__':
    sys.exit(main())
