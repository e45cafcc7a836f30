"""
``sensor_msgs/JointState`` serialized by hand, for a node that publishes one at 100 Hz or more.

rclpy publishes a message object by converting it field by field (the generated setters check
every value in Python, then C copies it into the middleware's struct); for a joint state at
100 Hz that conversion cost more CPU than the rest of the mock neck's tick. A publisher also
takes the message's serialized bytes (``Publisher.publish(bytes)``), which are built here:
CDR, little endian, each primitive aligned to its size from the start of the body (after the
4-byte encapsulation header), as ``rclpy.serialization`` reads them (the tests deserialize
them). The joint names and the frame are fixed per serializer, so a message is two
precompiled ``struct`` packs around their bytes.
"""

import struct

_ENCAPSULATION = b'\x00\x01\x00\x00'     # CDR_LE, no options
_STAMP = struct.Struct('<iI')           # header.stamp: sec, nanosec (offset 0 of the body)


def _padding(offset: int, size: int) -> int:
    return -offset % size


def _uint32(offset: int, value: int) -> bytes:
    """Return the padding to 4 bytes from ``offset``, then ``value``."""
    return bytes(_padding(offset, 4)) + struct.pack('<I', value)


def _string(offset: int, text: str) -> bytes:
    """Return the CDR of a string from ``offset``: its length with the NUL, its bytes, the NUL."""
    raw = text.encode() + b'\0'
    return _uint32(offset, len(raw)) + raw


def _strings(offset: int, texts) -> bytes:
    """Return the CDR of a string sequence from ``offset``: its length, then each string."""
    out = _uint32(offset, len(texts))
    for text in texts:
        out += _string(offset + len(out), text)
    return out


class JointStateSerializer:
    """Serialize JointStates of fixed joint names and frame: ``serialize(stamp_ns, positions)``."""

    def __init__(self, names, frame_id: str = ''):
        frame = _string(_STAMP.size, frame_id)
        self._fixed = frame + _strings(_STAMP.size + len(frame), list(names))
        self._offset = _STAMP.size + len(self._fixed)
        self._tails: dict[tuple[int, int, int], struct.Struct] = {}

    def _tail(self, sizes: tuple[int, int, int]) -> struct.Struct:
        """Return the packer of position, velocity and effort of these lengths (with padding)."""
        fmt, offset = '<', self._offset
        for size in sizes:
            pad = _padding(offset, 4)
            fmt += 'x' * pad + 'I'
            offset += pad + 4
            if size:
                pad = _padding(offset, 8)
                fmt += 'x' * pad + f'{size}d'
                offset += pad + 8 * size
        return struct.Struct(fmt)

    def __call__(self, stamp_ns: int, positions, velocities=(), efforts=()) -> bytes:
        """Return the serialized message stamped ``stamp_ns`` (ns since the epoch)."""
        sizes = (len(positions), len(velocities), len(efforts))
        tail = self._tails.get(sizes)
        if tail is None:
            tail = self._tails[sizes] = self._tail(sizes)
        return b''.join((_ENCAPSULATION, _STAMP.pack(*divmod(stamp_ns, 1_000_000_000)),
                         self._fixed, tail.pack(sizes[0], *positions, sizes[1], *velocities,
                                                sizes[2], *efforts)))
