"""
Yaw <-> quaternion and goal-direction helpers (pure math, no ROS message types).

The nodes unpack message fields into plain floats and call these, so the conventions are
tested without ROS: a rotation about z by ``yaw`` is ``(x, y, z, w) = (0, 0, sin(yaw/2),
cos(yaw/2))`` (REP 103).
"""

import math

from binaural_ssl.errors import ParameterError

# Below this norm a quaternion or a position does not define a direction.
TINY = 1e-9


def quaternion_from_yaw(yaw_rad: float) -> tuple[float, float, float, float]:
    """Return ``(x, y, z, w)`` of a rotation by ``yaw_rad`` about z."""
    return 0.0, 0.0, math.sin(yaw_rad / 2.0), math.cos(yaw_rad / 2.0)


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """
    Return the yaw (rad, in [-pi, pi]) of a quaternion, normalizing it first.

    Raise ParameterError for a zero or non-finite quaternion.
    """
    if not all(math.isfinite(v) for v in (x, y, z, w)):
        raise ParameterError(f'orientation must be finite, got {(x, y, z, w)}')
    norm = math.hypot(x, y, z, w)     # scaled inside: huge components do not overflow
    if norm < TINY:
        raise ParameterError(f'orientation must not be the zero quaternion, got {(x, y, z, w)}')
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def goal_direction_rad(position_xy: tuple[float, float],
                       orientation_xyzw: tuple[float, float, float, float]) -> float:
    """
    Return the world azimuth of a ``/head/goal`` pose (docs/interfaces.md).

    The bearing of the position when it is non-zero, else the orientation's yaw. Raise
    ParameterError when neither defines a direction.
    """
    px, py = position_xy
    if not (math.isfinite(px) and math.isfinite(py)):
        raise ParameterError(f'goal position must be finite, got {position_xy}')
    if math.hypot(px, py) > TINY:
        return math.atan2(py, px)
    return yaw_from_quaternion(*orientation_xyzw)
