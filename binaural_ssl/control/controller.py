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

Talkers behind the head (beyond the paper, whose talkers stand in front): two ears cannot tell
a talker from its front/back mirror, so with ``explore_step_deg`` > 0 every acquisition starts
with an exploratory turn toward the talker's side (by the estimate, at least
``explore_step_deg``; it lies on the way to both candidates), and the estimates after it decide
front or back (``binaural_ssl.control.front_back``). The head then turns toward the talker, to
the joint limit on its side when it lies beyond it, and later estimates are read as the
candidate (direct or mirrored) nearest the talker so found.
"""

from collections import Counter
from dataclasses import replace
import math

from binaural_ssl.angles import head_from_world_rad, world_from_head_rad, wrap_rad
from binaural_ssl.control.config import HeadControllerConfig
from binaural_ssl.control.front_back import Exploration, lateral_rad, Observation
from binaural_ssl.control.listening import (best_listening_yaw, better_ear, EarGain,
                                            ListeningChoice, load_ear_gain, NoiseField,
                                            points_at_source)
from binaural_ssl.errors import ParameterError

# Tolerance below which a new target equals the current one (rad, ~0.1 deg).
SAME_TARGET_RAD = math.radians(0.1)
# Slack for comparing window starts with command times (s).
STAMP_SLACK_S = 1e-6
# Front/back decision: log-likelihood ratio for a decision (20 : 1), and the most estimates
# after an exploratory turn before the likelier hemifield is taken anyway: 2, so a talker in
# front still locks within the paper's 3 SSL iterations (over DDS ssl_node's variances are
# wide enough that 2 estimates may not reach the ratio).
DECIDE_LLR = 3.0
MAX_EXPLORE_ESTIMATES = 2
# An exploration without a decision this long after its first estimate starts again (s). Over
# DDS the full-circle model's windows pass ssl_node's min_confidence 0.6 seldom: 4 s between
# two estimates were seen in the loop, so a shorter timeout threw good evidence away.
EXPLORE_TIMEOUT_S = 10.0
# Silence between estimates this long (s) may end one talker's turn: a talker found but not
# faced (at a limit) is explored again when the next estimate's lateral angle is off the one
# expected by more than REVERIFY_STEPS exploratory steps, since a new talker there can sound
# alike (the issue's -130 deg after +150 deg is heard 20 deg off at the +90 deg limit).
# Over DDS the frontal model's windows of a rear talker come 1-2 s apart within an utterance
# (most fall below ssl_node's min_confidence), so a parked head may also re-explore mid-way.
REVERIFY_GAP_S = 1.0
REVERIFY_STEPS = 0.75
# A raw estimate this far from the nose is a full-circle model's rear estimate: taken as such.
REAR_RAD = math.radians(105.0)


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
    front_back : str
        ``off`` (no exploration), ``unresolved``, ``exploring``, or the last decision:
        ``front`` / ``rear`` (the talker was in front of / behind the head when first heard),
        ``assumed_front`` (no room to turn).
    front_back_decisions : collections.Counter
        Decisions by outcome.

    """

    def __init__(self, config: HeadControllerConfig | None = None, *,
                 ear_gain: EarGain | None = None) -> None:
        self._config = config if config is not None else HeadControllerConfig()
        # The snr listening policy's head model (binaural_ssl.control.listening), read when
        # that policy first needs it.
        self._ear_gain = ear_gain
        self.listening: ListeningChoice | None = None
        self.noise_field = NoiseField()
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
        self.front_back = 'unresolved'
        self.front_back_decisions: Counter = Counter()
        self.front_back_score: float | None = None
        self.explorations = 0
        self._hemifield_world_rad: float | None = None
        self._exploration: Exploration | None = None
        self._last_stamp_s: float | None = None

    @property
    def config(self) -> HeadControllerConfig:
        """Return the current configuration."""
        return self._config

    @property
    def ear_gain(self) -> EarGain:
        """Return the head's ear gain table (the shipped KEMAR one unless given)."""
        if self._ear_gain is None:
            self._ear_gain = load_ear_gain()
        return self._ear_gain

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
        previous_s, self._last_stamp_s = self._last_stamp_s, stamp_s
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
        if self._is_noise_source(head_azimuth_rad, yaw_at_window_rad):
            return self.drop('noise_source')
        self.last_drop = None
        head_azimuth_rad = float(wrap_rad(head_azimuth_rad))
        obs = Observation(yaw_at_window_rad, head_azimuth_rad, variance_rad2)
        if not self.locked and self._hemifield_world_rad is not None and \
                previous_s is not None and stamp_s - previous_s > REVERIFY_GAP_S + STAMP_SLACK_S:
            expected = lateral_rad(self._hemifield_world_rad - yaw_at_window_rad)
            if abs(lateral_rad(head_azimuth_rad) - expected) > \
                    REVERIFY_STEPS * math.radians(cfg.explore_step_deg):
                self._reset_hemifield()
        if self._hemifield_world_rad is not None:
            head_azimuth_rad = self._unfold(obs)
        world_rad = world_from_head_rad(head_azimuth_rad, yaw_at_window_rad)
        if self.locked:
            return self._while_locked(world_rad, yaw_at_window_rad, now_s, obs)
        return self._acquire(head_azimuth_rad, world_rad, yaw_at_window_rad, now_s, obs)

    def on_noise_estimate(self, head_azimuth_rad: float, *, yaw_at_window_rad: float,
                          stamp_s: float, now_s: float | None = None) -> float | None:
        """
        Take the SSL's estimate of the noise in a speech pause; return a target if it moves.

        The ``snr`` policy, listening and with no ``noise_azimuth_deg`` set, re-chooses its
        yaw from the measured source (with its hysteresis).
        """
        self.noise_field.add(head_azimuth_rad, yaw_rad=yaw_at_window_rad, stamp_s=stamp_s)
        cfg = self._config
        if (self.state != 'listening' or cfg.listening_policy != 'snr'
                or not math.isnan(cfg.noise_azimuth_deg)):
            return None
        target = self._present_ear()
        if self.target_rad is not None and abs(target - self.target_rad) <= SAME_TARGET_RAD:
            return None
        return self._command(target, now_s)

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
        if config.explore_step_deg != old.explore_step_deg:
            self._reset_hemifield()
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
                self.listening = None
                return self._command(config.clamp_rad(self.talker_world_rad), now_s)
            self._unlock()
            self.state = 'idle'
            return self._clamp_current(now_s)
        ear_changed = _listening_settings(config) != _listening_settings(old)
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
            'listening_policy': self._config.listening_policy,
            **self._noise_status(),
            'predicted_snr_db': (None if self.listening is None
                                 else round(self.listening.snr_db, 2)),
            'predicted_gain_over_facing_db': self._gain_over_facing_db(),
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
            'front_back': 'off' if self._config.explore_step_deg == 0 else self.front_back,
            'front_back_world_deg': deg(self._hemifield_world_rad),
            'front_back_score': (None if self.front_back_score is None
                                 else round(self.front_back_score, 2)),
            'front_back_decisions': dict(self.front_back_decisions),
            'explorations': self.explorations,
        }

    # -- internals ---------------------------------------------------------------------------

    def drop(self, reason: str) -> None:
        """Count an estimate dropped before it reached the controller (e.g. no yaw known)."""
        self.drops[reason] += 1
        self.last_drop = reason
        return None

    def _unlock(self) -> None:
        self._reset_hemifield()
        self._ear_reference_rad = None
        self.locked = False
        self.iterations = 0
        self.ear = None
        self.listening = None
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
                 now_s: float, obs: Observation) -> float | None:
        """One SSL iteration while not locked: explore, lock within the dead band, or turn."""
        cfg = self._config
        if self.iterations == 0:
            self._acquisition_start_rad = yaw_rad
        if cfg.explore_step_deg > 0:
            if self._hemifield_world_rad is None:
                return self._explore(obs, now_s)
            if abs(head_from_world_rad(world_rad, self._hemifield_world_rad)) > \
                    math.radians(cfg.reacquire_deg):
                # Far from the talker found: noise, or a new talker once it repeats.
                self._outliers += 1
                if self._outliers < cfg.reacquire_count:
                    return self.drop('outlier')
                self._reset_hemifield()
                return self._explore(obs, now_s)
            self._outliers = 0
            self._hemifield_world_rad = world_rad
        self.iterations += 1
        return self._face(head_azimuth_rad, world_rad, yaw_rad, now_s)

    def _face(self, head_azimuth_rad: float, world_rad: float, yaw_rad: float,
              now_s: float) -> float | None:
        """Lock when the talker is within the dead band, else turn toward it (clamped)."""
        cfg = self._config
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
        target = yaw_rad + cfg.gain * head_azimuth_rad
        if cfg.clamp_rad(target) != target:
            # Beyond a limit: the limit nearer the talker's direction, which for a talker
            # behind is not the one its shorter turn would run into.
            # Near straight behind, the limit nearer the current target, unless the other is
            # nearer the talker by the dead band (by reacquire_deg once at a limit).
            current = yaw_rad if self.target_rad is None else self.target_rad
            limits = sorted((cfg.yaw_min_rad, cfg.yaw_max_rad), key=lambda lim: abs(lim - current))
            at_limit = abs(limits[0] - current) <= SAME_TARGET_RAD
            margin = math.radians(cfg.reacquire_deg if at_limit else cfg.dead_band_deg)
            near, far = (abs(head_from_world_rad(world_rad, lim)) for lim in limits)
            target = limits[1] if far < near - margin else limits[0]
        if self.target_rad is not None and abs(target - self.target_rad) <= SAME_TARGET_RAD:
            return self.drop('at_limit')
        return self._command(target, now_s)

    def _while_locked(self, world_rad: float, yaw_rad: float, now_s: float,
                      obs: Observation) -> float | None:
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
        return self._acquire(head_from_world_rad(world_rad, yaw_rad), world_rad, yaw_rad, now_s,
                             obs)

    # -- front or back -----------------------------------------------------------------------

    def _reset_hemifield(self) -> None:
        self._hemifield_world_rad = None
        self._exploration = None
        self.front_back = 'unresolved'

    def _unfold(self, obs: Observation) -> float:
        """Return the head-relative azimuth of ``obs`` read on the talker's known side."""
        if abs(obs.azimuth_rad) > REAR_RAD:
            return obs.azimuth_rad   # a full-circle model's rear estimate means the rear
        expected = self.talker_world_rad if self.locked else self._hemifield_world_rad
        return head_from_world_rad(obs.nearest(expected), obs.yaw_rad)

    def _explore(self, obs: Observation, now_s: float) -> float | None:
        """
        One SSL iteration of the front/back exploration: turn, then decide from the estimates.

        The first estimate commands the exploratory turn; an estimate whose window was heard
        before half of that turn adds nothing and is dropped (``exploring``); every later one
        adds to the log-likelihood ratio (``Exploration.score``) until it reaches
        ``DECIDE_LLR``, or after ``MAX_EXPLORE_ESTIMATES`` the likelier side is taken. Where
        both hypotheses put the talker within the dead band of each other (beside the head)
        the side does not matter and the first later estimate decides.
        """
        cfg = self._config
        ex = self._exploration
        if ex is not None and now_s - ex.started_s > EXPLORE_TIMEOUT_S:
            ex = None
        if ex is None:
            self.iterations += 1
            target = self._exploratory_target(obs)
            if target is None:
                self._decide('assumed_front', obs.candidates()[0], None)
                return self._face(obs.azimuth_rad, obs.candidates()[0], obs.yaw_rad, now_s)
            self._exploration = Exploration(obs, now_s, target - obs.yaw_rad)
            self.explorations += 1
            self.front_back = 'exploring'
            self.state = 'acquiring'
            return self._command(target, now_s)
        if abs(obs.yaw_rad - ex.first.yaw_rad) < 0.5 * abs(ex.turn_rad):
            return self.drop('exploring')
        if min(abs(r) for r in ex.residuals(obs)) > math.radians(cfg.reacquire_deg):
            self._exploration = None    # fits neither side: another talker, start again
            return self._explore(obs, now_s)
        ex.later.append(obs)
        self.iterations += 1
        score = ex.score()
        beside = abs(head_from_world_rad(ex.world_rad('front'), ex.world_rad('rear'))) <= \
            math.radians(cfg.dead_band_deg)
        if not beside and abs(score) < DECIDE_LLR and len(ex.later) < MAX_EXPLORE_ESTIMATES:
            return None
        world = ex.world_rad('front' if score >= 0.0 else 'rear')
        behind = abs(head_from_world_rad(world, ex.first.yaw_rad)) > math.pi / 2
        self._decide('rear' if behind else 'front', world, score)
        return self._face(head_from_world_rad(world, obs.yaw_rad), world, obs.yaw_rad, now_s)

    def _decide(self, outcome: str, world_rad: float, score: float | None) -> None:
        self.front_back = outcome
        self.front_back_decisions[outcome] += 1
        self.front_back_score = score
        self._hemifield_world_rad = world_rad
        self._exploration = None

    def _exploratory_target(self, obs: Observation) -> float | None:
        """
        Return the yaw of the exploratory turn, None when the limits leave no room for it.

        Toward the talker's side (both candidates lie there) by the estimate, at least
        ``explore_step_deg``; straight ahead or behind (within the dead band) toward the side
        with more room. Without half a step of room that way, a step the other way.
        """
        cfg = self._config
        step = math.radians(cfg.explore_step_deg)
        lateral = lateral_rad(obs.azimuth_rad)
        y = obs.yaw_rad
        if abs(lateral) > math.radians(cfg.dead_band_deg):
            side = math.copysign(1.0, lateral)
        else:
            side = 1.0 if cfg.yaw_max_rad - y >= y - cfg.yaw_min_rad else -1.0
        for target in (cfg.clamp_rad(y + side * max(step, cfg.gain * abs(lateral))),
                       cfg.clamp_rad(y - side * step)):
            if abs(target - y) >= 0.5 * step:
                return target
        return None

    def _noise_status(self) -> dict:
        """Return the status entries of the noise source, reading the noise field once."""
        measured_rad, concentration, estimates = self.noise_field.summary()
        if not self.noise_field.is_directional(concentration, estimates):
            measured_rad = None
        configured = not math.isnan(self._config.noise_azimuth_deg)
        source_rad = math.radians(self._config.noise_azimuth_deg) if configured else measured_rad
        return {'noise_azimuth_deg': None if source_rad is None
                else round(math.degrees(source_rad), 2),
                'noise_source': ('configured' if configured else
                                 'measured' if measured_rad is not None else 'none'),
                'noise_concentration': round(concentration, 3),
                'noise_estimates': estimates}

    def _is_noise_source(self, head_azimuth_rad: float, yaw_rad: float) -> bool:
        """Tell if an estimate points at the known noise source (``noise_exclusion_deg``)."""
        exclusion = math.radians(self._config.noise_exclusion_deg)
        noise_rad = self._noise_world_rad() if exclusion > 0.0 else None
        if noise_rad is None:
            return False
        return points_at_source(head_azimuth_rad, head_from_world_rad(noise_rad, yaw_rad),
                                exclusion_rad=exclusion)

    def _noise_world_rad(self) -> float | None:
        """Return the noise source's world azimuth: the configured one, else the measured."""
        noise_deg = self._config.noise_azimuth_deg
        if not math.isnan(noise_deg):
            return math.radians(noise_deg)
        return self.noise_field.direction_rad()

    def _gain_over_facing_db(self) -> float | None:
        """Return the predicted better-ear SNR held minus that of facing the talker (dB)."""
        if self.listening is None or self.talker_world_rad is None:
            return None
        facing = better_ear(self.ear_gain, self._config.clamp_rad(self.talker_world_rad),
                            talker_world_rad=self.talker_world_rad,
                            noise_world_rad=self._noise_world_rad())
        return round(self.listening.snr_db - facing.snr_db, 2)

    def _present_ear(self) -> float:
        """Choose the ear and return the yaw of the listening policy."""
        cfg = self._config
        if cfg.listening_policy == 'snr':
            return self._present_ear_for_snr()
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
        self.listening = None              # the offset policy predicts nothing
        return cfg.clamp_rad(candidates[self.ear])

    def _present_ear_for_snr(self) -> float:
        """
        Return the yaw that maximizes the predicted better-ear SNR (``control.listening``).

        Hysteresis: while listening, the yaw held is kept unless the best one predicts more
        than ``snr_hysteresis_db`` over it, so estimates and settings that barely change the
        prediction do not make the head hunt.
        """
        cfg = self._config
        noise = self._noise_world_rad()
        ears = ('left', 'right') if cfg.preferred_ear == 'auto' else (cfg.preferred_ear,)
        best = best_listening_yaw(self.ear_gain, talker_world_rad=self.talker_world_rad,
                                  noise_world_rad=noise, yaw_min_rad=cfg.yaw_min_rad,
                                  yaw_max_rad=cfg.yaw_max_rad, ears=ears)
        if self.state == 'listening' and self.target_rad is not None:
            held = better_ear(self.ear_gain, cfg.clamp_rad(self.target_rad),
                              talker_world_rad=self.talker_world_rad, noise_world_rad=noise)
            if held.ear in ears and best.snr_db - held.snr_db <= cfg.snr_hysteresis_db:
                self.listening, self.ear = held, held.ear    # the talker's reference stays
                return held.yaw_rad
        self.listening, self.ear = best, best.ear
        self.state = 'listening'
        self._ear_reference_rad = None
        return best.yaw_rad


def _listening_settings(config: HeadControllerConfig) -> tuple:
    """Return the settings that choose the listening yaw (NaN made comparable)."""
    noise = None if math.isnan(config.noise_azimuth_deg) else config.noise_azimuth_deg
    return (config.listening_offset_deg, config.preferred_ear, config.listening_policy, noise,
            config.snr_hysteresis_db)


def with_changes(config: HeadControllerConfig, **changes) -> HeadControllerConfig:
    """Return a copy of ``config`` with fields changed (validated; raises ParameterError)."""
    unknown = set(changes) - set(HeadControllerConfig.field_names())
    if unknown:
        raise ParameterError(f'unknown head controller parameter(s): {", ".join(sorted(unknown))}')
    return replace(config, **changes)
