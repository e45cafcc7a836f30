"""
A simulated neck yaw joint: velocity, acceleration and joint limits, latency, encoder noise.

Used by ``mock_neck_node`` and by the controller's tests in place of a real head's
JointTrajectoryController.
"""

from collections import deque
import math

from binaural_ssl.errors import ParameterError
import numpy as np

SUBSTEP_S = 1e-3
"""Integration step (s); ``step`` splits longer steps into these."""


def _positive(name: str, value: float) -> float:
    if not (math.isfinite(value) and value > 0.0):
        raise ParameterError(f'{name} must be a finite number above 0, got {value}')
    return float(value)


class NeckSimulator:
    """
    A neck yaw joint that follows trajectory commands within its limits.

    Each command ``(target_rad, duration_s)`` takes effect ``latency_s`` after it is given;
    the joint then moves toward the (clamped) target at ``|distance| / duration`` (at most
    ``max_velocity_rad_s``), accelerating and braking at up to ``max_acceleration_rad_s2``.

    Parameters
    ----------
    max_velocity_rad_s, max_acceleration_rad_s2
        Kinematic limits.
    yaw_min_rad, yaw_max_rad
        Joint limits; targets are clamped into them.
    initial_yaw_rad
        Yaw at time 0.
    latency_s
        Delay between ``command`` and the start of the motion.
    encoder_noise_rad
        Standard deviation of the noise of :meth:`measured_yaw_rad`.
    seed
        Seed of the encoder noise.

    """

    def __init__(self, *, max_velocity_rad_s: float, max_acceleration_rad_s2: float,
                 yaw_min_rad: float, yaw_max_rad: float, initial_yaw_rad: float = 0.0,
                 latency_s: float = 0.0, encoder_noise_rad: float = 0.0,
                 seed: int | None = 0) -> None:
        self.max_velocity_rad_s = _positive('max_velocity_rad_s', max_velocity_rad_s)
        self.max_acceleration_rad_s2 = _positive(
            'max_acceleration_rad_s2', max_acceleration_rad_s2)
        if not (math.isfinite(yaw_min_rad) and math.isfinite(yaw_max_rad)
                and yaw_min_rad < yaw_max_rad):
            raise ParameterError(
                f'yaw_min_rad must be below yaw_max_rad, got {yaw_min_rad} and {yaw_max_rad}')
        if not yaw_min_rad <= initial_yaw_rad <= yaw_max_rad:
            raise ParameterError(
                f'initial_yaw_rad must be between {yaw_min_rad} and {yaw_max_rad} rad, '
                f'got {initial_yaw_rad}')
        if not (math.isfinite(latency_s) and latency_s >= 0.0):
            raise ParameterError(f'latency_s must be at least 0 s, got {latency_s}')
        if not (math.isfinite(encoder_noise_rad) and encoder_noise_rad >= 0.0):
            raise ParameterError(f'encoder_noise_rad must be at least 0, got {encoder_noise_rad}')
        self.yaw_min_rad = float(yaw_min_rad)
        self.yaw_max_rad = float(yaw_max_rad)
        self.latency_s = float(latency_s)
        self.encoder_noise_rad = float(encoder_noise_rad)
        self.time_s = 0.0
        self.yaw_rad = float(initial_yaw_rad)
        self.velocity_rad_s = 0.0
        self.target_rad = float(initial_yaw_rad)
        self._speed_rad_s = self.max_velocity_rad_s
        self._pending: deque = deque()
        self._rng = np.random.default_rng(seed)

    @property
    def moving(self) -> bool:
        """Return True while a motion is under way or a command is pending."""
        return bool(self._pending) or self.velocity_rad_s != 0.0 or \
            self.yaw_rad != self.target_rad

    def command(self, target_rad: float, duration_s: float) -> float:
        """
        Move to ``target_rad`` in ``duration_s`` (after the latency); return the clamped target.

        A duration of 0 means as fast as the limits allow. Raise ParameterError for
        non-finite values or a negative duration.
        """
        if not (math.isfinite(target_rad) and math.isfinite(duration_s) and duration_s >= 0.0):
            raise ParameterError(
                f'trajectory point must have a finite position and a duration >= 0 s, '
                f'got {target_rad} rad in {duration_s} s')
        target = min(max(float(target_rad), self.yaw_min_rad), self.yaw_max_rad)
        self._pending.append((self.time_s + self.latency_s, target, float(duration_s)))
        return target

    def step(self, dt_s: float) -> float:
        """Advance the simulation by ``dt_s`` seconds; return the true yaw (rad)."""
        if not (math.isfinite(dt_s) and dt_s >= 0.0):
            raise ParameterError(f'dt_s must be at least 0 s, got {dt_s}')
        end_s = self.time_s + dt_s
        while self.time_s < end_s - 1e-12:
            h = min(SUBSTEP_S, end_s - self.time_s)
            self._start_due_commands()
            self._integrate(h)
            self.time_s += h
        self._start_due_commands()
        return self.yaw_rad

    def measured_yaw_rad(self) -> float:
        """Return the yaw as an encoder reads it (true yaw plus seeded Gaussian noise)."""
        if self.encoder_noise_rad == 0.0:
            return self.yaw_rad
        return self.yaw_rad + float(self._rng.normal(0.0, self.encoder_noise_rad))

    def _start_due_commands(self) -> None:
        while self._pending and self._pending[0][0] <= self.time_s + 1e-12:
            _, target, duration_s = self._pending.popleft()
            distance = abs(target - self.yaw_rad)
            self.target_rad = target
            self._speed_rad_s = self.max_velocity_rad_s if duration_s == 0.0 else \
                min(self.max_velocity_rad_s, max(distance / duration_s, 1e-6))

    def _integrate(self, h: float) -> None:
        error = self.target_rad - self.yaw_rad
        if error == 0.0 and self.velocity_rad_s == 0.0:
            return
        accel = self.max_acceleration_rad_s2
        # Fastest speed from which the joint, after moving for this step, can still brake
        # before the target: v h + v^2 / (2 a) = |error|.
        braking = accel * (-h + math.sqrt(h * h + 2.0 * abs(error) / accel))
        desired = math.copysign(min(self._speed_rad_s, braking), error)
        dv = min(max(desired - self.velocity_rad_s, -accel * h), accel * h)
        self.velocity_rad_s += dv
        move = self.velocity_rad_s * h
        if error != 0.0 and (move / error >= 1.0 or abs(error) < 1e-9):
            self.yaw_rad = self.target_rad
            self.velocity_rad_s = 0.0
        else:
            self.yaw_rad += move
        if not self.yaw_min_rad <= self.yaw_rad <= self.yaw_max_rad:
            self.yaw_rad = min(max(self.yaw_rad, self.yaw_min_rad), self.yaw_max_rad)
            self.velocity_rad_s = 0.0
