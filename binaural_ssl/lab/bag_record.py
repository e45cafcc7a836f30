"""
Write a rendered scene as a rosbag2 (mcap or sqlite3, metadata version 9 with type hashes).

The bag holds what a robot would have recorded in the paper's VR lab (Sec. III-B):

==========================  ===============================  ==================================
topic                       type                             when (bag time)
==========================  ===============================  ==================================
``/audio/stereo``           std_msgs/msg/Int16MultiArray     at the END of each chunk of
                                                             ``chunk_frames`` frames (when a
                                                             driver could publish it)
``/joint_states``           sensor_msgs/msg/JointState       every 1/``joint_state_rate_hz``
                                                             from t = 0; ``neck_yaw`` (rad)
``/scene/source_azimuth``   std_msgs/msg/Float64             at each utterance start; world
                                                             azimuth (rad, REP 103)
``/scene/utterance``        std_msgs/msg/String              at each utterance start
==========================  ===============================  ==================================

Messages are serialized with rosbags' own Jazzy message classes, so recording needs no rclpy.
Every message is written in timestamp order.
"""

from dataclasses import dataclass
import heapq
import math
from pathlib import Path
import shutil
import time
from typing import Any, Iterator

from binaural_ssl.angles import wrap_rad
from binaural_ssl.audio import to_int16, validate_sample_rate, validate_stereo
from binaural_ssl.audio_stream import frames_label
from binaural_ssl.bag.topics import (
    AUDIO_TOPIC, jazzy_typestore, JOINT_STATES_TOPIC, SCENE_TOPICS, SOURCE_AZIMUTH_TOPIC,
    UTTERANCE_TOPIC)
from binaural_ssl.errors import DataFormatError, ParameterError
import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.errors import WriterError
from rosbags.rosbag2.storage_mcap import Channel, McapWriter, write_channel, write_string

STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class RecordConfig:
    """How a scene becomes a bag: storage plugin, audio chunking, joint-state rate, clock."""

    storage: str = 'mcap'
    chunk_frames: int = 1024
    joint_state_rate_hz: float = 50.0
    joint_name: str = 'neck_yaw'
    start_time_ns: int | None = None  # None: wall clock at recording, like a real recording

    def __post_init__(self):
        """Validate every field, naming the value and the bound."""
        if self.storage not in STORAGES:
            raise ParameterError(
                f'storage must be one of {sorted(STORAGES)}, got {self.storage!r}')
        if not 16 <= self.chunk_frames <= 65536 or int(self.chunk_frames) != self.chunk_frames:
            raise ParameterError(
                f'chunk_frames must be a whole number between 16 and 65536, '
                f'got {self.chunk_frames}')
        if not 1.0 <= self.joint_state_rate_hz <= 1000.0:
            raise ParameterError(
                f'joint_state_rate_hz must be between 1 and 1000 Hz, '
                f'got {self.joint_state_rate_hz}')
        if not self.joint_name:
            raise ParameterError('joint_name must not be empty')
        if self.start_time_ns is not None and not 0 < self.start_time_ns < 2**62:
            raise ParameterError(
                f'start_time_ns must be positive and below 2**62, got {self.start_time_ns}')


class _JazzyMcapWriter(McapWriter):
    """rosbags' mcap writer, plus the ``topic_type_hash`` channel key that Jazzy writes."""

    def add_connection(self, connection, offered_qos_profiles: str) -> None:
        """Add a channel whose metadata holds the QoS profiles and the RIHS01 type hash."""
        metadata = bytearray()
        for key, value in (('offered_qos_profiles', offered_qos_profiles),
                           ('topic_type_hash', connection.digest)):
            buf = _Bytes()
            write_string(buf, key)
            write_string(buf, value)
            metadata += buf.data
        self.channels.append(Channel(
            connection.id, connection.msgtype, connection.topic,
            connection.ext.serialization_format, bytes(metadata)))
        self.channel_stats[connection.id] = 0
        write_channel(self.chunk.bio, self.channels[-1], self.schemas)


class _Bytes:
    """Minimal binary sink for rosbags' ``write_string``."""

    def __init__(self):
        self.data = bytearray()

    def write(self, chunk) -> int:
        """Append bytes and return their count."""
        self.data += chunk
        return len(chunk)


class _Writer(Writer):
    """rosbags' Writer with the Jazzy-flavoured mcap plugin."""

    STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: _JazzyMcapWriter}


def _rendered(scene: Any):
    """Return a rendered scene (``audio``, ``sample_rate_hz``, ``segments``, ``head_yaw_deg``)."""
    if hasattr(scene, 'audio'):
        return scene
    from binaural_ssl.lab.sim.scene import load_scene, render_scene
    if isinstance(scene, (str, Path, dict)):
        scene = load_scene(scene)
    return render_scene(scene)


def _check_scene(scene) -> tuple[np.ndarray, int, list]:
    """Validate a rendered scene; return int16 audio ``(frames, 2)``, rate and segments."""
    rate = validate_sample_rate(scene.sample_rate_hz)
    audio = scene.audio
    pcm = audio if getattr(audio, 'dtype', None) == np.int16 else to_int16(
        validate_stereo(audio, name='scene audio'))
    validate_stereo(pcm, name='scene audio')
    duration_s = pcm.shape[0] / rate
    segments = list(scene.segments)
    for seg in segments:
        if not (0.0 <= seg.start_s <= seg.end_s and math.isfinite(seg.end_s)):
            raise DataFormatError(
                f'segment times must satisfy 0 <= start_s <= end_s, got '
                f'{seg.start_s}..{seg.end_s} s')
        if seg.start_s > duration_s:
            raise DataFormatError(
                f'segment starts at {seg.start_s} s, after the end of the audio '
                f'({duration_s:.3f} s)')
        if not math.isfinite(seg.world_azimuth_deg):
            raise DataFormatError(
                f'segment world_azimuth_deg must be finite, got {seg.world_azimuth_deg}')
    return pcm, rate, sorted(segments, key=lambda s: s.start_s)


def _cdr(typestore, msg, msgtype: str) -> bytes:
    """
    Serialize ``msg`` to CDR, zero-padded to a multiple of 4 bytes.

    Fast DDS pads every serialized payload on the wire to 4 bytes, so ``ros2 bag record``
    stores padded payloads; padding here too makes a replay arrive byte for byte as stored.
    """
    data = bytes(typestore.serialize_cdr(msg, msgtype))
    return data + bytes(-len(data) % 4)


def _audio_events(pcm, rate, cfg, t0_ns, typestore) -> Iterator[tuple[int, int, bytes]]:
    """Yield ``(stamp_ns, order, cdr)`` per chunk, stamped at the chunk's end."""
    msg_cls = typestore.types['std_msgs/msg/Int16MultiArray']
    layout_cls = typestore.types['std_msgs/msg/MultiArrayLayout']
    dim_cls = typestore.types['std_msgs/msg/MultiArrayDimension']
    for start in range(0, pcm.shape[0], cfg.chunk_frames):
        chunk = np.ascontiguousarray(pcm[start:start + cfg.chunk_frames])
        frames = chunk.shape[0]
        # Same layout and frame counter as binaural_ssl.nodes.conversions.stereo_to_msg
        # (docs/interfaces.md).
        msg = msg_cls(
            layout=layout_cls(dim=[dim_cls(label=frames_label(start), size=frames,
                                           stride=2 * frames),
                                   dim_cls(label='channels', size=2, stride=2)],
                              data_offset=0),
            data=chunk.reshape(-1))
        stamp = t0_ns + round((start + frames) * NS_PER_S / rate)
        yield stamp, 3, _cdr(typestore, msg, 'std_msgs/msg/Int16MultiArray')


def _joint_events(scene, duration_s, cfg, t0_ns, typestore):
    """Yield ``(stamp_ns, order, cdr)`` of ``/joint_states`` with the scene's head yaw."""
    js_cls = typestore.types['sensor_msgs/msg/JointState']
    header_cls = typestore.types['std_msgs/msg/Header']
    time_cls = typestore.types['builtin_interfaces/msg/Time']
    n = int(math.floor(duration_s * cfg.joint_state_rate_hz + 1e-9)) + 1
    half_step_s = 0.5 / cfg.joint_state_rate_hz
    for i in range(n):
        t_s = i / cfg.joint_state_rate_hz
        yaw_rad = math.radians(float(scene.head_yaw_deg(t_s)))
        if not math.isfinite(yaw_rad):
            raise DataFormatError(f'head_yaw_deg({t_s:.3f} s) is not finite')
        t_lo, t_hi = max(0.0, t_s - half_step_s), min(duration_s, t_s + half_step_s)
        velocity = 0.0 if t_hi <= t_lo else math.radians(
            float(scene.head_yaw_deg(t_hi)) - float(scene.head_yaw_deg(t_lo))) / (t_hi - t_lo)
        stamp = t0_ns + round(i * NS_PER_S / cfg.joint_state_rate_hz)
        msg = js_cls(
            header=header_cls(stamp=time_cls(sec=stamp // NS_PER_S, nanosec=stamp % NS_PER_S),
                              frame_id=''),
            name=[cfg.joint_name], position=np.array([yaw_rad]),
            velocity=np.array([velocity]), effort=np.array([], dtype=np.float64))
        yield stamp, 0, _cdr(typestore, msg, 'sensor_msgs/msg/JointState')


MOVING_TRUTH_PERIOD_S = 0.1


def _segment_events(segments, t0_ns, typestore):
    """
    Yield ground truth: azimuth (order 1) and sentence (order 2) at each utterance start.

    A moving talker (``end_world_azimuth_deg`` differs) also gets its azimuth every
    ``MOVING_TRUTH_PERIOD_S`` while it speaks (``Segment.world_azimuth_at``).
    """
    f64 = typestore.types['std_msgs/msg/Float64']
    string = typestore.types['std_msgs/msg/String']
    events = []
    for seg in segments:
        stamp = t0_ns + round(seg.start_s * NS_PER_S)
        events.append((stamp, 2, _cdr(typestore, string(data=str(seg.text)),
                                      'std_msgs/msg/String')))
        times = [seg.start_s]
        end_deg = getattr(seg, 'end_world_azimuth_deg', seg.world_azimuth_deg)
        if hasattr(seg, 'world_azimuth_at') and end_deg != seg.world_azimuth_deg:
            n = int(math.floor((seg.end_s - seg.start_s) / MOVING_TRUTH_PERIOD_S + 1e-9))
            times += [seg.start_s + k * MOVING_TRUTH_PERIOD_S for k in range(1, n + 1)]
        for t_s in times:
            deg = seg.world_azimuth_at(t_s) if len(times) > 1 else seg.world_azimuth_deg
            azimuth_rad = float(wrap_rad(math.radians(deg)))
            events.append((t0_ns + round(t_s * NS_PER_S), 1,
                           _cdr(typestore, f64(data=azimuth_rad), 'std_msgs/msg/Float64')))
    yield from sorted(events, key=lambda e: (e[0], e[1]))


def record_scene(scene: Any, out_path: str | Path, *, storage: str = 'mcap',
                 chunk_frames: int = 1024, joint_state_rate_hz: float = 50.0,
                 joint_name: str = 'neck_yaw', start_time_ns: int | None = None) -> Path:
    """
    Render ``scene`` (if needed) and write it as a rosbag2 directory at ``out_path``.

    Parameters
    ----------
    scene
        A rendered scene (``audio (frames, 2)`` float or int16, ``sample_rate_hz``,
        ``segments`` with ``start_s, end_s, world_azimuth_deg, text``, ``head_yaw_deg(t_s)``),
        or a scene (path to YAML, dict, ``Scene``) for ``binaural_ssl.lab.sim.scene``.
    out_path
        Bag directory to create; it must not exist.
    storage
        ``'mcap'`` (default) or ``'sqlite3'``.
    chunk_frames
        Frames per ``/audio/stereo`` message (the last one may be shorter).
    joint_state_rate_hz
        Rate of ``/joint_states``.
    joint_name
        Name of the neck yaw joint.
    start_time_ns
        Bag time of the scene's t = 0 (default: now, rounded to the millisecond).

    Returns
    -------
    Path
        The bag directory (with ``metadata.yaml``, version 9).

    """
    cfg = RecordConfig(storage=storage, chunk_frames=chunk_frames,
                       joint_state_rate_hz=joint_state_rate_hz, joint_name=joint_name,
                       start_time_ns=start_time_ns)
    out_path = Path(out_path)
    if out_path.exists():
        raise ParameterError(f'{out_path} exists already; not overwriting a bag')
    try:    # as `mkdir -p`: `-o out/bags/run1` works on a fresh checkout
        out_path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ParameterError(f'cannot create the directory {out_path.parent} of the bag '
                             f'({exc.strerror})') from None
    rendered = _rendered(scene)
    pcm, rate, segments = _check_scene(rendered)
    duration_s = pcm.shape[0] / rate
    t0_ns = cfg.start_time_ns or time.time_ns() // 1_000_000 * 1_000_000
    typestore = jazzy_typestore()
    events = heapq.merge(
        _joint_events(rendered, duration_s, cfg, t0_ns, typestore),
        _segment_events(segments, t0_ns, typestore),
        _audio_events(pcm, rate, cfg, t0_ns, typestore))
    writer = _Writer(out_path, version=9, storage_plugin=STORAGES[cfg.storage])
    try:
        writer.open()
        conns = [writer.add_connection(spec.name, spec.msgtype, typestore=typestore,
                                       offered_qos_profiles=[spec.offered_qos])
                 for spec in SCENE_TOPICS]
        by_order = {0: conns[1], 1: conns[2], 2: conns[3], 3: conns[0]}
        assert [c.topic for c in conns] == [AUDIO_TOPIC, JOINT_STATES_TOPIC,
                                            SOURCE_AZIMUTH_TOPIC, UTTERANCE_TOPIC]
        for key, value in (('sample_rate_hz', str(rate)), ('chunk_frames', str(cfg.chunk_frames)),
                           ('joint_name', cfg.joint_name), ('producer', 'binaural_ssl')):
            writer.set_custom_data(f'binaural_ssl.{key}', value)
        for stamp, order, data in events:
            writer.write(by_order[order], stamp, data)
        writer.close()
    except BaseException as exc:
        writer.abort()
        shutil.rmtree(out_path, ignore_errors=True)
        if isinstance(exc, WriterError):
            raise DataFormatError(f'cannot write bag {out_path}: {exc}') from None
        raise
    return out_path
