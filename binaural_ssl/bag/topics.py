"""
The topics a simulated bag holds, their types and the QoS their original publishers offer.

The offered QoS profiles go into the bag's metadata (``offered_qos_profiles``), as ``ros2 bag
record`` stores them, so that ``ros2 bag play`` re-creates publishers that match the nodes'
subscriptions. Durations of ``9223372036 s 854775807 ns`` are ``RMW_DURATION_INFINITE`` (what
Jazzy writes for "unset").
"""

from dataclasses import dataclass

from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.typesys import get_typestore, Stores

AUDIO_TOPIC = '/audio/stereo'
JOINT_STATES_TOPIC = '/joint_states'
SOURCE_AZIMUTH_TOPIC = '/scene/source_azimuth'
UTTERANCE_TOPIC = '/scene/utterance'
CLOCK_TOPIC = '/clock'

INFINITE = QosTime(9223372036, 854775807)


def qos(*, reliable: bool, depth: int, latched: bool = False) -> Qos:
    """Return a KEEP_LAST, AUTOMATIC-liveliness profile (rosbags' ``Qos``), volatile or not."""
    return Qos(
        QosHistory.KEEP_LAST, depth,
        QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
        QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE, INFINITE,
        INFINITE, QosLiveliness.AUTOMATIC, INFINITE, False)


@dataclass(frozen=True)
class TopicSpec:
    """One recorded topic: name, ROS 2 type and the QoS its publisher offers."""

    name: str
    msgtype: str
    offered_qos: Qos


# Audio as a driver publishes it (rclpy's qos_profile_sensor_data: best effort, depth 5);
# joint states as joint_state_broadcaster (reliable, depth 10); ground truth as the virtual
# room offers it (nodes/topics.py TRUTH_QOS: reliable, transient local, depth 20), so that its
# replay reaches the same latched subscribers.
SCENE_TOPICS = (
    TopicSpec(AUDIO_TOPIC, 'std_msgs/msg/Int16MultiArray', qos(reliable=False, depth=5)),
    TopicSpec(JOINT_STATES_TOPIC, 'sensor_msgs/msg/JointState', qos(reliable=True, depth=10)),
    TopicSpec(SOURCE_AZIMUTH_TOPIC, 'std_msgs/msg/Float64',
              qos(reliable=True, depth=20, latched=True)),
    TopicSpec(UTTERANCE_TOPIC, 'std_msgs/msg/String', qos(reliable=True, depth=20, latched=True)),
)

_TYPESTORE = None


def jazzy_typestore():
    """Return rosbags' typestore of the ROS 2 Jazzy interfaces (built once)."""
    global _TYPESTORE
    if _TYPESTORE is None:
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE
