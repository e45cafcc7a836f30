"""The integration floor: every node its own process, over DDS on a private domain."""

# A private domain, an in-process probe (harness), and node processes stopped after the test.
from ros_test_utils import node_processes, ros_domain, ros_harness  # noqa: F401
