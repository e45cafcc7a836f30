"""
binaural_ssl: biomimetic binaural SSL and ear-selected speech recognition for robot heads.

The algorithms (``localization``, ``speech``, ``sim``, ``control``, ``bag``) never import
rclpy; ``binaural_ssl.nodes`` holds the thin ROS 2 wrappers around them.
"""

__version__ = '0.1.0'
