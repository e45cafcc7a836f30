"""
Where to hold the head so that one ear hears the talker best (pure, no rclpy).

The paper presents an ear at a fixed offset off the nose (Sec. IV-A, ~45-60 deg: the pinna's
gain). The ``snr`` listening policy instead chooses the yaw that maximizes the *predicted
better-ear SNR*: for an ear ``e`` at neck yaw ``psi``, with the talker at world azimuth
``theta_t`` and a directional noise source at ``theta_n``,

    SNR_e(psi) = G_e(theta_t - psi) - G_e(theta_n - psi)          (dB, up to a constant)

where ``G_e(alpha)`` is the ear's speech-band gain for a source at head-relative azimuth
``alpha`` (band-importance weighted, ``EarGain``). A noise with no direction (a diffuse field,
the head's own fan, which turns with the head) adds the same to every yaw, so the talker's
term alone decides: the ear's best angle. The better ear is the one with the higher SNR.

Where the noise source is comes from the user (``noise_azimuth_deg``) or from the SSL in the
speech pauses (``NoiseField``: the world azimuths of ``/ssl/noise_azimuth``; a source is
directional when they agree, their mean resultant length at least ``MIN_CONCENTRATION``).

``EarGain`` is a table over azimuth for the left ear (the right ear is its mirror image), made
from a measured head by the lab (``binaural-ssl benchmark ear-snr --write-gain``) and shipped in
``binaural_ssl/data/ear_gain``.
"""

from collections import deque
from dataclasses import dataclass
import json
import math
from pathlib import Path

from binaural_ssl.angles import wrap_deg, wrap_rad
from binaural_ssl.control.front_back import lateral_rad
from binaural_ssl.errors import ModelError
import numpy as np
import numpy.typing as npt

GAIN_DIR = Path(__file__).resolve().parents[1] / 'data' / 'ear_gain'
DEFAULT_HEAD = 'kemar'
SEARCH_STEP_DEG = 1.0
"""Resolution of the yaw search."""
NOISE_MEMORY_S = 60.0
MIN_NOISE_ESTIMATES = 4
MIN_CONCENTRATION = 0.9
"""``NoiseField``: estimates of the last NOISE_MEMORY_S count (a source that stands still, an air
conditioner or a TV, is measured in the few pauses of a conversation); at least
MIN_NOISE_ESTIMATES whose mean resultant length (1 = all alike, 0 = spread evenly) reaches
MIN_CONCENTRATION make a directional source. A steady source 15 deg wide has about 0.99; the fan
inside the head, heard alike at both ears, spreads its estimates and stays below (uniform
frontal estimates: 0.56-0.67 with the front/back candidates of ``NoiseField``)."""


@dataclass(frozen=True)
class EarGain:
    """
    The left ear's speech-band gain (dB) against a source's head-relative azimuth.

    ``azimuths_deg``: ascending, covering [-180, 180]; ``left_db``: the gain there. The right
    ear hears a source at ``alpha`` as the left ear hears one at ``-alpha``.
    """

    azimuths_deg: npt.NDArray[np.float64]
    left_db: npt.NDArray[np.float64]
    head: str = ''

    def __post_init__(self) -> None:
        """Check the table's shape, order and span (ModelError: a broken data file)."""
        az, gain = np.asarray(self.azimuths_deg, float), np.asarray(self.left_db, float)
        if az.ndim != 1 or az.shape != gain.shape or az.size < 3:
            raise ModelError(f'ear gain table needs matching 1-D azimuths and gains, got '
                             f'{az.shape} and {gain.shape}')
        if not (np.all(np.isfinite(az)) and np.all(np.isfinite(gain))):
            raise ModelError('ear gain table holds NaN or infinite values')
        if np.any(np.diff(az) <= 0) or az[0] > -180.0 or az[-1] < 180.0:
            raise ModelError(f'ear gain azimuths must ascend over [-180, 180], got '
                             f'{az[0]:g}..{az[-1]:g}')

    def ear_db(self, ear: str, azimuth_deg: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Return ear ``'left'`` or ``'right'``'s gain (dB) for sources at ``azimuth_deg``."""
        azimuth = wrap_deg(np.asarray(azimuth_deg, float))
        if ear == 'right':
            azimuth = -azimuth
        return np.interp(azimuth, self.azimuths_deg, self.left_db)


def load_ear_gain(head: str = DEFAULT_HEAD) -> EarGain:
    """Return the shipped ear gain table of ``head``; ModelError (one line) if missing."""
    path = GAIN_DIR / f'{head}.json'
    try:
        data = json.loads(path.read_text())
        return EarGain(np.asarray(data['azimuths_deg'], float),
                       np.asarray(data['left_db'], float), head=str(data.get('head', head)))
    except FileNotFoundError:
        raise ModelError(f'{path}: no ear gain table for head {head!r}') from None
    except (ValueError, KeyError, TypeError) as exc:
        raise ModelError(f'{path}: not an ear gain table ({exc})') from None


@dataclass(frozen=True)
class ListeningChoice:
    """The yaw to hold, the ear it presents and the predicted better-ear SNR there (dB)."""

    yaw_rad: float
    ear: str
    snr_db: float


def predicted_snr_db(gain: EarGain, ear: str, yaw_rad: npt.ArrayLike, *, talker_world_rad: float,
                     noise_world_rad: float | None) -> npt.NDArray[np.float64]:
    """Return the predicted SNR (dB, up to a constant) of ``ear`` at neck yaws ``yaw_rad``."""
    yaw_deg = np.degrees(np.asarray(yaw_rad, float))
    snr = gain.ear_db(ear, math.degrees(talker_world_rad) - yaw_deg)
    if noise_world_rad is not None:
        snr = snr - gain.ear_db(ear, math.degrees(noise_world_rad) - yaw_deg)
    return snr


def better_ear(gain: EarGain, yaw_rad: float, *, talker_world_rad: float,
               noise_world_rad: float | None) -> ListeningChoice:
    """Return the better ear at one yaw and its predicted SNR."""
    snr = {ear: float(predicted_snr_db(gain, ear, yaw_rad, talker_world_rad=talker_world_rad,
                                       noise_world_rad=noise_world_rad))
           for ear in ('left', 'right')}
    ear = max(snr, key=snr.get)
    return ListeningChoice(float(yaw_rad), ear, snr[ear])


def best_listening_yaw(gain: EarGain, *, talker_world_rad: float, noise_world_rad: float | None,
                       yaw_min_rad: float, yaw_max_rad: float,
                       ears: tuple[str, ...] = ('left', 'right')) -> ListeningChoice:
    """
    Return the yaw within the limits that maximizes the better-ear SNR (Eq. above).

    Ties go to the yaw nearest the talker (the smaller turn away from facing), then the left
    ear, so the choice is deterministic.
    """
    step = math.radians(SEARCH_STEP_DEG)
    yaws = np.arange(yaw_min_rad, yaw_max_rad + 0.5 * step, step)
    yaws = np.clip(yaws, yaw_min_rad, yaw_max_rad)
    best = None
    for ear in ears:
        snr = predicted_snr_db(gain, ear, yaws, talker_world_rad=talker_world_rad,
                               noise_world_rad=noise_world_rad)
        turn = np.abs(wrap_deg(np.degrees(yaws - talker_world_rad)))
        k = int(np.lexsort((turn, -np.round(snr, 3)))[0])
        candidate = ListeningChoice(float(yaws[k]), ear, float(snr[k]))
        if best is None or round(candidate.snr_db, 3) > round(best.snr_db, 3):
            best = candidate
    return best


def points_at_source(head_azimuth_rad: float, source_head_rad: float, *,
                     exclusion_rad: float) -> bool:
    """
    Tell if an SSL estimate points at a noise source (both head-relative, rad).

    Their lateral angles are compared (the front/back mirror folded): a frontal model reports
    a source behind the nose's plane at its mirror, and two ears cannot tell them apart.
    """
    return abs(lateral_rad(head_azimuth_rad) - lateral_rad(source_head_rad)) < exclusion_rad


class NoiseField:
    """
    The direction of a steady noise source from the SSL's estimates in speech pauses.

    Two ears hear a source and its front/back mirror alike, and a frontal model reports the
    mirror of a source behind the nose's plane: once the neck has turned, the same source is
    reported at two different world azimuths. Each frontal estimate (within +-90 deg of the
    nose) is therefore kept with both world candidates, and the field takes, of every estimate,
    the candidate nearer the field's mean (two passes from the estimates' direct reading); an
    estimate further back (a full-circle model's rear estimate) has one.
    """

    def __init__(self, *, memory_s: float = NOISE_MEMORY_S):
        self.memory_s = memory_s
        self._estimates: deque[tuple[float, tuple[float, ...]]] = deque()  # stamp, world rad

    def add(self, head_azimuth_rad: float, *, yaw_rad: float, stamp_s: float) -> None:
        """Remember one estimate (head-relative, the neck yaw at its window) at ``stamp_s``."""
        direct = float(wrap_rad(yaw_rad + head_azimuth_rad))
        candidates = (direct,)
        if abs(wrap_rad(head_azimuth_rad)) <= math.pi / 2:
            candidates += (float(wrap_rad(yaw_rad + math.pi - head_azimuth_rad)),)
        self._estimates.append((stamp_s, candidates))
        while self._estimates and self._estimates[0][0] < stamp_s - self.memory_s:
            self._estimates.popleft()

    def summary(self) -> tuple[float | None, float, int]:
        """Return ``(world azimuth rad or None, concentration 0..1, estimates)``."""
        n = len(self._estimates)
        if n == 0:
            return None, 0.0, 0
        picked = np.array([c[0] for _, c in self._estimates])
        for _ in range(2):
            mean = math.atan2(np.sin(picked).mean(), np.cos(picked).mean())
            picked = np.array([min(c, key=lambda a: abs(wrap_rad(a - mean)))
                               for _, c in self._estimates])
        c, s = float(np.cos(picked).mean()), float(np.sin(picked).mean())
        return math.atan2(s, c), math.hypot(c, s), n

    @staticmethod
    def is_directional(concentration: float, estimates: int) -> bool:
        """Tell if ``summary()``'s concentration and count make one directional source."""
        return estimates >= MIN_NOISE_ESTIMATES and concentration >= MIN_CONCENTRATION

    def direction_rad(self) -> float | None:
        """Return the source's world azimuth when the estimates make one directional source."""
        azimuth, concentration, n = self.summary()
        return azimuth if self.is_directional(concentration, n) else None
