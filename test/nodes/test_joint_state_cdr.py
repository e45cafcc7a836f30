"""joint_state_cdr: the hand-built bytes are the JointState rclpy would have published."""

import random

from binaural_ssl.nodes.joint_state_cdr import JointStateSerializer
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState


def _random_state(rng):
    def text():
        return ''.join(rng.choice('ab_yé') for _ in range(rng.randint(0, 9)))

    def values():
        return [rng.uniform(-4.0, 4.0) for _ in range(rng.randint(0, 3))]
    msg = JointState(name=[text() for _ in range(rng.randint(0, 4))],
                     position=values(), velocity=values(), effort=values())
    msg.header.frame_id = text()
    msg.header.stamp.sec = rng.randint(0, 2 ** 31 - 1)
    msg.header.stamp.nanosec = rng.randint(0, 999_999_999)
    return msg


def test_bytes_deserialize_to_the_same_message():
    """Every string length and sequence size lands on the alignment CDR gives it."""
    rng = random.Random(2018)
    for _ in range(300):
        msg = _random_state(rng)
        stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        serializer = JointStateSerializer(msg.name, frame_id=msg.header.frame_id)
        data = serializer(stamp_ns, msg.position, msg.velocity, msg.effort)
        assert deserialize_message(data, JointState) == msg
        assert serializer(stamp_ns, msg.position, msg.velocity, msg.effort) == data  # cached
