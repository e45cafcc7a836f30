"""
Audio lost between a publisher and ssl_node over DDS is counted (issue 22).

ssl_node runs as its own process; the test publishes ``/audio/stereo`` chunks carrying the
frame counter of docs/interfaces.md: first paced chunks whose counter skips three chunks, then
a burst far faster than the node localizes, so that its best-effort queue (50 chunks)
overflows. A malformed message last marks the end: once the node logs its drop, it has read
everything before it. Its summary must account for every chunk sent: read plus counted lost.
"""

import re
import time

from binaural_ssl.nodes.conversions import stereo_to_msg
import numpy as np
import pytest
import ros_test_utils
from std_msgs.msg import Int16MultiArray
from test_integration_helpers import RELIABLE, ssl_params

pytestmark = [pytest.mark.ros, pytest.mark.integration]
ros_domain = ros_test_utils.ros_domain
ros_harness = ros_test_utils.ros_harness
node_processes = ros_test_utils.node_processes
wait_for = ros_test_utils.wait_for

CHUNK = 1024
PACED = 20
SKIPPED = (7, 12, 13)       # chunk slots whose counter values are never sent
BURST = 300


def test_lost_chunks_are_counted_and_logged(ros_harness, node_processes):
    """Every chunk sent is either read or counted lost, skipped counters and a burst alike."""
    ssl = node_processes('ssl_node', params=ssl_params())
    pub = ros_harness.probe.create_publisher(Int16MultiArray, '/audio/stereo', RELIABLE)
    wait_for(lambda: pub.get_subscription_count() > 0, 60.0, what='ssl_node subscribing')
    ssl.wait_for_output('ready in', 60.0)
    rng = np.random.default_rng(3)
    noise = (3000 * rng.standard_normal((CHUNK, 2))).astype(np.int16)

    slots = [k for k in range(PACED + len(SKIPPED)) if k not in SKIPPED]
    for slot in slots:
        pub.publish(stereo_to_msg(noise, first_frame=slot * CHUNK))
        time.sleep(0.02)    # paced: at most a few chunks queued, none overwritten
    first = PACED + len(SKIPPED)
    for slot in range(first, first + BURST):
        pub.publish(stereo_to_msg(noise, first_frame=slot * CHUNK))
    sent_slots = first + BURST

    def end_marker_read():
        bad = stereo_to_msg(noise)
        bad.layout.dim[1].size = 3          # malformed: dropped and logged, after the rest
        pub.publish(bad)
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            if 'dropped /audio/stereo message' in ssl.output():
                return True
            time.sleep(0.05)
        return False

    wait_for(end_marker_read, 120.0, poll_s=0.0, what='ssl_node reading the end marker')
    assert 'lost before this chunk by its frame counter' in ssl.output()
    ssl.stop()
    summary = ssl.output()
    read = int(re.search(r'(\d+) chunks, \d+ windows', summary).group(1))
    lost = re.search(r'(\d+) chunks \((\d+) frames\) lost in transit', summary)
    lost_chunks, lost_frames = int(lost.group(1)), int(lost.group(2))
    assert lost_chunks >= len(SKIPPED)
    assert lost_frames == lost_chunks * CHUNK
    assert read + lost_chunks == sent_slots, summary[-600:]
