"""The message <-> numpy conversions: /audio/stereo audio, azimuth poses (message packages)."""

import array

import math

from binaural_ssl.errors import AudioFormatError, ParameterError
from binaural_ssl.nodes.conversions import (azimuth_of_pose, azimuth_to_pose, first_frame_of,
                                            msg_to_stereo, number_chunk, stereo_to_msg)
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
import numpy as np
import pytest
from std_msgs.msg import Int16MultiArray


def test_round_trip_is_bit_identical(rng):
    frames = rng.integers(-32768, 32767, size=(1024, 2), dtype=np.int16)
    msg = stereo_to_msg(frames)
    assert [d.label for d in msg.layout.dim] == ['frames', 'channels']
    assert (msg.layout.dim[0].size, msg.layout.dim[0].stride) == (1024, 2048)
    assert msg.data[0] == frames[0, 0] and msg.data[1] == frames[0, 1]   # interleaved L,R
    np.testing.assert_array_equal(msg_to_stereo(msg), frames)


def test_float_audio_is_scaled_to_int16():
    msg = stereo_to_msg(np.array([[0.5, -0.5]], np.float32))
    np.testing.assert_array_equal(msg_to_stereo(msg), [[16384, -16384]])


def test_malformed_messages_raise_one_line_errors():
    msg = stereo_to_msg(np.zeros((10, 2), np.int16))
    msg.data = array.array('h', [0] * 19)
    with pytest.raises(AudioFormatError, match='holds 19 samples, layout says 20'):
        msg_to_stereo(msg)
    msg = stereo_to_msg(np.zeros((10, 2), np.int16))
    msg.layout.dim[1].size = 1
    with pytest.raises(AudioFormatError, match='2 channels'):
        msg_to_stereo(msg)
    msg.layout.dim = msg.layout.dim[:1]
    with pytest.raises(AudioFormatError, match='2 dims'):
        msg_to_stereo(msg)


def test_frame_counter_rides_in_the_frames_label():
    """first_frame goes into dim[0].label; plain, foreign or garbled labels carry none."""
    frames = np.zeros((64, 2), np.int16)
    msg = stereo_to_msg(frames, first_frame=4096)
    assert msg.layout.dim[0].label == 'frames:first_frame=4096'
    assert first_frame_of(msg) == 4096
    np.testing.assert_array_equal(msg_to_stereo(msg), frames)    # the layout is unchanged
    msg = stereo_to_msg(frames)
    assert first_frame_of(msg) is None
    for label in ('frames:first_frame=', 'frames:first_frame=-3', 'frames:first_frame=1e3',
                  'frames:first_frame=\u0663', 'time', 'frames:first_frame=' + '9' * 40):
        msg.layout.dim[0].label = label
        assert first_frame_of(msg) is None, label


@pytest.mark.parametrize('azimuth_deg', [-179.0, -90.0, -40.0, 0.0, 45.0, 135.0, 180.0])
def test_an_azimuth_pose_round_trips_as_a_rotation_about_z(azimuth_deg):
    """
    /ssl/azimuth: orientation = rotation about z (REP 103), variance in covariance[35].

    The position variances say "unknown" (two ears give no position), not 0 (issue 36).
    """
    pose = azimuth_to_pose(math.radians(azimuth_deg), variance_rad2=0.25,
                           stamp=Time(sec=3, nanosec=5), frame_id='head_link')
    q = pose.pose.pose.orientation
    assert (q.x, q.y) == (0.0, 0.0)
    assert q.z == pytest.approx(math.sin(math.radians(azimuth_deg) / 2))
    covariance = np.reshape(pose.pose.covariance, (6, 6))
    assert covariance[5, 5] == 0.25
    assert all(variance >= 1e6 for variance in np.diag(covariance)[:3])
    assert np.count_nonzero(covariance) == 4                  # no correlations, roll/pitch 0
    assert (pose.header.frame_id, pose.header.stamp.sec) == ('head_link', 3)
    back = math.degrees(azimuth_of_pose(pose))
    assert math.isclose(math.remainder(back - azimuth_deg, 360.0), 0.0, abs_tol=1e-9)


def test_the_azimuth_of_any_pose_message_and_of_a_bad_quaternion():
    """A PoseStamped reads alike (/head/goal); a zero quaternion is one ParameterError."""
    goal = PoseStamped()
    goal.pose.orientation.z, goal.pose.orientation.w = math.sin(0.5), math.cos(0.5)
    assert azimuth_of_pose(goal) == pytest.approx(1.0)
    goal.pose.orientation.w = goal.pose.orientation.z = 0.0
    with pytest.raises(ParameterError, match='zero quaternion'):
        azimuth_of_pose(goal)


def test_a_chunk_without_a_counter_is_numbered_and_one_with_a_counter_kept():
    """The bag player's numbering: only /audio/stereo chunks that carry no counter."""
    audio = np.zeros((64, 2), np.int16)
    plain, counted = stereo_to_msg(audio), stereo_to_msg(audio, first_frame=7)
    assert number_chunk(plain, 4096) and first_frame_of(plain) == 4096
    assert msg_to_stereo(plain).shape == (64, 2)
    assert not number_chunk(counted, 4096) and first_frame_of(counted) == 7
    assert not number_chunk(Int16MultiArray(), 0)           # not the layout: left alone
