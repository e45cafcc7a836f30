"""
Helpers shared by the node integration tests (no tests here).

``LoopProbe`` records, with receipt times, what the closed loop publishes: head controller
status, neck yaw, SSL estimates, ground truth and trajectories. ``ssl_params`` selects the SSL
model (the shipped default; ``BINAURAL_SSL_TEST_MODEL`` may point elsewhere while a model is
being trained). ``start_loop`` starts mock neck, SSL node and head controller, then (once they
are up) the virtual room, as separate processes on the private domain.
"""

import contextlib
import json
import math
import os
import threading
import time

from geometry_msgs.msg import PoseWithCovarianceStamped
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Int16MultiArray, String
from trajectory_msgs.msg import JointTrajectory

RELIABLE = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                      depth=100)
STATUS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                    depth=100, durability=DurabilityPolicy.TRANSIENT_LOCAL)
# The room's ground truth is transient local: a probe matched late still gets every sentence.
TRUTH = STATUS
# The onset and tail windows of an utterance (mostly fan noise, a little speech) give erratic
# estimates (e.g. -60 or +85 deg for a talker in front), many with confidence below 0.6; the
# first one would steer the head astray. 0.8 also silenced good windows of a talker nearly
# in front of a head presenting its ear (listen test); 0.6 passes both loop tests.
MIN_CONFIDENCE = 0.6
MAX_STD_DEG = 45.0
# The loop is tested in the free field with the fan's ego noise: in the 0.3 s room, with the
# head turned toward a side wall (yaw 90 deg), the shipped model's estimates of a talker
# straight ahead scatter by 10-25 deg (measured offline with the same renderer), which is the
# SSL model's accuracy, not the loop's; the demo and the node benchmark run in the room.
RT60_S = 0.0
BEST_EFFORT = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT,
                         history=HistoryPolicy.KEEP_LAST, depth=100)


def ssl_params(**extra) -> dict:
    """Return ssl_node parameters: the model under test plus ``extra``."""
    params = {'model_path': os.environ.get('BINAURAL_SSL_TEST_MODEL', ''),
              'min_confidence': MIN_CONFIDENCE}
    params.update(extra)
    return params


def yaw_deg(orientation) -> float:
    """Return the yaw (deg) of a quaternion rotating about z."""
    return math.degrees(2.0 * math.atan2(orientation.z, orientation.w))


class LoopProbe:
    """Record the loop's topics; every list holds ``(time.monotonic(), value)``."""

    def __init__(self, harness):
        self.node = harness.create_node('loop_probe')
        self.lock = threading.Lock()
        self.status, self.yaw, self.ssl, self.talker = [], [], [], []
        self.utterances, self.trajectories = [], []
        node = self.node
        node.create_subscription(String, '/head_controller/status',
                                 self._add(self.status, lambda m: json.loads(m.data)), STATUS)
        node.create_subscription(JointState, '/joint_states', self._add(
            self.yaw, lambda m: math.degrees(m.position[list(m.name).index('neck_yaw')])),
            BEST_EFFORT)
        node.create_subscription(PoseWithCovarianceStamped, '/ssl/azimuth', self._add(
            self.ssl, lambda m: yaw_deg(m.pose.pose.orientation)), RELIABLE)
        node.create_subscription(Float64, '/scene/source_azimuth', self._add(
            self.talker, lambda m: math.degrees(m.data)), TRUTH)
        node.create_subscription(String, '/scene/utterance',
                                 self._add(self.utterances, lambda m: m.data), TRUTH)
        # The room starts once this reader and the SSL node's have matched (start_loop): the
        # probe has discovered the room before the first sentence, so the receipt time of
        # /scene/utterance is when the sentence started, not when a late match delivered it.
        self.audio_chunks = 0
        node.create_subscription(Int16MultiArray, '/audio/stereo', self._count_chunk,
                                 BEST_EFFORT)
        node.create_subscription(JointTrajectory, '/head_controller/joint_trajectory',
                                 self._add(self.trajectories,
                                           lambda m: math.degrees(m.points[0].positions[0])),
                                 RELIABLE)

    def _count_chunk(self, _msg):
        self.audio_chunks += 1

    def _add(self, target, convert):
        def callback(msg):
            try:
                value = convert(msg)
            except (ValueError, IndexError, json.JSONDecodeError):
                return
            with self.lock:
                target.append((time.monotonic(), value))
        return callback

    def latest(self, name):
        """Return the newest value recorded in list ``name`` (None if empty)."""
        with self.lock:
            values = getattr(self, name)
            return values[-1][1] if values else None

    def since(self, name, t0):
        """Return the values of list ``name`` received after ``t0``."""
        with self.lock:
            return [v for t, v in getattr(self, name) if t >= t0]

    def report(self, t0, processes: dict | None = None, *, lines: int = 15) -> str:
        """
        Describe the loop since ``t0`` for a failure message.

        The talker changes, SSL estimates, trajectories and yaw range since ``t0``, the latest
        controller status and the last ``lines`` lines each process printed.
        """
        def stamped(name):
            with self.lock:
                return [(round(t - t0, 1), round(v, 1) if isinstance(v, float) else v)
                        for t, v in getattr(self, name) if t >= t0]

        changes = [(round(t - t0, 1), round(v, 1)) for t, v in self.talker_changes(t0)]
        out = [f'since t0 (s after t0, deg): talker {changes}',
               f'ssl estimates {stamped("ssl")[-30:]}',
               f'trajectories {stamped("trajectories")}',
               f'yaw range {self.yaw_range(t0, time.monotonic())}',
               f'latest status {self.latest("status")}']
        for name, proc in (processes or {}).items():
            tail = proc.output().splitlines()[-lines:]
            out.append(f'--- {name} (last {len(tail)} lines) ---')
            out.extend(tail)
        return '\n'.join(out)

    def talker_changes(self, t0) -> list[tuple[float, float]]:
        """Return ``(time, deg)`` of the first talker azimuth after ``t0`` and of each change."""
        with self.lock:
            talker = [(t, v) for t, v in self.talker if t >= t0]
        return [talker[i] for i in range(len(talker))
                if i == 0 or abs(talker[i][1] - talker[i - 1][1]) > 1.0]

    def yaw_range(self, t0, t1):
        """Return (min, max) of the neck yaw received in [t0, t1]."""
        with self.lock:
            values = [v for t, v in self.yaw if t0 <= t <= t1]
        return (min(values), max(values)) if values else (None, None)


@contextlib.contextmanager
def explained(probe: LoopProbe, processes: dict):
    """Append ``probe.report`` (since entering) to any AssertionError raised inside."""
    t0 = time.monotonic()
    try:
        yield
    except AssertionError as exc:
        raise AssertionError(f'{exc}\n{probe.report(t0, processes)}') from exc


# What each loop node prints once it is up: the room starts playing only after all three, so
# that on a busy machine the first talker is not heard while the others still import torch.
READY_LINES = {'neck': ' deg/s, ', 'ssl': 'listening on /audio/stereo',
               'controller': 'listening offset'}


def start_loop(node_processes, *, mode='track', room=None, controller=None, neck=None,
               ssl=None):
    """
    Start mock neck, ssl_node and head controller, then the virtual room; return them.

    The room plays once the SSL node and a ``LoopProbe`` (create it first) listen to it.
    """
    procs = {}
    procs['neck'] = node_processes('mock_neck_node', params=dict(neck or {}))
    procs['ssl'] = node_processes('ssl_node', params=ssl_params(**(ssl or {})))
    procs['controller'] = node_processes('head_controller_node', params=dict(
        {'mode': mode, 'max_std_deg': MAX_STD_DEG}, **(controller or {})))
    for name, line in READY_LINES.items():
        procs[name].wait_for_output(line, 60.0)
    procs['room'] = node_processes('virtual_room_node', params=dict(
        {'min_subscribers': 2, 'start_delay_s': 1.0, 'gap_s': 1.0, 'rt60_s': RT60_S},
        **(room or {})))
    return procs
