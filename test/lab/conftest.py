"""The lab's floor: the simulator, training, benchmarks, experiments and the virtual room."""

# The virtual room is a node: its in-process tests use the same fixtures as the nodes'.
from ros_test_utils import ros, ros_domain  # noqa: F401
