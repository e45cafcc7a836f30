"""
The head controller's frozen, self-validating configuration.

One table (``RANGES``, ``binaural_ssl.ranges``) holds the bounds of every numeric field; the
dataclass validates against it and the ROS node builds its ``ParameterDescriptor`` ranges from
it, so a value rejected at start-up and a value rejected at run time get the same message.
"""

from dataclasses import dataclass, fields
import math

from binaural_ssl.errors import ParameterError
from binaural_ssl.ranges import check_ranges, Range

MODES = ('track', 'listen', 'hold')
"""Controller modes (docs/interfaces.md, "Head controller behaviour")."""

EARS = ('auto', 'left', 'right')
"""Values of ``preferred_ear``."""

LISTENING_POLICIES = ('offset', 'snr')
"""Values of ``listening_policy``: where listen mode holds the head
(``binaural_ssl.control.listening``)."""

# Field name -> its bounds (``binaural_ssl.ranges``); int bounds mark an integer.
RANGES: dict[str, Range] = {
    'listening_offset_deg': Range(
        0.0, 90.0, 'deg',
        'angle between the nose and the talker when presenting an ear in listen mode'),
    'noise_azimuth_deg': Range(
        -180.0, 180.0, 'deg', 'snr policy: world azimuth of a directional noise source (NaN: '
        'none known, the noise is diffuse or the fan inside the head)', allow_nan=True),
    'noise_exclusion_deg': Range(
        0.0, 90.0, 'deg', 'estimates whose lateral angle lies this close to that of the known '
        'noise source (noise_azimuth_deg, else measured) are the source, not the talker: '
        'dropped (0: off)'),
    'snr_hysteresis_db': Range(
        0.0, 20.0, 'dB', 'snr policy: a new listening yaw must predict this much more '
        'better-ear SNR than the one held'),
    'yaw_min_deg': Range(-180.0, 180.0, 'deg', 'lowest neck yaw the controller commands'),
    'yaw_max_deg': Range(-180.0, 180.0, 'deg', 'highest neck yaw the controller commands'),
    'max_velocity_deg_s': Range(1.0, 720.0, 'deg/s', 'neck speed used to time each trajectory'),
    'dead_band_deg': Range(
        0.0, 45.0, 'deg', 'errors up to this are not corrected; the lock criterion'),
    'reacquire_deg': Range(
        1.0, 180.0, 'deg', 'talker world-azimuth change that breaks a lock (talker moved)'),
    'reacquire_count': Range(
        1, 20, '', 'consecutive estimates beyond reacquire_deg needed to break a lock'),
    'gain': Range(0.1, 1.0, '', 'fraction of the estimated error corrected per SSL iteration'),
    'max_std_deg': Range(
        0.1, 180.0, 'deg', 'estimates whose standard deviation exceeds this are dropped'),
    'explore_step_deg': Range(
        0.0, 45.0, 'deg',
        'smallest exploratory turn that tells a talker in front from one behind (0: off, '
        'every estimate is taken as frontal)'),
    'max_sweep_deg': Range(
        0.0, 90.0, 'deg',
        'estimates whose audio window saw the neck sweep more than this are dropped'),
    'ssl_window_s': Range(
        0.01, 10.0, 's', 'length of the SSL analysis window (header.stamp is its end)'),
    'min_move_duration_s': Range(0.0, 10.0, 's', 'shortest time_from_start of a trajectory'),
    'joint_state_timeout_s': Range(
        0.02, 60.0, 's', '/joint_states older than this: hold still (watchdog)'),
    'ssl_timeout_s': Range(0.1, 3600.0, 's', 'no /ssl/azimuth for this long: report no_ssl'),
}


@dataclass(frozen=True)
class HeadControllerConfig:
    """
    Configuration of :class:`HeadController`; every field is also a ROS parameter.

    Parameters
    ----------
    mode
        ``track`` (face the talker), ``listen`` (face, then present an ear), ``hold``
        (move only on goals).
    listening_offset_deg
        Where the chosen ear hears best, degrees off the nose (Sec. IV-A: ~45 deg), for the
        ``offset`` listening policy.
    listening_policy
        Where listen mode holds the head: ``offset`` (the talker at ``listening_offset_deg``,
        the paper's) or ``snr`` (the yaw that maximizes the predicted better-ear SNR,
        ``binaural_ssl.control.listening``).
    noise_azimuth_deg, snr_hysteresis_db
        A directional noise source (world azimuth; NaN: none configured, measured by the SSL
        in speech pauses when ``ssl_node`` has ``noise_every``) and how much better (dB) a new
        yaw of the ``snr`` policy must predict before the head moves to it.
    noise_exclusion_deg
        Any mode: an estimate whose lateral angle (front/back folded, as a frontal model
        reports a source behind) lies within this of the noise source's is dropped as
        ``noise_source``: a steady source captures the SSL's windows where the talker is
        weak, and the head must not turn to it. 0 turns it off; it acts only while a source
        is known (configured or measured). A talker standing in the source's direction is
        not heard either.
    preferred_ear
        ``auto`` (the ear needing the smaller turn that stays within the limits), ``left``
        or ``right``.
    yaw_min_deg, yaw_max_deg
        Neck yaw limits; every target is clamped into them.
    max_velocity_deg_s
        Neck speed used to compute ``time_from_start``.
    dead_band_deg
        Head-relative errors up to this are not corrected; an estimate within it locks.
    reacquire_deg, reacquire_count
        A lock breaks after ``reacquire_count`` consecutive estimates whose world azimuth
        differs from the locked one by more than ``reacquire_deg``.
    gain
        Fraction of the error corrected per SSL iteration (1 = turn by the full estimate).
    max_std_deg
        Estimates with a larger standard deviation are dropped as ``uncertain``.
    explore_step_deg
        Smallest exploratory turn made when a talker is first heard, to tell front from back
        (``binaural_ssl.control.front_back``); 0 turns the exploration off.
    max_sweep_deg
        Estimates whose window saw the neck move more than this are dropped as ``moving``.
    ssl_window_s
        The SSL node's analysis window; ``header.stamp`` is the end of the window.
    min_move_duration_s
        Lower bound of ``time_from_start``.
    joint_state_timeout_s, ssl_timeout_s
        Watchdog timeouts.

    """

    mode: str = 'track'
    # Measured: `binaural-ssl experiment listening-angle --full` puts the best offset at
    # 60 deg [30-75] (the paper's DOCKS) and 75 deg [15-90] (the default chain), both heads
    # pooled; 50 lies inside both intervals (docs/results.md, "Optimal listening angle").
    listening_offset_deg: float = 50.0
    listening_policy: str = 'offset'
    noise_azimuth_deg: float = math.nan
    noise_exclusion_deg: float = 0.0
    snr_hysteresis_db: float = 1.0
    preferred_ear: str = 'auto'
    yaw_min_deg: float = -90.0
    yaw_max_deg: float = 90.0
    max_velocity_deg_s: float = 60.0
    dead_band_deg: float = 5.0
    reacquire_deg: float = 25.0
    reacquire_count: int = 2
    gain: float = 1.0
    max_std_deg: float = 45.0
    # 20 deg moves a frontal and a rear talker's lateral angles 40 deg apart, several
    # standard deviations of the iCub-like SSL error (docs/results.md, "Known gaps").
    explore_step_deg: float = 20.0
    max_sweep_deg: float = 5.0
    ssl_window_s: float = 0.5
    min_move_duration_s: float = 0.1
    joint_state_timeout_s: float = 0.5
    ssl_timeout_s: float = 5.0

    def __post_init__(self) -> None:
        """Validate every field; raise ParameterError naming the value and the bound."""
        if self.mode not in MODES:
            raise ParameterError(f'mode must be one of {", ".join(MODES)}, got {self.mode!r}')
        if self.listening_policy not in LISTENING_POLICIES:
            raise ParameterError(f'listening_policy must be one of '
                                 f'{", ".join(LISTENING_POLICIES)}, got {self.listening_policy!r}')
        if self.preferred_ear not in EARS:
            raise ParameterError(
                f'preferred_ear must be one of {", ".join(EARS)}, got {self.preferred_ear!r}')
        check_ranges(self, RANGES)
        if self.yaw_min_deg >= self.yaw_max_deg:
            raise ParameterError(
                f'yaw_min_deg must be below yaw_max_deg ({self.yaw_max_deg} deg), '
                f'got {self.yaw_min_deg}')
        if self.reacquire_deg <= self.dead_band_deg:
            raise ParameterError(
                f'reacquire_deg must be above dead_band_deg ({self.dead_band_deg} deg), '
                f'got {self.reacquire_deg}')

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """Return the names of all fields (the ROS parameter names)."""
        return tuple(f.name for f in fields(cls))

    @property
    def yaw_min_rad(self) -> float:
        """Return the lower yaw limit in radians."""
        return math.radians(self.yaw_min_deg)

    @property
    def yaw_max_rad(self) -> float:
        """Return the upper yaw limit in radians."""
        return math.radians(self.yaw_max_deg)

    def clamp_rad(self, yaw_rad: float) -> float:
        """Clamp a neck yaw (rad) into ``[yaw_min, yaw_max]``."""
        return min(max(yaw_rad, self.yaw_min_rad), self.yaw_max_rad)
