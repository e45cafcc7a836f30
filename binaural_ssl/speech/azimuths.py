"""
The talker's azimuth during an utterance, from a history of stamped SSL estimates (no rclpy).

The ASR bridge with ``channel: ssl`` keeps the recent ``/ssl/azimuth`` estimates here and asks,
for each utterance, where the talker was: the circular mean of the estimates stamped inside
the utterance, else the latest one at most ``max_age_s`` old before its end, else None (the
pipeline then takes the louder ear).
"""

from collections import deque
import math
import threading

import numpy as np
import numpy.typing as npt

INSIDE_SLACK_S = 0.1
"""An estimate stamped this soon after the utterance's end still counts as inside it (its
window ends with the utterance's last samples)."""


def circular_mean_deg(azimuths_deg: npt.ArrayLike) -> float:
    """Return the circular mean of angles in degrees (170 and -170 average to 180)."""
    radians = np.radians(np.asarray(azimuths_deg, dtype=np.float64))
    return float(np.degrees(math.atan2(np.sin(radians).mean(), np.cos(radians).mean())))


class AzimuthHistory:
    """The last ``maxlen`` ``(stamp_s, azimuth_deg)`` estimates; safe across threads."""

    def __init__(self, maxlen: int = 200):
        self._estimates: deque[tuple[float, float]] = deque(maxlen=maxlen)
        self._lock = threading.Lock()

    def __len__(self) -> int:
        """Return how many estimates are remembered."""
        with self._lock:
            return len(self._estimates)

    def add(self, stamp_s: float, azimuth_deg: float) -> None:
        """Remember one estimate."""
        with self._lock:
            self._estimates.append((stamp_s, azimuth_deg))

    def during(self, start_s: float, end_s: float, *, max_age_s: float) -> float | None:
        """Return the talker's azimuth (deg) during ``[start_s, end_s]``, None if unknown."""
        with self._lock:
            estimates = list(self._estimates)
        inside = [az for stamp, az in estimates if start_s <= stamp <= end_s + INSIDE_SLACK_S]
        if inside:
            return circular_mean_deg(inside)
        recent = [az for stamp, az in estimates if end_s - max_age_s <= stamp]
        return recent[-1] if recent else None
