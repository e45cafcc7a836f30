"""
Activity gate: a per-band noise-floor tracker deciding whether a window holds a sound.

The band power of both ears is summed over consecutive frames (aligned to absolute sample
positions, so streaming and batch agree). The noise floor of each band is a low percentile of
the frame powers over the last ``floor_s`` seconds (minimum statistics). A window is active
when its band power exceeds the floor by ``activity_db`` on average over the quarter of the
bands that rise most (speech concentrates in a few bands; steady noise rises in none) and its
loudest band is above ``silence_db`` (re full scale). Silence and steady noise, such as the
fan of a robot head, therefore give no estimate; speech, with its syllabic modulation and
pauses, rises above the floor.
"""

from collections import deque

import numpy as np
import numpy.typing as npt


class ActivityGate:
    """Streaming band-energy noise-floor tracker."""

    def __init__(self, n_channels: int, *, sample_rate_hz: float, activity_db: float,
                 floor_s: float, frame_s: float = 0.1, percentile: float = 10.0,
                 band_fraction: float = 0.25,
                 silence_db: float = -90.0) -> None:
        """Set up an empty history."""
        self.n_channels = n_channels
        self.frame_len = max(1, int(round(frame_s * sample_rate_hz)))
        self.floor_len = int(round(floor_s * sample_rate_hz))
        self.activity_db = activity_db
        self.percentile = percentile
        self.n_top = max(1, int(round(band_fraction * n_channels)))
        self.silence_db = silence_db
        self.reset()

    def reset(self) -> None:
        """Forget the history."""
        self._frames: deque[tuple[int, npt.NDArray[np.float64]]] = deque()
        self._partial = np.zeros(self.n_channels)
        self._partial_n = 0
        self._samples = 0
        self.floor: npt.NDArray[np.float64] | None = None

    def push(self, bands: npt.NDArray[np.floating]) -> npt.NDArray[np.float64]:
        """Add band signals of shape (2, I, n); return their power (I, n), ears averaged."""
        power = (np.square(bands[0], dtype=np.float64)
                 + np.square(bands[1], dtype=np.float64)) * 0.5              # (I, n)
        n = power.shape[1]
        pos = 0
        need = self.frame_len - self._partial_n
        if n >= need:
            self._partial += power[:, :need].sum(axis=1)
            pos = need
            self._samples += need
            self._frames.append((self._samples, self._partial / self.frame_len))
            n_full = (n - pos) // self.frame_len
            if n_full:
                block = power[:, pos:pos + n_full * self.frame_len]
                sums = block.reshape(self.n_channels, n_full, self.frame_len).sum(axis=2)
                for f in range(n_full):
                    self._samples += self.frame_len
                    self._frames.append((self._samples, sums[:, f] / self.frame_len))
                pos += n_full * self.frame_len
            self._partial = np.zeros(self.n_channels)
            self._partial_n = 0
        self._partial += power[:, pos:].sum(axis=1)
        self._partial_n += n - pos
        self._samples += n - pos
        return power

    def decide(self, window_power: npt.NDArray[np.float64], *, end_sample: int
               ) -> tuple[bool, float]:
        """
        Decide whether a window holds sound.

        Parameters
        ----------
        window_power : np.ndarray, shape (I,)
            Mean band power of the window (both ears averaged).
        end_sample : int
            Absolute index of the window's end (frames up to here form the floor).

        Returns
        -------
        (active, excess_db)
            The decision and the mean excess of the window over the floor in the bands that
            rise most, dB.

        """
        while self._frames and self._frames[0][0] <= end_sample - self.floor_len:
            self._frames.popleft()
        history = [p for end, p in self._frames if end <= end_sample]
        tiny = 1e-20
        if history:
            floor = np.percentile(np.stack(history), self.percentile, axis=0)
        else:
            floor = window_power
        self.floor = floor
        excess = 10.0 * np.log10((window_power + tiny) / (floor + tiny))
        excess_db = float(np.mean(np.sort(excess)[-self.n_top:]))
        loud = 10.0 * np.log10(float(np.max(window_power)) + tiny)
        return bool(excess_db >= self.activity_db and loud >= self.silence_db), excess_db

    def channel_excess_db(self, window_power: npt.NDArray[np.float64]
                          ) -> npt.NDArray[np.float64]:
        """
        Return each band's excess over the noise floor of the last ``decide``, dB, shape (I,).

        Before any ``decide`` the floor is unknown and every excess is 0 dB.
        """
        if self.floor is None:
            return np.zeros(self.n_channels)
        tiny = 1e-20
        return 10.0 * np.log10((window_power + tiny) / (self.floor + tiny))
