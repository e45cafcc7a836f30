"""
The head controller: turn toward the talker, lock, present an ear (paper Sec. IV-B).

The paper's robot localizes, turns by the estimate, localizes again ("SSL iterations") and
converges in <= 3 iterations, after which it stays locked on the talker; Sec. IV-A finds that
the ear facing the talker at ~45 deg off the nose gives the best recognition. This module is
that loop as a pure state machine, fed with SSL estimates (head-relative azimuth and the neck
yaw at the time of the estimate's audio window) and goals, and returning neck-yaw targets.

Which estimates count (a documented decision, not in the paper):

- An estimate whose audio window *started* before the latest command is ``superseded``: the
  head was already commanded on newer information, so it neither moves the head nor counts as
  an SSL iteration. This reproduces the paper's localize -> turn -> localize protocol on a
  stream of overlapping windows.
- An estimate whose window saw the neck sweep more than ``max_sweep_deg`` is dropped as
  ``moving``: the binaural cues of a window recorded while turning are smeared.
- Every other estimate is interpreted with the yaw at its window (``yaw_at_window_rad``), so a
  window recorded just before a turn started, processed after it, is not misread.
"""

from collections import Counter
from dataclasses import replace
import math

from binaural_ssl.angles import head_from_world_rad, world_from_head_rad, wrap_rad
from binaural_ssl.control.config import HeadControllerConfig
from binaural_ssl.errors import ParameterError

# Tolerance below which a new target equals the current one (rad, ~0.1 deg).
SAME_TARGET_RAD = math.radians(0.1)
# Slack for comparing window starts with command times (s).
STAMP_SLACK_S = 1e-6


class HeadController:
    """
    The track / listen / hold state machine of the robot head.

    Attributes
    ----------
    state : str
        ``idle`` (nothing heard yet), ``acquiring`` (turning toward the talker), ``locked``
        (facing the talker, track mode), ``listening`` (locked, presenting an ear), ``goal``
        (turning to a goal), ``hold``.
    locked : bool
        True while the talker is locked (states ``locked`` and ``listening``).
    iterations : int
        SSL iterations (accepted estimates) of the current acquisition.
    iterations_to_lock : int | None
        Iterations the last acquisition needed to lock, None before the first lock.
    target_rad : float | None
        The latest commanded neck yaw.
    talker_world_rad : float | None
        World azimuth of the locked talker.
    ear : str | None
        Ear presented in listen mode (``left`` / ``right``).
    drops : collections.Counter
        Dropped estimates by reason.

    """

    def __init__(self, config: HeadControllerConfig | None = None) -> None:
        self._config = config if config is not None else HeadControllerConfig()
        self.state = 'hold' if self._config.mode == 'hold' else 'idle'
        self.locked = False
        self.iterations = 0
        self.iterations_to_lock: int | None = None
        self.locks = 0
        self.target_rad: float | None = None
        self.talker_world_rad: float | None = None
        self.ear: str | None = None
        self.commands = 0
        self.last_command_s: float | None = None
        self.last_drop: str | None = None
        self.drops: Counter = Counter()
        self.joint_states_stale = False
        self.ssl_silent = False
        self.watchdog_reason: str | None = None
        self._outliers = 0
        self._acquisition_start_rad = 0.0
        self._ear_reference_rad: float | None = None

    @property
    def config(self) -> HeadControllerConfig:
        """Return the current configuration."""
        return self._config

    # -- inputs ------------------------------------------------------------------------------

    def on_estimate(self, head_azimuth_rad: float, *, yaw_at_window_rad: float,
                    stamp_s: float, yaw_sweep_rad: float = 0.0, variance_rad2: float = 0.0,
                    now_s: float | None = None) -> float | None:
        """
        Take one SSL estimate; return a new neck-yaw target (rad) or None.

        Parameters
        ----------
        head_azimuth_rad
            Talker azimuth relative to the nose at the time of the window (REP 103).
        yaw_at_window_rad
            Neck yaw at ``stamp_s`` (from :class:`YawHistory`), not the latest yaw.
        stamp_s
            End of the estimate's audio window.
        yaw_sweep_rad
            How far the neck moved during the window (``YawHistory.sweep``).
        variance_rad2
            Variance of the estimate (``covariance[35]``).
        now_s
            Time the command would go out (default ``stamp_s``).

        """
        cfg = self._config
        now_s = stamp_s if now_s is None else now_s
        values = (head_azimuth_rad, yaw_at_window_rad, stamp_s, yaw_sweep_rad, variance_rad2)
        if not all(math.isfinite(v) for v in values) or variance_rad2 < 0.0:
            return self.drop('invalid')
        if self.joint_states_stale:
            return self.drop('joint_states_stale')
        if cfg.mode == 'hold':
            return self.drop('hold')
        if math.sqrt(variance_rad2) > math.radians(cfg.max_std_deg):
            return self.drop('uncertain')
        window_start_s = stamp_s - cfg.ssl_window_s
        if self.last_command_s is not None and \
                window_start_s < self.last_command_s - STAMP_SLACK_S:
            return self.drop('superseded')
        if abs(yaw_sweep_rad) > math.radians(cfg.max_sweep_deg):
            return self.drop('moving')
        self.last_drop = None
        head_azimuth_rad = float(wrap_rad(head_azimuth_rad))
        world_rad = world_from_head_rad(head_azimuth_rad, yaw_at_window_rad)
        if self.locked:
            return self._while_locked(world_rad, yaw_at_window_rad, now_s)
        return self._acquire(head_azimuth_rad, world_rad, yaw_at_window_rad, now_s)

    def on_goal(self, world_azimuth_rad: float, *, now_s: float | None = None) -> float:
        """
        Turn toward a world direction (any mode); return the clamped target (rad).

        In track and listen mode the lock is released, so the talker is re-acquired by the
        next estimates. Raise ParameterError for a non-finite direction.
        """
        if not math.isfinite(world_azimuth_rad):
            raise ParameterError(f'goal azimuth must be finite, got {world_azimuth_rad}')
        self._unlock()
        self.state = 'hold' if self._config.mode == 'hold' else 'goal'
        target = self._config.clamp_rad(float(wrap_rad(world_azimuth_rad)))
        return self._command(target, now_s)

    def set_config(self, config: HeadControllerConfig, *,
                   now_s: float | None = None) -> float | None:
        """
        Switch to a new configuration at run time; return a target when it demands a move.

        ``listen`` while locked presents the ear at once, ``track`` while listening faces the
        talker again, ``hold`` stops acting on estimates, and new limits clamp the target.
        """
        old, self._config = self._config, config
        if config.mode != old.mode:
            if config.mode == 'hold':
                self._unlock()
                self.state = 'hold'
                return self._clamp_current(now_s)
            if self.locked and config.mode == 'listen':
                return self._command(self._present_ear(), now_s)
            if self.locked and config.mode == 'track':
                self.state = 'locked'
                self.ear = None
                return self._command(config.clamp_rad(self.talker_world_rad), now_s)
            self._unlock()
            self.state = 'idle'
            return self._clamp_current(now_s)
        ear_changed = (config.listening_offset_deg, config.preferred_ear) != \
            (old.listening_offset_deg, old.preferred_ear)
        if self.locked and config.mode == 'listen' and ear_changed:
            return self._command(self._present_ear(), now_s)
        limits_changed = (config.yaw_min_deg, config.yaw_max_deg) != \
            (old.yaw_min_deg, old.yaw_max_deg)
        if self.locked and limits_changed:
            target = self._present_ear() if config.mode == 'listen' else \
                config.clamp_rad(self.talker_world_rad)
            if self.target_rad is None or abs(target - self.target_rad) > SAME_TARGET_RAD:
                return self._command(target, now_s)
            return None
        return self._clamp_current(now_s)

    def update_watchdog(self, *, joint_state_age_s: float | None,
                        ssl_age_s: float | None) -> str | None:
        """
        Update the watchdogs from the ages of the inputs; return why the head holds, or None.

        ``joint_state_age_s`` / ``ssl_age_s`` are the seconds since the last ``/joint_states``
        / ``/ssl/azimuth`` (None: never received). While the joint states are stale every
        estimate is dropped (the head holds still); no SSL for ``ssl_timeout_s`` is reported.
        """
        cfg = self._config
        self.joint_states_stale = joint_state_age_s is None or \
            joint_state_age_s > cfg.joint_state_timeout_s
        self.ssl_silent = ssl_age_s is None or ssl_age_s > cfg.ssl_timeout_s
        if self.joint_states_stale:
            age = 'never received' if joint_state_age_s is None else \
                f'none for {joint_state_age_s:.1f} s'
            self.watchdog_reason = (
                f'joint_states_stale: /joint_states {age} '
                f'(timeout {cfg.joint_state_timeout_s} s), holding still')
        elif self.ssl_silent and cfg.mode != 'hold':
            age = 'never received' if ssl_age_s is None else f'none for {ssl_age_s:.1f} s'
            self.watchdog_reason = (
                f'no_ssl: /ssl/azimuth {age} (timeout {cfg.ssl_timeout_s} s), holding still')
        else:
            self.watchdog_reason = None
        return self.watchdog_reason

    # -- outputs -----------------------------------------------------------------------------

    def move_duration_s(self, target_rad: float, current_yaw_rad: float) -> float:
        """Return the ``time_from_start`` (s) of a move at ``max_velocity_deg_s``."""
        distance_deg = abs(math.degrees(target_rad - current_yaw_rad))
        return max(self._config.min_move_duration_s,
                   distance_deg / self._config.max_velocity_deg_s)

    @property
    def reason(self) -> str | None:
        """Return why the head is not acting: a watchdog, then the last dropped estimate."""
        return self.watchdog_reason or self.last_drop

    def status(self) -> dict:
        """Return the state as a JSON-ready dict (the ``/head_controller/status`` payload)."""
        def deg(value):
            return None if value is None else round(math.degrees(value), 2)

        return {
            'mode': self._config.mode,
            'preferred_ear': self._config.preferred_ear,
            'listening_offset_deg': self._config.listening_offset_deg,
            'state': self.state,
            'locked': self.locked,
            'iterations': self.iterations,
            'iterations_to_lock': self.iterations_to_lock,
            'locks': self.locks,
            'target_deg': deg(self.target_rad),
            'talker_world_deg': deg(self.talker_world_rad),
            'ear': self.ear,
            'commands': self.commands,
            'reason': self.reason,
            'drops': dict(self.drops),
        }

    # -- internals ---------------------------------------------------------------------------

    def drop(self, reason: str) -> None:
        """Count an estimate dropped before it reached the controller (e.g. no yaw known)."""
        self.drops[reason] += 1
        self.last_drop = reason
        return None

    def _unlock(self) -> None:
        self._ear_reference_rad = None
        self.locked = False
        self.iterations = 0
        self.ear = None
        self._outliers = 0

    def _command(self, target_rad: float, now_s: float | None) -> float:
        self.target_rad = target_rad
        if now_s is not None:
            self.last_command_s = now_s
        self.commands += 1
        return target_rad

    def _clamp_current(self, now_s: float | None) -> float | None:
        if self.target_rad is None:
            return None
        clamped = self._config.clamp_rad(self.target_rad)
        if abs(clamped - self.target_rad) > SAME_TARGET_RAD:
            return self._command(clamped, now_s)
        return None

    def _acquire(self, head_azimuth_rad: float, world_rad: float, yaw_rad: float,
                 now_s: float) -> float | None:
        """One SSL iteration while not locked: lock when within the dead band, else turn."""
        cfg = self._config
        if self.iterations == 0:
            self._acquisition_start_rad = yaw_rad
        self.iterations += 1
        if abs(head_azimuth_rad) <= math.radians(cfg.dead_band_deg):
            self.locked = True
            self.locks += 1
            self.talker_world_rad = world_rad
            self.iterations_to_lock = self.iterations
            self._outliers = 0
            if cfg.mode == 'listen':
                return self._command(self._present_ear(), now_s)
            self.state = 'locked'
            return None
        self.state = 'acquiring'
        # Turn by the (gain-scaled) estimate: the paper's robot faces the estimated angle.
        target = cfg.clamp_rad(yaw_rad + cfg.gain * head_azimuth_rad)
        if self.target_rad is not None and abs(target - self.target_rad) <= SAME_TARGET_RAD:
            return self.drop('at_limit')
        return self._command(target, now_s)

    def _while_locked(self, world_rad: float, yaw_rad: float, now_s: float) -> float | None:
        """
        Stay put unless the talker's world azimuth moved for reacquire_count estimates.

        Facing the talker (track) the locked azimuth is the reference. At the ear (listen) the
        SSL hears the talker off to the side, where it is less accurate and may be biased, so
        the first estimate there (within twice reacquire_deg of the locked azimuth) becomes
        the reference of the later ones: a bias at the ear does not look like a moving talker.
        """
        cfg = self._config
        tolerance = math.radians(cfg.reacquire_deg)
        reference = self.talker_world_rad
        first_at_ear = self.state == 'listening' and self._ear_reference_rad is None
        if first_at_ear:
            tolerance *= 2.0
        elif self.state == 'listening':
            reference = self._ear_reference_rad
        if abs(head_from_world_rad(world_rad, reference)) <= tolerance:
            self._outliers = 0
            if first_at_ear:
                self._ear_reference_rad = world_rad
            return None
        self._outliers += 1
        if self._outliers < cfg.reacquire_count:
            return self.drop('outlier')
        self._unlock()
        return self._acquire(head_from_world_rad(world_rad, yaw_rad), world_rad, yaw_rad, now_s)

    def _present_ear(self) -> float:
        """Choose the ear and return the yaw that puts the talker at the listening offset."""
        cfg = self._config
        offset = math.radians(cfg.listening_offset_deg)
        # Left ear toward the talker: talker at +offset head-relative, so yaw = world - offset.
        candidates = {'left': self.talker_world_rad - offset,
                      'right': self.talker_world_rad + offset}
        if cfg.preferred_ear == 'auto':
            # Auto: first an ear whose target is within the limits, then the smaller total
            # turn from where this acquisition started (the ear that already faced the
            # talker), then the target nearer the centre of the range, then the left ear.
            start = self._acquisition_start_rad
            self.ear = min(candidates, key=lambda ear: (
                round(math.degrees(abs(cfg.clamp_rad(candidates[ear]) - candidates[ear]))),
                round(math.degrees(abs(candidates[ear] - start))),
                round(math.degrees(abs(candidates[ear]))),
                ear != 'left'))
        else:
            self.ear = cfg.preferred_ear
        self.state = 'listening'
        self._ear_reference_rad = None
        return cfg.clamp_rad(candidates[self.ear])


def with_changes(config: HeadControllerConfig, **changes) -> HeadControllerConfig:
    """Return a copy of ``config`` with fields changed (validated; raises ParameterError)."""
    unknown = set(changes) - set(HeadControllerConfig.field_names())
    if unknown:
        raise ParameterError(f'unknown head controller parameter(s): {", ".join(sorted(unknown))}')
    return replace(config, **changes)
