"""
Front or back from a turn of the head: the hemifield a binaural estimate cannot tell.

Two ears hear a talker at head-relative azimuth ``r`` and one at its mirror ``180 - r`` with
the same interaural cues, so a frontal model reports the lateral angle ``asin(sin r)`` of
either, and a full-circle model sometimes reports the mirror. Turning the head tells them
apart (Wallach 1940; Ma, May & Brown 2017): with the talker at world azimuth ``w`` and the neck
at yaw ``y`` the head-relative azimuth is ``r = w - y`` (``binaural_ssl.angles``), so

- a talker in front (lateral angle ``l = r``) moves *against* the turn: ``dl/dy = -1``;
- a talker behind, heard at its mirror ``l = 180 - r = 180 - w + y``, moves *with* it:
  ``dl/dy = +1``.

In general (also across the interaural axis, where the lateral angle folds back) the two
hypotheses made from the first estimate, ``w_front = y0 + l0`` and ``w_rear = y0 + 180 - l0``,
predict the lateral angle ``asin(sin(w - y_i))`` of each later estimate; the residuals, weighed
by the estimates' variances, give a log-likelihood ratio of front against rear. Only the
lateral angle is used, so the test is the same for frontal and full-circle models.
"""

from dataclasses import dataclass, field
import math

from binaural_ssl.angles import wrap_rad

FLOOR_STD_RAD = math.radians(5.0)
"""Error of an estimate beyond its reported variance (model mismatch, e.g. rear HRTFs)."""


def lateral_rad(azimuth_rad: float) -> float:
    """Return the lateral angle (rad, in [-pi/2, pi/2]) that a binaural head hears."""
    return math.asin(max(-1.0, min(1.0, math.sin(azimuth_rad))))


@dataclass(frozen=True)
class Observation:
    """One SSL estimate with the neck yaw of its window (rad, rad^2)."""

    yaw_rad: float
    azimuth_rad: float
    variance_rad2: float = 0.0

    def candidates(self) -> tuple[float, float]:
        """Return the two world azimuths the estimate can mean: in front, and its mirror."""
        lateral = lateral_rad(self.azimuth_rad)
        return (float(wrap_rad(self.yaw_rad + lateral)),
                float(wrap_rad(self.yaw_rad + math.pi - lateral)))

    def nearest(self, world_rad: float) -> float:
        """Return the candidate world azimuth nearest ``world_rad``."""
        return min(self.candidates(), key=lambda c: abs(float(wrap_rad(c - world_rad))))


@dataclass
class Exploration:
    """
    The estimates of one exploratory turn: the first (before it) and those after it.

    ``turn_rad`` is the exploratory turn commanded after the first estimate. ``score()`` is
    the log-likelihood ratio of "the talker was in front of the head at the
    first estimate" against "behind it" (positive: front).
    """

    first: Observation
    started_s: float
    turn_rad: float
    later: list[Observation] = field(default_factory=list)

    def hypotheses(self) -> tuple[float, float]:
        """Return the world azimuths (rad) of the two hypotheses, front then rear."""
        return self.first.candidates()

    def residuals(self, obs: Observation) -> tuple[float, float]:
        """Return the lateral angle of an estimate minus each hypothesis's prediction (rad)."""
        lateral = lateral_rad(obs.azimuth_rad)
        return tuple(lateral - lateral_rad(w - obs.yaw_rad) for w in self.hypotheses())

    def score(self) -> float:
        """Return the log-likelihood ratio front : rear of the later estimates."""
        total = 0.0
        for obs in self.later:
            variance = self.first.variance_rad2 + obs.variance_rad2 + 2.0 * FLOOR_STD_RAD ** 2
            front, rear = self.residuals(obs)
            total += (rear ** 2 - front ** 2) / (2.0 * variance)
        return total

    def world_rad(self, hemifield: str) -> float:
        """Return the talker's world azimuth under ``hemifield``, read from the latest estimate."""
        w_front, w_rear = self.hypotheses()
        latest = self.later[-1] if self.later else self.first
        return latest.nearest(w_front if hemifield == 'front' else w_rear)
