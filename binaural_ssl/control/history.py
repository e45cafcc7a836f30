"""
A short history of the neck yaw, so each SSL estimate is read with the yaw of its own window.

An estimate stamped at the end of a 0.5 s window reaches the controller after the window and
the processing; if the head turned meanwhile, adding the *latest* yaw to the head-relative
azimuth misplaces the talker by the distance turned. ``YawHistory`` interpolates the
``/joint_states`` samples at the window's stamp instead.
"""

from bisect import bisect_left, bisect_right
import math

from binaural_ssl.errors import ParameterError

TIME_JUMP_BACK_S = 1.0
"""A sample this much older than the newest one means the clock restarted: start over."""


class YawHistory:
    """
    Timestamped neck yaw samples (rad) of the last ``max_age_s`` seconds.

    Parameters
    ----------
    max_age_s
        Samples older than the newest one by more than this are forgotten.
    max_gap_s
        ``at(stamp)`` answers for a stamp after the newest sample only up to this gap (the
        neck is assumed to stay where it was reported); later stamps give ``None``.

    """

    def __init__(self, max_age_s: float = 5.0, *, max_gap_s: float = 0.25) -> None:
        if not (math.isfinite(max_age_s) and max_age_s > 0.0):
            raise ParameterError(f'max_age_s must be above 0 s, got {max_age_s}')
        if not (math.isfinite(max_gap_s) and max_gap_s >= 0.0):
            raise ParameterError(f'max_gap_s must be at least 0 s, got {max_gap_s}')
        self.max_age_s = float(max_age_s)
        self.max_gap_s = float(max_gap_s)
        self._stamps: list[float] = []
        self._yaws: list[float] = []
        self.rejected = 0

    def __len__(self) -> int:
        """Return the number of stored samples."""
        return len(self._stamps)

    def clear(self) -> None:
        """Forget all samples."""
        self._stamps.clear()
        self._yaws.clear()

    def add(self, stamp_s: float, yaw_rad: float) -> bool:
        """
        Store one sample; return False (and count it) when it is rejected.

        Non-finite values and samples not newer than the newest one are rejected; a sample
        more than ``TIME_JUMP_BACK_S`` older than the newest one clears the history (the clock
        restarted, e.g. a bag looped).
        """
        if not (math.isfinite(stamp_s) and math.isfinite(yaw_rad)):
            self.rejected += 1
            return False
        if self._stamps and stamp_s <= self._stamps[-1]:
            if stamp_s < self._stamps[-1] - TIME_JUMP_BACK_S:
                self.clear()
            else:
                self.rejected += 1
                return False
        self._stamps.append(float(stamp_s))
        self._yaws.append(float(yaw_rad))
        cut = bisect_left(self._stamps, stamp_s - self.max_age_s)
        if cut > 0:
            del self._stamps[:cut]
            del self._yaws[:cut]
        return True

    def latest(self) -> tuple[float, float] | None:
        """Return the newest ``(stamp_s, yaw_rad)`` or None when empty."""
        if not self._stamps:
            return None
        return self._stamps[-1], self._yaws[-1]

    def at(self, stamp_s: float) -> float | None:
        """
        Return the yaw (rad) at ``stamp_s``, linearly interpolated between samples.

        None when the stamp is before the oldest sample or more than ``max_gap_s`` after the
        newest one (the yaw at that time is unknown).
        """
        if not self._stamps or not math.isfinite(stamp_s):
            return None
        if stamp_s >= self._stamps[-1]:
            if stamp_s - self._stamps[-1] <= self.max_gap_s:
                return self._yaws[-1]
            return None
        if stamp_s < self._stamps[0]:
            return None
        i = bisect_right(self._stamps, stamp_s)
        t0, t1 = self._stamps[i - 1], self._stamps[i]
        y0, y1 = self._yaws[i - 1], self._yaws[i]
        return y0 + (y1 - y0) * (stamp_s - t0) / (t1 - t0)

    def sweep(self, start_s: float, end_s: float) -> float | None:
        """
        Return how far (rad, max - min) the yaw moved during ``[start_s, end_s]``.

        The part of the interval before the oldest sample is not known and is left out; None
        when the yaw at ``end_s`` is unknown.
        """
        end_yaw = self.at(end_s)
        if end_yaw is None:
            return None
        start_s = max(start_s, self._stamps[0])
        start_yaw = self.at(start_s)
        lo = bisect_right(self._stamps, start_s)
        hi = bisect_left(self._stamps, end_s)
        inside = self._yaws[lo:hi] + [end_yaw] + ([] if start_yaw is None else [start_yaw])
        return max(inside) - min(inside)
