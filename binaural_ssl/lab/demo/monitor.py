"""
The demo's observer node: records every topic of the loop into a :class:`Timeline`.

It only listens (ground truth, neck yaw, SSL, controller status, ASR results); times are
seconds since ``t0_s`` on the node clock (wall time in the demo: no node uses sim time).
"""

import json
import math
import threading

from binaural_ssl.errors import ParameterError
from binaural_ssl.lab.demo.timeline import Timeline
from binaural_ssl.nodes.conversions import azimuth_of_pose
from binaural_ssl.nodes.topics import TRUTH_QOS
from geometry_msgs.msg import PoseWithCovarianceStamped
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String

# A reliable reader does not match a best-effort writer: joint states (often published best
# effort) are read best effort, everything else (reliable publishers) reliably. The scene's
# truth is read as the room latches it (TRUTH_QOS): the room starts when the SSL node and the
# ASR bridge hear it, and a monitor whose discovery finishes after the first sentence started
# still gets that sentence (stamped on arrival, up to the discovery delay late).
RELIABLE = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                      depth=50)
BEST_EFFORT = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT,
                         history=HistoryPolicy.KEEP_LAST, depth=50)


class DemoMonitor(Node):
    """Record the closed loop into ``self.timeline`` (guarded by ``self.lock``)."""

    def __init__(self, *, t0_s: float, joint_name: str = 'neck_yaw',
                 status_topic: str = '/head_controller/status', **kwargs):
        super().__init__('demo_monitor', **kwargs)
        self.t0_s = t0_s
        self.failure: str | None = None     # set when the spinning thread stopped on an error
        self.joint_name = joint_name
        self.timeline = Timeline()
        self.lock = threading.Lock()
        self.create_subscription(String, '/scene/utterance', self._on_utterance, TRUTH_QOS)
        self.create_subscription(Float64, '/scene/source_azimuth', self._on_talker, TRUTH_QOS)
        self.create_subscription(JointState, '/joint_states', self._on_joints, BEST_EFFORT)
        self.create_subscription(PoseWithCovarianceStamped, '/ssl/azimuth', self._on_ssl,
                                 RELIABLE)
        self.create_subscription(String, '/asr/result', self._on_asr, RELIABLE)
        self.create_subscription(String, status_topic, self._on_status, RELIABLE)

    def now_s(self) -> float:
        """Return the time since ``t0_s`` (s)."""
        return self.get_clock().now().nanoseconds * 1e-9 - self.t0_s

    def _stamp_s(self, stamp) -> float:
        value = stamp.sec + stamp.nanosec * 1e-9
        return value - self.t0_s if value > 0 else self.now_s()

    def _on_utterance(self, msg: String) -> None:
        with self.lock:
            self.timeline.utterances.append((self.now_s(), msg.data))

    def _on_talker(self, msg: Float64) -> None:
        azimuth_deg = math.degrees(msg.data)
        with self.lock:
            talker = self.timeline.talker
            if not talker or abs(talker[-1][1] - azimuth_deg) > 1e-6:
                talker.append((self.now_s(), azimuth_deg))

    def _on_joints(self, msg: JointState) -> None:
        try:
            yaw = float(msg.position[list(msg.name).index(self.joint_name)])
        except (ValueError, IndexError):
            return
        with self.lock:
            self.timeline.yaw.append((self._stamp_s(msg.header.stamp), math.degrees(yaw)))

    def _on_ssl(self, msg: PoseWithCovarianceStamped) -> None:
        try:
            azimuth_deg = math.degrees(azimuth_of_pose(msg))
        except ParameterError:
            return
        with self.lock:
            self.timeline.ssl.append((self._stamp_s(msg.header.stamp), azimuth_deg,
                                      math.degrees(math.sqrt(max(msg.pose.covariance[35],
                                                                 0.0))) ** 2))

    def _on_asr(self, msg: String) -> None:
        try:
            result = json.loads(msg.data)
        except json.JSONDecodeError:
            return
        for key in ('start_s', 'end_s', 'detected_at', 'recognition_started_at',
                    'recognition_finished_at'):
            if isinstance(result.get(key), (int, float)):
                result[key] = float(result[key]) - self.t0_s
        with self.lock:
            self.timeline.asr.append((self.now_s(), result))

    def _on_status(self, msg: String) -> None:
        try:
            status = json.loads(msg.data)
        except json.JSONDecodeError:
            return
        if isinstance(status, dict):
            with self.lock:
                self.timeline.status.append((self.now_s(), status))
