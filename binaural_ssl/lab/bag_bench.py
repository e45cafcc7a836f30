"""
Benchmark of the bag tools: prints figures, asserts nothing.

``python -m binaural_ssl.lab.bag_bench``.

1. Record: time and size of a synthetic scene (noise, two utterances, turning head) per storage.
2. Publishing cost per ``/audio/stereo`` message: raw CDR bytes vs. deserialize + rclpy message.
3. Replay timing across processes: a player process at each rate, an in-process subscriber;
   arrival time minus schedule, ``(t_arrival - t_first) - (t_bag - t_bag_first) / rate``.

Runs on its own ROS domain (from the pid, 102-..., LOCALHOST discovery). This is a script,
not core code, so it may import rclpy.
"""

import argparse
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

from binaural_ssl.bag.read import bag_info, read_raw
from binaural_ssl.lab.bag_record import record_scene
import numpy as np


class _Segment:
    """A still talker (the fields ``record_scene`` reads)."""

    def __init__(self, start_s, end_s, azimuth_deg, text):
        self.start_s, self.end_s = start_s, end_s
        self.world_azimuth_deg, self.text = azimuth_deg, text


class SyntheticScene:
    """``seconds`` of noise at 16 kHz with two utterances and a head turning at 10 deg/s."""

    def __init__(self, seconds: float, seed: int = 0):
        rng = np.random.default_rng(seed)
        self.sample_rate_hz = 16000
        self.audio = (0.1 * rng.standard_normal((int(seconds * 16000), 2))).astype(np.float32)
        self.segments = [_Segment(0.2 * seconds, 0.4 * seconds, 30.0, 'one'),
                         _Segment(0.6 * seconds, 0.8 * seconds, -45.0, 'two')]

    def head_yaw_deg(self, t_s):
        """Return the yaw (deg) at ``t_s``."""
        return 10.0 * t_s


def bench_record(tmp: Path, seconds: float) -> Path:
    """Record the synthetic scene in both storages; print time and size; return the mcap."""
    scene = SyntheticScene(seconds)
    out = None
    for storage in ('mcap', 'sqlite3'):
        t0 = time.perf_counter()
        path = record_scene(scene, tmp / f'bench_{storage}', storage=storage)
        dt = time.perf_counter() - t0
        info = bag_info(path)
        raw_kib = scene.audio.shape[0] * 4 / 1024
        print(f'record {storage:7s}: {seconds:g} s scene, {info["message_count"]} messages in '
              f'{dt:.2f} s; bag {info["size_bytes"] / 1024:.0f} KiB '
              f'(raw int16 audio alone {raw_kib:.0f} KiB)')
        out = out or path
    return out


def bench_publish_cost(bag: Path, repeats: int) -> None:
    """Print the CPU cost per audio message of raw publishing and of converting first."""
    import rclpy
    from rclpy.context import Context
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Int16MultiArray

    from binaural_ssl.bag.topics import jazzy_typestore
    from binaural_ssl.nodes.bag_player import to_rclpy
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node('bench_publish', context=context)
    try:
        got = []
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
        pub = node.create_publisher(Int16MultiArray, '/bench/audio', qos)
        node.create_subscription(Int16MultiArray, '/bench/audio', got.append, qos, raw=True)
        datas = [d for _, _, _, d in read_raw(bag, topics=['/audio/stereo'])]
        typestore = jazzy_typestore()
        for mode in ('raw', 'convert'):
            t0 = time.process_time()
            for _ in range(repeats):
                for data in datas:
                    if mode == 'raw':
                        pub.publish(data)
                    else:
                        msg = typestore.deserialize_cdr(data, 'std_msgs/msg/Int16MultiArray')
                        pub.publish(to_rclpy(msg, Int16MultiArray))
            n = repeats * len(datas)
            us = (time.process_time() - t0) / n * 1e6
            print(f'publish {mode:7s}: {us:.1f} us CPU per 1024-frame /audio/stereo message '
                  f'(n={n})')
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def bench_replay(bag: Path, rate: float, domain: int) -> None:
    """Replay ``bag`` from a player process at ``rate``; print arrival-minus-schedule stats."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Int16MultiArray
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node('bench_replay', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    arrivals = []
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    sub = node.create_subscription(Int16MultiArray, '/audio/stereo',
                                   lambda m: arrivals.append(time.monotonic()), qos, raw=True)
    stamps = [s for _, _, s, _ in read_raw(bag, topics=['/audio/stereo'])]
    from binaural_ssl.launch import cli_command
    cmd = cli_command('bag', 'play', str(bag), '--rate', str(rate), '--wait-for-subscribers',
                      '1', '--wait-topics', '/audio/stereo')
    player = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 60 + (stamps[-1] - stamps[0]) / 1e9 / rate
        while len(arrivals) < len(stamps) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        log, _ = player.communicate(timeout=30)
    finally:
        if player.poll() is None:
            player.kill()
        node.destroy_subscription(sub)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    if len(arrivals) != len(stamps):
        print(f'replay x{rate:g}: only {len(arrivals)} of {len(stamps)} messages arrived; '
              f'player log:\n{log}')
        return
    sched = (np.asarray(stamps) - stamps[0]) / 1e9 / rate
    err_ms = ((np.asarray(arrivals) - arrivals[0]) - sched) * 1e3
    own = [line for line in log.splitlines() if 'lateness' in line]
    print(f'replay x{rate:g}: {len(arrivals)} audio messages, arrival minus schedule (ms): '
          f'p50 {np.percentile(err_ms, 50):+.2f}, p99 {np.percentile(err_ms, 99):+.2f}, '
          f'min {err_ms.min():+.2f}, max {err_ms.max():+.2f}; jitter (std) {err_ms.std():.2f}')
    if own:
        print(f'           player says: {own[-1].split("]: ", 1)[-1]}')


def main(argv=None) -> int:
    """Run the three benchmarks."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--seconds', type=float, default=10.0, help='scene length (10 s)')
    parser.add_argument('--rates', type=float, nargs='+', default=[1.0, 4.0])
    parser.add_argument('--repeats', type=int, default=20, help='publish-cost repetitions')
    args = parser.parse_args(argv)
    domain = 102 + os.getpid() % 60
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    with tempfile.TemporaryDirectory() as tmp:
        bag = bench_record(Path(tmp), args.seconds)
        bench_publish_cost(bag, args.repeats)
        for rate in args.rates:
            bench_replay(bag, rate, domain)
    return 0


if __name__ == '__main__':
    sys.exit(main())
