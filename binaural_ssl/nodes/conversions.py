"""
Message <-> numpy conversion, in this one module and nowhere else.

``/audio/stereo`` is a ``std_msgs/Int16MultiArray`` of interleaved L,R frames with
``layout.dim[0] = {'frames', N, 2N}`` and ``layout.dim[1] = {'channels', 2, 2}``
(docs/interfaces.md). Reading uses ``np.frombuffer``; writing fills ``msg.data`` from an
``array.array('h')``, which is ~100x cheaper than assigning an ndarray.

The message has no sequence number, so the publishers of this package mark each chunk's place
in the stream in the frames label: ``'frames:first_frame=K'``, K = the index of the chunk's
first frame since the publisher started (an addition to the contract: a reader that ignores
labels sees the same layout, and a plain ``'frames'`` label, from any other publisher, just
carries no counter; the bag player numbers such chunks as it plays them: ``number_chunk``).
Subscribers count the frames lost in between (``audio_stream``).

audio_common's messages (docs/interfaces.md, ``audio_common_relay``) become the same frames:
ros-drivers' ``AudioDataStamped`` (bytes of S16LE PCM, described by a separate ``AudioInfo``)
and mgonzs13's ``AudioStamped`` (``int16_data`` with its own ``info``). Their readers take
only attributes, so rosbags' message dataclasses work as well as rclpy's messages.

An azimuth travels as a pose's orientation, a rotation about z (REP 103; ``/ssl/azimuth``,
``/head/goal``): ``azimuth_to_pose`` and ``azimuth_of_pose`` convert, through
``control.geometry``'s quaternion functions, for every node and tool.
"""

import array

from binaural_ssl.audio_stream import frames_label, parse_frames_label
from binaural_ssl.control.geometry import quaternion_from_yaw, yaw_from_quaternion
from binaural_ssl.errors import AudioFormatError
from geometry_msgs.msg import PoseWithCovarianceStamped, Quaternion
import numpy as np
import numpy.typing as npt
from std_msgs.msg import Float32MultiArray, Int16MultiArray, MultiArrayDimension

CHANNELS = 2
UNKNOWN_VARIANCE = 1e9
"""Variance of a quantity not measured (here m^2: the talker's position, which two ears do not
give): large, as robot_localization users mark what a sensor does not measure. -1 flags "no
estimate" only in sensor_msgs/Imu; a negative variance breaks PoseWithCovariance consumers."""


def stereo_to_msg(audio: npt.NDArray, *, first_frame: int | None = None) -> Int16MultiArray:
    """
    Build an ``/audio/stereo`` message from ``(frames, 2)`` int16 or float audio.

    ``first_frame`` (the stream index of the chunk's first frame) goes into the frames label
    as ``'frames:first_frame=K'``, so that subscribers can count lost chunks; None: ``'frames'``.
    """
    if audio.ndim != 2 or audio.shape[1] != CHANNELS:
        raise AudioFormatError(f'audio must have shape (frames, 2), got {audio.shape}')
    if audio.dtype != np.int16:
        from binaural_ssl.audio import to_int16
        audio = to_int16(audio)
    frames = audio.shape[0]
    msg = Int16MultiArray()
    msg.layout.dim = [
        MultiArrayDimension(label=frames_label(first_frame), size=frames,
                            stride=frames * CHANNELS),
        MultiArrayDimension(label='channels', size=CHANNELS, stride=CHANNELS),
    ]
    msg.layout.data_offset = 0
    msg.data = array.array('h', np.ascontiguousarray(audio).tobytes())
    return msg


def msg_to_stereo(msg: Int16MultiArray) -> npt.NDArray[np.int16]:
    """
    Return the ``(frames, 2)`` int16 frames of an ``/audio/stereo`` message.

    Raises ``AudioFormatError`` (one line, for a throttled log and a drop counter) when the
    layout does not match docs/interfaces.md or the data length disagrees with it.
    """
    dims = msg.layout.dim
    if len(dims) != 2:
        raise AudioFormatError(
            f'audio layout must have 2 dims (frames, channels), got {len(dims)}')
    frames_dim, channels_dim = dims
    if channels_dim.size != CHANNELS:
        raise AudioFormatError(
            f'audio must have 2 channels (left, right), got {channels_dim.size}')
    if frames_dim.stride != frames_dim.size * CHANNELS or channels_dim.stride != CHANNELS:
        raise AudioFormatError(
            f'audio layout strides must be (2N, 2) for interleaved frames, got '
            f'({frames_dim.stride}, {channels_dim.stride}) with N={frames_dim.size}')
    data = np.frombuffer(msg.data, dtype=np.int16) if isinstance(msg.data, array.array) \
        else np.asarray(msg.data, dtype=np.int16)
    offset = msg.layout.data_offset
    expected = frames_dim.size * CHANNELS
    if data.size - offset != expected:
        raise AudioFormatError(
            f'audio data holds {data.size - offset} samples, layout says {expected} '
            f'({frames_dim.size} frames x 2)')
    return data[offset:].reshape(frames_dim.size, CHANNELS)


def first_frame_of(msg: Int16MultiArray) -> int | None:
    """Return the publisher's frame counter of an ``/audio/stereo`` message, None if absent."""
    dims = msg.layout.dim
    return parse_frames_label(dims[0].label) if dims else None


def number_chunk(msg: Int16MultiArray, first_frame: int) -> bool:
    """
    Mark an ``/audio/stereo`` message that has no frame counter with ``first_frame``.

    Returns True when it was marked; False (unchanged) when it carries a counter already or is
    not the layout of ``/audio/stereo`` (``msg_to_stereo`` refuses it: its reader will too).
    """
    if first_frame_of(msg) is not None:
        return False
    try:
        msg_to_stereo(msg)
    except AudioFormatError:
        return False
    msg.layout.dim[0].label = frames_label(first_frame)
    return True


def vector_to_msg(values: npt.ArrayLike, *, label: str) -> Float32MultiArray:
    """Build a 1-D ``Float32MultiArray`` whose single dim carries ``label`` (e.g. bin centres)."""
    values = np.asarray(values, dtype=np.float32).ravel()
    msg = Float32MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=label, size=values.size, stride=values.size)]
    msg.data = array.array('f', values.tobytes())
    return msg


def set_yaw(orientation: Quaternion, yaw_rad: float) -> Quaternion:
    """Fill ``orientation`` (a message's quaternion) with a rotation by ``yaw_rad`` about z."""
    orientation.x, orientation.y, orientation.z, orientation.w = quaternion_from_yaw(yaw_rad)
    return orientation


def azimuth_to_pose(azimuth_rad: float, *, variance_rad2: float, stamp,
                    frame_id: str) -> PoseWithCovarianceStamped:
    """
    Return the ``/ssl/azimuth`` message of a head-relative azimuth and its variance (rad^2).

    The orientation is the rotation about z by the azimuth; ``covariance[35]`` (yaw) holds the
    variance; ``stamp`` is a ``builtin_interfaces/Time``. Two ears measure a direction, no
    position: the variances of x, y and z are ``UNKNOWN_VARIANCE`` (0 would claim the
    position known exactly); roll and pitch are 0, the estimate lying in the head's horizontal
    plane by construction.
    """
    pose = PoseWithCovarianceStamped()
    pose.header.stamp = stamp
    pose.header.frame_id = frame_id
    set_yaw(pose.pose.pose.orientation, azimuth_rad)
    covariance = [0.0] * 36
    for axis in range(3):           # x, y, z
        covariance[7 * axis] = UNKNOWN_VARIANCE
    covariance[35] = float(variance_rad2)
    pose.pose.covariance = covariance
    return pose


def azimuth_of_pose(msg) -> float:
    """
    Return the azimuth (rad, in [-pi, pi]) of a pose message's orientation.

    ``msg`` is a ``PoseWithCovarianceStamped``, ``PoseStamped`` or ``Pose``. Raise
    ``ParameterError`` for a zero or non-finite quaternion.
    """
    pose = getattr(msg, 'pose', msg)
    pose = getattr(pose, 'pose', pose)
    q = pose.orientation
    return yaw_from_quaternion(q.x, q.y, q.z, q.w)


PA_INT16 = 8
"""PortAudio's ``paInt16``: the ``info.format`` of mgonzs13's int16 ``AudioStamped``."""
PCM_CODINGS = ('wave', 'raw')
"""ros-drivers' ``AudioInfo.coding_format`` of uncompressed PCM (its capture node says wave)."""


def _samples(values, dtype) -> npt.NDArray:
    """Return a message's number array (bytes, ``array.array``, numpy or list) as numpy."""
    if isinstance(values, (bytes, bytearray, memoryview, array.array)):
        return np.frombuffer(values, dtype=dtype)
    return np.asarray(values, dtype=dtype)


def stamp_ns(header) -> int:
    """Return a header's stamp in nanoseconds."""
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def check_audio_info(info, *, sample_rate_hz: int) -> None:
    """
    Raise ``AudioFormatError`` unless a ros-drivers ``AudioInfo`` describes what is relayed.

    That is 2 channels (left, right) of S16LE PCM (coding ``wave`` or ``raw``) at
    ``sample_rate_hz``; the error names what the info says and what is expected.
    """
    if (info.channels, info.sample_rate) == (CHANNELS, sample_rate_hz) \
            and info.sample_format.upper() == 'S16LE' \
            and info.coding_format.lower() in PCM_CODINGS:
        return
    raise AudioFormatError(
        f'AudioInfo says {info.channels} channel(s) at {info.sample_rate} Hz, sample format '
        f'{info.sample_format!r}, coding {info.coding_format!r}; expected 2 channels (left, '
        f'right) of S16LE PCM (wave) at sample_rate_hz {sample_rate_hz}')


def audio_data_to_stereo(audio) -> npt.NDArray[np.int16]:
    """Return the ``(frames, 2)`` int16 frames of a ros-drivers ``AudioData`` (S16LE bytes)."""
    raw = _samples(audio.data, np.uint8)
    if raw.size % (2 * CHANNELS):
        raise AudioFormatError(
            f'AudioData holds {raw.size} bytes, not whole frames of 2 int16 channels '
            f'(4 bytes each)')
    return raw.view('<i2').astype(np.int16, copy=False).reshape(-1, CHANNELS)


def audio_stamped_to_stereo(audio, *, sample_rate_hz: int) -> npt.NDArray[np.int16]:
    """
    Return the ``(frames, 2)`` int16 frames of mgonzs13's ``Audio`` (an ``AudioStamped.audio``).

    Its ``info`` must say int16 (``format`` paInt16 = 8), 2 interleaved channels (left, right)
    and ``sample_rate_hz``; otherwise ``AudioFormatError`` names what it says.
    """
    info = audio.info
    if (info.format, info.channels, info.rate) != (PA_INT16, CHANNELS, sample_rate_hz):
        raise AudioFormatError(
            f'AudioStamped info says format {info.format}, {info.channels} channel(s) at '
            f'{info.rate} Hz; expected int16 (format {PA_INT16}, paInt16), 2 channels (left, '
            f'right) at sample_rate_hz {sample_rate_hz}')
    samples = _samples(audio.audio_data.int16_data, np.int16)
    if samples.size % CHANNELS:
        raise AudioFormatError(
            f'AudioStamped holds {samples.size} int16 samples, not whole frames of 2 channels')
    return samples.reshape(-1, CHANNELS)
