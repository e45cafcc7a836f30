"""The integration floor: every node its own process, over DDS on a private domain."""

# audio_common's message packages, built once per session for the relay's tests.
from audio_common_test_utils import audio_common_env  # noqa: F401
# A private domain, an in-process probe (harness), and node processes stopped after the test.
from ros_test_utils import node_processes, ros_domain, ros_harness  # noqa: F401
