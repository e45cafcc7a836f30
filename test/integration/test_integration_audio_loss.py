"""
Audio lost between a publisher and ssl_node over DDS is counted (issue 22).

ssl_node runs as its own process; the test publishes ``/audio/stereo`` chunks carrying the
frame counter of docs/interfaces.md (``faults.send_lossy_audio``): paced chunks whose counter
skips three chunks, then a burst far faster than the node localizes, so that its best-effort
queue (50 chunks) overflows, and last a malformed message: once the node logs its drop, it
has read everything before it. Its summary must account for every chunk sent: read plus
counted lost.
"""

from binaural_ssl.lab.benchmarks.faults import LOSS_CHUNK, LOSS_SKIPPED, loss_summary, \
    send_lossy_audio
import pytest
from ros_test_utils import wait_for
from std_msgs.msg import Int16MultiArray
from test_integration_helpers import RELIABLE, ssl_params

pytestmark = [pytest.mark.ros, pytest.mark.integration]


def test_lost_chunks_are_counted_and_logged(ros_harness, node_processes):
    """Every chunk sent is either read or counted lost, skipped counters and a burst alike."""
    ssl = node_processes('ssl_node', params=ssl_params())
    pub = ros_harness.probe.create_publisher(Int16MultiArray, '/audio/stereo', RELIABLE)
    wait_for(lambda: pub.get_subscription_count() > 0, 60.0, what='ssl_node subscribing')
    ssl.wait_for_output('ready in', 60.0)    # its reader has matched the probe's writer too
    sent = send_lossy_audio(pub, lambda: 'dropped /audio/stereo message' in ssl.output())
    assert 'lost before this chunk by its frame counter' in ssl.output()
    ssl.stop()
    read, lost_chunks, lost_frames = loss_summary(ssl.output())
    assert lost_chunks >= len(LOSS_SKIPPED)
    assert lost_frames == lost_chunks * LOSS_CHUNK
    assert read + lost_chunks == sent, ssl.output()[-600:]
