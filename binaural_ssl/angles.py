"""
Angle conventions, kept in one place (docs/interfaces.md, REP 103).

Azimuth 0 is straight ahead of the nose, positive toward the robot's left (counter-clockwise
seen from above). The paper's loudspeaker angle theta runs 0..180 deg with 90 in front and
0 at the robot's right ear, so ``theta = azimuth_deg + 90``.
"""

import numpy as np
import numpy.typing as npt

PAPER_THETAS_DEG = np.arange(0.0, 181.0, 15.0)
"""The 13 loudspeaker angles of the paper's VR lab (Sec. III-B), theta in degrees."""


def azimuth_to_theta_deg(azimuth_deg: npt.ArrayLike) -> npt.NDArray[np.float64] | float:
    """Map a REP 103 azimuth (deg) to the paper's theta (deg): ``theta = azimuth + 90``."""
    result = np.asarray(azimuth_deg, dtype=np.float64) + 90.0
    return float(result) if result.ndim == 0 else result


def theta_to_azimuth_deg(theta_deg: npt.ArrayLike) -> npt.NDArray[np.float64] | float:
    """Map the paper's theta (deg) to a REP 103 azimuth (deg): ``azimuth = theta - 90``."""
    result = np.asarray(theta_deg, dtype=np.float64) - 90.0
    return float(result) if result.ndim == 0 else result


PAPER_AZIMUTHS_DEG = theta_to_azimuth_deg(PAPER_THETAS_DEG)
"""The paper's 13 angles as azimuths: -90..+90 deg in 15-degree steps."""


def wrap_deg(angle_deg: npt.ArrayLike) -> npt.NDArray[np.float64] | float:
    """Wrap degrees into [-180, 180)."""
    result = (np.asarray(angle_deg, dtype=np.float64) + 180.0) % 360.0 - 180.0
    return float(result) if result.ndim == 0 else result


def wrap_rad(angle_rad: npt.ArrayLike) -> npt.NDArray[np.float64] | float:
    """Wrap radians into [-pi, pi)."""
    result = (np.asarray(angle_rad, dtype=np.float64) + np.pi) % (2.0 * np.pi) - np.pi
    return float(result) if result.ndim == 0 else result


def angular_difference_deg(a_deg: npt.ArrayLike, b_deg: npt.ArrayLike):
    """Smallest signed difference ``a - b`` in degrees, in [-180, 180)."""
    return wrap_deg(np.asarray(a_deg, dtype=np.float64) - np.asarray(b_deg, dtype=np.float64))


def world_from_head_rad(head_relative_rad: float, neck_yaw_rad: float) -> float:
    """World azimuth of a head-relative direction: ``world = head_relative + neck_yaw``."""
    return float(wrap_rad(head_relative_rad + neck_yaw_rad))


def head_from_world_rad(world_rad: float, neck_yaw_rad: float) -> float:
    """Head-relative azimuth of a world direction: ``head_relative = world - neck_yaw``."""
    return float(wrap_rad(world_rad - neck_yaw_rad))


def mirror_front_back_deg(azimuth_deg: npt.ArrayLike):
    """Return the azimuth with the same interaural cues in the other hemifield (180 - az)."""
    return wrap_deg(180.0 - np.asarray(azimuth_deg, dtype=np.float64))
