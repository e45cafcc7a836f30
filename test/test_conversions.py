"""The /audio/stereo Int16MultiArray <-> numpy conversion (needs the message packages)."""

import array

from binaural_ssl.errors import AudioFormatError
from binaural_ssl.nodes.conversions import msg_to_stereo, stereo_to_msg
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
