"""The nodes' floor: the runtime's ROS 2 nodes in-process (rclpy and ROS messages, no lab)."""

# The in-process fixtures: a private domain, and a Context with an executor thread.
from ros_test_utils import ros, ros_domain  # noqa: F401
