"""
A simulated neck yaw joint: ``/head_controller/joint_trajectory`` in, ``/joint_states`` out.

Wraps :class:`binaural_ssl.control.NeckSimulator`: trajectories move the joint with velocity
and acceleration limits inside the joint limits, after an optional latency; ``/joint_states``
(with encoder noise, seeded) goes out at ``rate_hz`` stamped with the node clock (sim time
under a bag player). On wall time the ticks run on a thread of their own, paced by the
monotonic clock, because an executor wake-up per tick costs more CPU than the tick itself;
under ``use_sim_time`` a ROS timer on the node clock ticks instead. Of a multi-point
trajectory only the last point is followed (reached at its ``time_from_start``);
``header.stamp`` is ignored (start on receipt). Setting ``publish_joint_states`` to false at
run time silences the joint states (fault tests of the controller's stale watchdog) while the
joint keeps moving.
"""

import math
import threading
import time

from binaural_ssl.control import NeckSimulator
from binaural_ssl.errors import ParameterError
from binaural_ssl.nodes.joint_state_cdr import JointStateSerializer
from binaural_ssl.nodes.node_main import spin_node
from binaural_ssl.nodes.parameters import descriptor
from binaural_ssl.nodes.startup import log_when_matched, StartupTimer
from binaural_ssl.nodes.topics import (COMMAND_QOS, JOINT_STATE_OUT_QOS, JOINT_STATES,
                                       JOINT_TRAJECTORY)
from binaural_ssl.ranges import Range
from rclpy.exceptions import InvalidHandle
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.node import Node
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory


NODE_NAME = 'mock_neck_node'
MAX_STEP_S = 0.5   # a longer gap between timer ticks (paused sim time) is not integrated
LOG_THROTTLE_S = 5.0


# The simulated joint's parameters: bounds (``binaural_ssl.ranges``) and defaults.
RANGES = {
    'rate_hz': Range(1.0, 1000.0, 'Hz', '/joint_states rate'),
    'initial_yaw_deg': Range(-180.0, 180.0, 'deg', 'yaw at start-up'),
    'yaw_min_deg': Range(-180.0, 180.0, 'deg', 'lower joint limit'),
    'yaw_max_deg': Range(-180.0, 180.0, 'deg', 'upper joint limit'),
    'max_velocity_deg_s': Range(1.0, 1000.0, 'deg/s', 'velocity limit'),
    'max_acceleration_deg_s2': Range(1.0, 10000.0, 'deg/s^2', 'acceleration limit'),
    'latency_s': Range(0.0, 5.0, 's', 'delay between a trajectory and the start of the motion'),
    'encoder_noise_deg': Range(0.0, 10.0, 'deg', 'standard deviation of the reported yaw noise'),
    'seed': Range(0, 2 ** 31 - 1, '', 'seed of the encoder noise'),
}
DEFAULTS = {'rate_hz': 100.0, 'initial_yaw_deg': 0.0, 'yaw_min_deg': -90.0, 'yaw_max_deg': 90.0,
            'max_velocity_deg_s': 90.0, 'max_acceleration_deg_s2': 360.0, 'latency_s': 0.0,
            'encoder_noise_deg': 0.0, 'seed': 0}


class MockNeckNode(Node):
    """Simulate the neck yaw joint of a robot head."""

    def __init__(self, **kwargs):
        self._startup = StartupTimer()
        super().__init__(NODE_NAME, **kwargs)
        self.declare_parameters('', [
            ('joint_name', 'neck_yaw', descriptor(
                description='name of the simulated joint', read_only=True)),
            *[(name, default, descriptor(RANGES[name], read_only=True))
              for name, default in DEFAULTS.items()],
            ('publish_joint_states', True, descriptor(
                description='false silences /joint_states (fault tests); the joint still '
                            'moves')),
        ])
        value = self.get_parameter
        self.joint_name = value('joint_name').value
        if not self.joint_name:
            raise ParameterError('joint_name must not be empty')
        low, high = value('yaw_min_deg').value, value('yaw_max_deg').value
        if low >= high:
            raise ParameterError(
                f'yaw_min_deg must be below yaw_max_deg ({high} deg), got {low}')
        RANGES['initial_yaw_deg'].check('initial_yaw_deg', value('initial_yaw_deg').value,
                                        low=low, high=high)
        self.neck = NeckSimulator(
            max_velocity_rad_s=math.radians(value('max_velocity_deg_s').value),
            max_acceleration_rad_s2=math.radians(value('max_acceleration_deg_s2').value),
            yaw_min_rad=math.radians(value('yaw_min_deg').value),
            yaw_max_rad=math.radians(value('yaw_max_deg').value),
            initial_yaw_rad=math.radians(value('initial_yaw_deg').value),
            latency_s=value('latency_s').value,
            encoder_noise_rad=math.radians(value('encoder_noise_deg').value),
            seed=value('seed').value)
        self.counts = {'trajectories': 0, 'dropped_trajectories': 0, 'joint_states': 0}
        self._last_tick_s: float | None = None
        # The tick runs 100 times a second: it reads a cached flag rather than the parameter.
        self._publishing = value('publish_joint_states').value
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self._serialize = JointStateSerializer((self.joint_name,))

        self._joint_pub = self.create_publisher(JointState, JOINT_STATES, JOINT_STATE_OUT_QOS)
        self._trajectory_sub = self.create_subscription(
            JointTrajectory, JOINT_TRAJECTORY, self._on_trajectory,
            COMMAND_QOS)
        self._lock = threading.Lock()     # the neck is commanded and stepped on two threads
        self._stop = threading.Event()
        period_s = 1.0 / value('rate_hz').value
        self._ticker = None
        if self.get_parameter('use_sim_time').value:
            self._timer = self.create_timer(
                period_s, lambda: self._on_tick(self.get_clock().now().nanoseconds))
        else:
            self._ticker = threading.Thread(target=self._tick_loop, args=(period_s,),
                                            name='joint_states')
        self.get_logger().info(
            f'{self.joint_name} at {value("initial_yaw_deg").value:+.1f} deg, limits '
            f'[{value("yaw_min_deg").value}, {value("yaw_max_deg").value}] deg, '
            f'{value("max_velocity_deg_s").value} deg/s, {value("rate_hz").value} Hz')
        self._startup.mark('setup')
        log_when_matched(self, self._startup,
                         lambda: self._trajectory_sub.get_publisher_count() > 0)
        if self._ticker is not None:
            self._ticker.start()

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        try:
            index = list(msg.joint_names).index(self.joint_name)
            point = msg.points[-1]
            target_rad = float(point.positions[index])
            duration_s = point.time_from_start.sec + point.time_from_start.nanosec * 1e-9
            with self._lock:
                target_rad = self.neck.command(target_rad, duration_s)
        except (ValueError, IndexError, ParameterError) as exc:
            self.counts['dropped_trajectories'] += 1
            self.get_logger().warning(
                f'trajectory dropped (needs joint {self.joint_name!r} and a finite point): '
                f'{exc or type(exc).__name__}', throttle_duration_sec=LOG_THROTTLE_S)
            return
        self.counts['trajectories'] += 1
        self.get_logger().info(
            f'moving to {math.degrees(target_rad):+.1f} deg in {duration_s:.2f} s')

    def _on_parameters_set(self, parameters) -> None:
        for parameter in parameters:
            if parameter.name == 'publish_joint_states':
                self._publishing = bool(parameter.value)

    def _tick_loop(self, period_s: float) -> None:
        # time.sleep, not Event.wait: a timed wait on an Event costs a third more per tick.
        next_s = time.monotonic()
        while True:
            time.sleep(max(0.0, next_s - time.monotonic()))
            if self._stop.is_set():
                return
            try:
                self._on_tick(time.time_ns())       # the node clock is the system clock here
            except (InvalidHandle, rclpy_implementation.RCLError):
                return          # the context was shut down under the node
            next_s += period_s
            if time.monotonic() - next_s > MAX_STEP_S:
                next_s = time.monotonic()     # after a stall, go on from now (no burst)

    def _on_tick(self, now_ns: int) -> None:
        now_s = now_ns * 1e-9
        dt_s = 0.0 if self._last_tick_s is None else now_s - self._last_tick_s
        self._last_tick_s = now_s
        publishing = self._publishing
        with self._lock:
            self.neck.step(min(max(dt_s, 0.0), MAX_STEP_S))
            if publishing:      # the seeded encoder noise is drawn only for what is published
                yaw_rad, velocity_rad_s = self.neck.measured_yaw_rad(), self.neck.velocity_rad_s
        if not publishing:
            return
        self._joint_pub.publish(self._serialize(now_ns, (yaw_rad,), (velocity_rad_s,)))
        self.counts['joint_states'] += 1

    def destroy_node(self) -> None:
        """Stop the tick thread, then destroy the node."""
        self._stop.set()
        if self._ticker is not None and self._ticker.is_alive():
            self._ticker.join()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Run the mock neck (``mock_neck_node --ros-args --params-file ...``)."""
    return spin_node(MockNeckNode, name=NODE_NAME, args=args)


if __name__ == '__main__':
    raise SystemExit(main())
