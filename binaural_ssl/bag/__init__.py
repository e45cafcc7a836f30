"""
rosbag2 record, read and summary with the ``rosbags`` library (no rclpy needed).

``record_scene`` writes a rendered scene as a bag that a full ROS 2 Jazzy ``ros2 bag play``
accepts (metadata version 9, RIHS01 type hashes, offered QoS profiles); ``read_bag`` and
``read_raw`` iterate over its messages; ``bag_info`` summarises it. Playback over DDS is the
node ``binaural_ssl.nodes.bag_player``.
"""

from binaural_ssl.bag.read import bag_info, format_info, open_bag, read_bag, read_raw
from binaural_ssl.bag.record import record_scene, RecordConfig
from binaural_ssl.bag.topics import (
    AUDIO_TOPIC, CLOCK_TOPIC, JOINT_STATES_TOPIC, SCENE_TOPICS, SOURCE_AZIMUTH_TOPIC,
    UTTERANCE_TOPIC)

__all__ = [
    'AUDIO_TOPIC', 'CLOCK_TOPIC', 'JOINT_STATES_TOPIC', 'SCENE_TOPICS', 'SOURCE_AZIMUTH_TOPIC',
    'UTTERANCE_TOPIC', 'RecordConfig', 'bag_info', 'format_info', 'open_bag', 'read_bag',
    'read_raw', 'record_scene',
]
