"""
A closed perception-action loop without ROS: simulated SSL -> HeadController -> NeckSimulator.

Runs the same logic as ``ssl_node`` + ``head_controller_node`` + ``mock_neck_node`` on one
simulated clock: overlapping SSL windows (``window_s`` long, one every ``hop_s``), each
delivered ``processing_latency_s`` after its end with the head-relative azimuth averaged over
the window (so windows recorded while turning are smeared, as real ones are), the neck yaw
sampled into a :class:`YawHistory` at ``joint_state_rate_hz`` with encoder noise. Tests and the
benchmark use it to measure SSL iterations to lock by start offset (the paper's Fig. 10a).
"""

from dataclasses import dataclass, field
import math
from typing import Callable

from binaural_ssl.angles import wrap_rad
from binaural_ssl.control.config import HeadControllerConfig
from binaural_ssl.control.controller import HeadController
from binaural_ssl.control.history import YawHistory
from binaural_ssl.control.neck import NeckSimulator
import numpy as np

SslModel = Callable[[float, np.random.Generator], tuple[float, float]]
"""``(true head-relative azimuth rad, rng) -> (estimated azimuth rad, variance rad^2)``."""


def noisy_ssl_model(head_azimuth_rad: float,
                    rng: np.random.Generator) -> tuple[float, float]:
    """
    Return a noisy estimate of a head-relative azimuth, worse toward the sides.

    Modelled on Sec. IV-B: near-perfect within 30 deg of the front, larger errors toward
    +-90 deg. Standard deviation ``1 + 6 (az/90)^2`` deg and a lateral under-estimate of up to
    10 %.
    """
    ratio = min(abs(head_azimuth_rad) / (math.pi / 2.0), 2.0)
    std_rad = math.radians(1.0 + 6.0 * ratio ** 2)
    estimate = head_azimuth_rad * (1.0 - 0.1 * ratio) + float(rng.normal(0.0, std_rad))
    return estimate, std_rad ** 2


@dataclass
class LoopTrace:
    """What happened in one closed-loop run (times in s, angles in rad)."""

    times_s: list[float] = field(default_factory=list)
    yaws_rad: list[float] = field(default_factory=list)
    estimate_times_s: list[float] = field(default_factory=list)
    states: list[str] = field(default_factory=list)
    lock_times_s: list[float] = field(default_factory=list)
    iterations_to_lock: list[int] = field(default_factory=list)
    commands: list[tuple[float, float]] = field(default_factory=list)

    def yaw_at(self, t_s: float) -> float:
        """Return the true neck yaw (rad) at the sample nearest ``t_s``."""
        i = int(np.argmin(np.abs(np.asarray(self.times_s) - t_s)))
        return self.yaws_rad[i]


def run_closed_loop(controller: HeadController, neck: NeckSimulator, *,
                    talker_world_rad: Callable[[float], float | None], duration_s: float,
                    rng: np.random.Generator, ssl_model: SslModel = noisy_ssl_model,
                    window_s: float = 0.5, hop_s: float = 0.25,
                    processing_latency_s: float = 0.05,
                    joint_state_rate_hz: float = 100.0) -> LoopTrace:
    """
    Run the loop for ``duration_s`` seconds of simulated time; return its trace.

    Parameters
    ----------
    controller, neck
        The controller under test and the simulated joint (both keep their state).
    talker_world_rad
        World azimuth of the talker at a time, or None while nobody speaks.
    duration_s
        Simulated time.
    rng
        Randomness of the SSL model.
    ssl_model
        Estimate generator (default :func:`noisy_ssl_model`).
    window_s, hop_s, processing_latency_s
        SSL window, hop, and delay between a window's end and its estimate's delivery.
    joint_state_rate_hz
        Rate of the ``/joint_states`` samples fed to the yaw history.

    """
    dt = 1.0 / joint_state_rate_hz
    history = YawHistory(max_age_s=max(5.0, 4 * window_s))
    trace = LoopTrace()
    next_window_end = window_s
    pending: list[tuple[float, float]] = []  # (delivery time, window end)
    locks_before = controller.locks
    steps = int(round(duration_s / dt))
    for k in range(steps + 1):
        t = k * dt
        yaw = neck.yaw_rad
        trace.times_s.append(t)
        trace.yaws_rad.append(yaw)
        history.add(t, neck.measured_yaw_rad())
        controller.update_watchdog(joint_state_age_s=0.0, ssl_age_s=0.0)
        while next_window_end <= t + 1e-9:
            pending.append((next_window_end + processing_latency_s, next_window_end))
            next_window_end += hop_s
        while pending and pending[0][0] <= t + 1e-9:
            _, end_s = pending.pop(0)
            _deliver(controller, neck, history, trace, end_s, t, window_s, talker_world_rad,
                     ssl_model, rng)
        if controller.locks > locks_before:
            trace.lock_times_s.append(t)
            trace.iterations_to_lock.append(controller.iterations_to_lock)
            locks_before = controller.locks
        trace.states.append(controller.state)
        neck.step(dt)
    return trace


def _deliver(controller, neck, history, trace, end_s, now_s, window_s, talker_world_rad,
             ssl_model, rng) -> None:
    """Make the estimate of the window ending at ``end_s`` and feed it to the controller."""
    times = np.asarray(trace.times_s)
    inside = (times > end_s - window_s - 1e-9) & (times <= end_s + 1e-9)
    relatives = []
    for t, yaw in zip(times[inside], np.asarray(trace.yaws_rad)[inside]):
        world = talker_world_rad(float(t))
        if world is not None:
            relatives.append(wrap_rad(world - yaw))
    if len(relatives) < inside.sum() / 2 or not relatives:
        return  # mostly silent window: the SSL node publishes nothing
    true_rel = float(np.angle(np.mean(np.exp(1j * np.asarray(relatives)))))
    estimate, variance = ssl_model(true_rel, rng)
    yaw_at_window = history.at(end_s)
    sweep = history.sweep(end_s - window_s, end_s)
    if yaw_at_window is None or sweep is None:
        return
    trace.estimate_times_s.append(now_s)
    target = controller.on_estimate(estimate, yaw_at_window_rad=yaw_at_window, stamp_s=end_s,
                                    yaw_sweep_rad=sweep, variance_rad2=variance, now_s=now_s)
    if target is not None:
        neck.command(target, controller.move_duration_s(target, history.latest()[1]))
        trace.commands.append((now_s, target))


def lock_statistics(offsets_deg=(0, 15, 30, 45, 60, 75, 90), *, trials: int = 20,
                    mode: str = 'track', seed: int = 0, ssl_model: SslModel = noisy_ssl_model,
                    duration_s: float = 12.0,
                    explore_step_deg: float = HeadControllerConfig.explore_step_deg
                    ) -> dict[float, list[int | None]]:
    """
    Return the SSL iterations to lock per start offset (the paper's Fig. 10a protocol).

    For each offset and trial the talker sits at world 0 and the head starts at ``-offset``
    (alternating the side per trial); None marks a trial that never locked.
    ``explore_step_deg`` 0: the talker is known to be in front, as in the paper.
    """
    rng = np.random.default_rng(seed)
    results: dict[float, list[int | None]] = {}
    for offset in offsets_deg:
        runs = []
        for trial in range(trials):
            start_deg = -offset if trial % 2 == 0 else offset
            controller = HeadController(HeadControllerConfig(
                mode=mode, explore_step_deg=explore_step_deg))
            neck = NeckSimulator(max_velocity_rad_s=math.radians(90.0),
                                 max_acceleration_rad_s2=math.radians(360.0),
                                 yaw_min_rad=-math.pi / 2, yaw_max_rad=math.pi / 2,
                                 initial_yaw_rad=math.radians(start_deg), latency_s=0.02,
                                 encoder_noise_rad=math.radians(0.1), seed=trial)
            trace = run_closed_loop(controller, neck, talker_world_rad=lambda t: 0.0,
                                    duration_s=duration_s, rng=rng, ssl_model=ssl_model)
            runs.append(trace.iterations_to_lock[0] if trace.iterations_to_lock else None)
        results[float(offset)] = runs
    return results


def main() -> None:
    """Print iterations to lock by start offset with the simulated SSL model."""
    stats = lock_statistics()
    print('start offset (deg) | iterations to lock: mean  max  never locked')
    for offset, runs in stats.items():
        locked = [r for r in runs if r is not None]
        mean = f'{np.mean(locked):.2f}' if locked else '-'
        print(f'{offset:18.0f} | {mean:>24} {max(locked, default=0):4d} '
              f'{runs.count(None):13d}')


if __name__ == '__main__':
    main()
