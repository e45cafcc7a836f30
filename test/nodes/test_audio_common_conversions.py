"""audio_common's messages (their published definitions, through rosbags) -> stereo frames."""

from audio_common_test_utils import chunk_message, info_message, typestore
from binaural_ssl.errors import AudioFormatError
from binaural_ssl.nodes.conversions import (audio_data_to_stereo, audio_stamped_to_stereo,
                                            check_audio_info, first_frame_of, msg_to_stereo,
                                            stamp_ns, stereo_to_msg)
import numpy as np
import pytest

RATE_HZ = 16000


@pytest.fixture
def frames(rng):
    """Give 256 int16 frames whose left and right channels differ."""
    pcm = rng.integers(-30000, 30000, size=(256, 2)).astype(np.int16)
    pcm[:, 1] //= 3
    return pcm


@pytest.mark.parametrize('flavor', ['ros_drivers', 'mgonzs13'])
def test_a_chunk_is_read_back_frame_for_frame_through_cdr(flavor, frames):
    """Serialized and deserialized as on the wire, left stays left and every sample is kept."""
    store = typestore(flavor)
    msg = chunk_message(flavor, store, frames, stamp_ns=5_123_456_789, rate_hz=RATE_HZ)
    msg = store.deserialize_cdr(store.serialize_cdr(msg, msg.__msgtype__), msg.__msgtype__)
    out = (audio_data_to_stereo(msg.audio) if flavor == 'ros_drivers'
           else audio_stamped_to_stereo(msg.audio, sample_rate_hz=RATE_HZ))
    assert out.dtype == np.int16 and np.array_equal(out, frames)
    assert stamp_ns(msg.header) == 5_123_456_789
    relayed = stereo_to_msg(out, first_frame=4096)
    assert np.array_equal(msg_to_stereo(relayed), frames) and first_frame_of(relayed) == 4096


def test_a_ros_drivers_info_must_say_stereo_s16le_pcm_at_the_rate():
    """The capture node's AudioInfo (wave) passes; each other value is named."""
    store = typestore('ros_drivers')
    check_audio_info(info_message(store, rate_hz=RATE_HZ), sample_rate_hz=RATE_HZ)
    for changed, said in (({'channels': 1}, '1 channel'), ({'rate_hz': 48000}, '48000 Hz'),
                          ({'sample_format': 'S32LE'}, "'S32LE'"),
                          ({'coding_format': 'mp3'}, "'mp3'")):
        info = info_message(store, **{'rate_hz': RATE_HZ, **changed})
        with pytest.raises(AudioFormatError, match=f'{said}.*expected 2 channels.*16000'):
            check_audio_info(info, sample_rate_hz=RATE_HZ)


def test_ros_drivers_bytes_must_hold_whole_stereo_frames(frames):
    """A byte count that is not a multiple of 4 (2 channels x int16) is refused."""
    store = typestore('ros_drivers')
    msg = chunk_message('ros_drivers', store, frames, stamp_ns=1, rate_hz=RATE_HZ)
    msg.audio.data = msg.audio.data[:-2]
    with pytest.raises(AudioFormatError, match='1022 bytes, not whole frames'):
        audio_data_to_stereo(msg.audio)


@pytest.mark.parametrize('field, value, said', [
    ('format', 1, 'format 1'), ('channels', 1, '1 channel'), ('rate', 44100, '44100 Hz')])
def test_an_mgonzs13_chunk_must_say_int16_stereo_at_the_rate(frames, field, value, said):
    """Float samples (paFloat32 = 1), mono or another rate: one line naming it."""
    store = typestore('mgonzs13')
    msg = chunk_message('mgonzs13', store, frames, stamp_ns=1, rate_hz=RATE_HZ)
    setattr(msg.audio.info, field, value)
    with pytest.raises(AudioFormatError, match=f'{said}.*expected int16'):
        audio_stamped_to_stereo(msg.audio, sample_rate_hz=RATE_HZ)


def test_the_launch_scripts_know_the_relays_inputs_and_topics():
    """sets.py (no rclpy) names the relay's inputs and the topics it reads as the node does."""
    from binaural_ssl.launch.sets import AUDIO_COMMON_TOPICS
    from binaural_ssl.nodes import topics
    from binaural_ssl.nodes.audio_common_relay import INPUTS
    assert AUDIO_COMMON_TOPICS == {
        'AudioDataStamped': [f'/{topics.AUDIO_COMMON_STAMPED}', f'/{topics.AUDIO_COMMON_INFO}'],
        'AudioStamped': [f'/{topics.AUDIO_COMMON_AUDIO}']}
    assert set(INPUTS) == set(AUDIO_COMMON_TOPICS)
