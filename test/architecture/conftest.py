"""The architecture floor: the tree as a whole (two floors, linters, packaging, the install)."""

# The colcon install starts a node from the workspace over DDS.
from ros_test_utils import node_processes, ros_domain, ros_harness  # noqa: F401
