"""
A tiny rendered scene for bag tests (no simulator): noise, two utterances, a turning head.

``TinyScene(rng)`` has the attributes ``binaural_ssl.lab.bag_record.record_scene`` reads; the
bag tests of the lab record it, the launcher's and the replay tests play what they record.
"""

from dataclasses import dataclass

import numpy as np

RATE_HZ = 16000
T0_NS = 1_700_000_000_000_000_000


@dataclass
class Segment:
    """One utterance of the tiny test scene (the fields of binaural_ssl.lab.sim.scene.Segment)."""

    start_s: float
    end_s: float
    world_azimuth_deg: float
    text: str
    voice: str = 'test'


class TinyScene:
    """A rendered scene of 2.5 s: noise bursts, two utterances, a head turning at 20 deg/s."""

    def __init__(self, rng, *, seconds=2.5):
        self.sample_rate_hz = RATE_HZ
        self.audio = (0.1 * rng.standard_normal((int(seconds * RATE_HZ), 2))).astype(np.float32)
        self.segments = [s for s in (Segment(0.25, 1.0, 30.0, 'turn to me'),
                                     Segment(1.5, 2.2, -200.0, 'look at the door'))
                         if s.start_s < seconds]

    def head_yaw_deg(self, t_s):
        """Return the head yaw (deg) at ``t_s``."""
        return 20.0 * t_s - 10.0
