"""
rosbag2 reading and summary with the ``rosbags`` library (no rclpy needed).

``read_bag`` and ``read_raw`` iterate over a bag's messages; ``bag_info`` summarises it.
Playback over DDS is the node ``binaural_ssl.nodes.bag_player``. Writing a simulated scene as a
bag is the lab's (``binaural_ssl.lab.bag_record``).
"""

from binaural_ssl.bag.read import bag_info, format_info, open_bag, read_bag, read_raw
from binaural_ssl.bag.topics import (
    AUDIO_TOPIC, CLOCK_TOPIC, JOINT_STATES_TOPIC, SCENE_TOPICS, SOURCE_AZIMUTH_TOPIC,
    UTTERANCE_TOPIC)

__all__ = [
    'AUDIO_TOPIC', 'CLOCK_TOPIC', 'JOINT_STATES_TOPIC', 'SCENE_TOPICS', 'SOURCE_AZIMUTH_TOPIC',
    'UTTERANCE_TOPIC', 'bag_info', 'format_info', 'open_bag', 'read_bag', 'read_raw',
]
