"""
A ROS_DOMAIN_ID that no other run on this machine holds: one lock file per id.

Runs that start their own nodes on a private domain (the tests, the demo, the experiments and
benchmarks) reserve it here, so that two of them at once never share one: a shared domain
mixes their topics (one head controller reading the other's neck).
"""

import fcntl
import os
from pathlib import Path
import tempfile

_HELD: dict[tuple[int, int], int] = {}
"""(low, high) -> the id this process holds in that range (its lock lives with the process)."""


def reserve_domain_id(low: int, high: int) -> int:
    """
    Return a ROS_DOMAIN_ID in ``low..high`` held by this process until it exits.

    The first candidate comes from the pid; ids whose lock file another live process holds are
    skipped. The same range asked again returns the same id.
    """
    if (low, high) in _HELD:
        return _HELD[(low, high)]
    span = high - low + 1
    first = os.getpid() % span
    for k in range(span):
        candidate = low + (first + k) % span
        fd = os.open(Path(tempfile.gettempdir()) / f'binaural_ssl_ros_domain_{candidate}.lock',
                     os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        _HELD[(low, high)] = candidate
        return candidate
    raise RuntimeError(f'all ROS domain ids {low}..{high} are held by other runs on this machine')
