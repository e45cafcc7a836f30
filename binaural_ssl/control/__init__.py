"""
Head control (pure, no rclpy): the track / listen / hold controller, yaw history, a neck model.

``HeadController`` implements the paper's dynamic SSL loop (Sec. IV-B: turn after each SSL
iteration, lock within <= 3 iterations, stay locked) plus the listening offset of Sec. IV-A;
``YawHistory`` gives the neck yaw at the time of an estimate's audio window;
``NeckSimulator`` is the joint behind ``mock_neck_node``; ``teleop_keys`` is the key -> action
core of the keyboard teleop.
"""

from binaural_ssl.control.config import EARS, HeadControllerConfig, MODES
from binaural_ssl.control.controller import HeadController, with_changes
from binaural_ssl.control.geometry import (
    goal_direction_rad, quaternion_from_yaw, yaw_from_quaternion)
from binaural_ssl.control.history import YawHistory
from binaural_ssl.control.neck import NeckSimulator

__all__ = [
    'EARS', 'HeadController', 'HeadControllerConfig', 'MODES', 'NeckSimulator', 'YawHistory',
    'goal_direction_rad', 'quaternion_from_yaw', 'with_changes', 'yaw_from_quaternion',
]
