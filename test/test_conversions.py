"""The /audio/stereo Int16MultiArray <-> numpy conversion (needs the message packages)."""

import array

from binaural_ssl.errors import AudioFormatError
from binaural_ssl.nodes.conversions import first_frame_of, msg_to_stereo, stereo_to_msg
import numpy as np
import pytest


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
