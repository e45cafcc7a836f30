"""
Block-wise binaural rendering that follows a turning head (the virtual room's engine).

``StreamingRenderer`` plays mono sources fixed in the world (the room frame, i.e. relative to
the robot base) and renders them block by block relative to the head's *current* yaw, so a
closed loop (SSL -> head controller -> neck -> audio) hears the consequences of its own
turns. Each source is filtered by

- a *direct* filter: the HRIR at the exact head-relative azimuth (rebuilt every 0.1 deg);
- in a room, a *reflections* filter: the image-source reflections through the HRIRs of their
  own directions, following the yaw in 2-degree steps.
  When a filter changes, the block is rendered with the old and the new one and cross-faded
  (raised cosine over the block), so the output is continuous.
- in a room, a *late* filter: the diffuse tail (``binaural_ssl.lab.sim.room``), computed once per
  source and head-fixed (a diffuse field is the same in every direction, so turning the head
  does not change it statistically); the whole source is filtered by it once, at ``play``.

The head's fan ego noise (a continuous ``FanNoise`` stream) is added on top. A source played
with ``loop=True`` (a steady noise standing in the room: an air conditioner, a TV) repeats its
signal for ever, through the same filters; its signal must wrap around seamlessly (as
``noise.speech_shaped_noise``'s does), and the tail is then a circular convolution. It never
ends, so it does not count in ``busy``.
"""

from dataclasses import dataclass, field
from typing import Callable

from binaural_ssl.angles import wrap_deg
from binaural_ssl.audio import resample, validate_sample_rate
from binaural_ssl.errors import ParameterError
from binaural_ssl.lab.sim.head import HeadModel, load_head, SPEED_OF_SOUND_M_S, validate_distance
from binaural_ssl.lab.sim.levels import scale_to_db_spl
from binaural_ssl.lab.sim.noise import FanNoise
from binaural_ssl.lab.sim.render import validate_mono, validate_speech_level
from binaural_ssl.lab.sim.room import room_response, RoomConfig, RoomResponse
import numpy as np
import numpy.typing as npt
import scipy.signal

AzimuthTrajectory = Callable[[float], float]
"""A world azimuth (deg) as a function of the time since the source started (s)."""

YAW_RESOLUTION_DEG = 0.1
"""The direct-sound filter is rebuilt when the head-relative azimuth moves by this much."""
REFLECTION_YAW_STEP_DEG = 2.0
"""The early reflections follow the head yaw in steps of this size (cross-faded)."""
MOVE_RESOLUTION_DEG = 1.0
"""A moving source's room reflections are recomputed every this many degrees."""
LOOP_FRAMES = 2 ** 62
"""The frames a looping source still produces (never ends)."""


@dataclass
class _Source:
    """One playing source and its filter state."""

    ident: int
    signal: npt.NDArray[np.float64]          # resampled, level-set, with the travel delay
    azimuth: float | AzimuthTrajectory
    distance_m: float = 1.6
    loop: bool = False                       # the signal repeats for ever (period its size)
    position: int = 0                        # next sample of ``signal`` to feed
    early_taps: int = 0
    filters: dict = field(default_factory=dict)   # name -> (key, ir (taps, 2))
    late: npt.NDArray[np.float64] | None = None
    late_out: npt.NDArray[np.float64] | None = None   # the whole signal through ``late``
    response: RoomResponse | None = None
    response_world_deg: float | None = None
    history: npt.NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))

    def world_azimuth_deg(self, t_s: float) -> float:
        """Return the source's world azimuth at ``t_s`` after its start."""
        value = self.azimuth(t_s) if callable(self.azimuth) else self.azimuth
        value = float(value)
        if not np.isfinite(value):
            raise ParameterError(f'source {self.ident}: azimuth at {t_s:.3f} s is not finite')
        return value

    @property
    def remaining_frames(self) -> int:
        """Return how many output frames the source still produces (signal + filter tails)."""
        if self.loop:
            return LOOP_FRAMES
        taps = max(self.early_taps, 0 if self.late is None else self.late.shape[0])
        return max(0, self.signal.size - self.position + taps - 1)


class StreamingRenderer:
    """
    Render world-fixed sources block by block for the head's current yaw.

    Parameters
    ----------
    head : HeadModel or None
        The head (None = the KEMAR).
    sample_rate_hz : int
        Output rate.
    room : RoomConfig or None
        None = free field.
    ego_noise_db_spl : float or None
        The fan ego noise level at the ears; None = no ego noise.
    rng : numpy.random.Generator
        Randomness (room tail, ego noise).
    distance_m : float
        Distance of the sources from the head centre (1.6 m as the paper's loudspeakers).

    """

    def __init__(self, head: HeadModel | None = None, *, sample_rate_hz: int = 16000,
                 room: RoomConfig | None = None, ego_noise_db_spl: float | None = None,
                 rng: np.random.Generator, distance_m: float = 1.6) -> None:
        self.head = load_head('kemar') if head is None else head
        if not isinstance(self.head, HeadModel):
            raise ParameterError(f'head must be a HeadModel, got {type(self.head).__name__}')
        if room is not None and not isinstance(room, RoomConfig):
            raise ParameterError(f'room must be a RoomConfig or None, got {type(room).__name__}')
        if not isinstance(rng, np.random.Generator):
            raise ParameterError(f'rng must be a numpy Generator, got {type(rng).__name__}')
        self.sample_rate_hz = validate_sample_rate(sample_rate_hz)
        self.room = room
        self.distance_m = validate_distance(distance_m)
        self._rng = rng
        self._noise = (None if ego_noise_db_spl is None else
                       FanNoise(sample_rate_hz=self.sample_rate_hz,
                                level_db_spl=ego_noise_db_spl, rng=rng))
        self._sources: list[_Source] = []
        self._next_id = 0
        self.frames_rendered = 0
        self._taps = self.head.hrir(0.0, sample_rate_hz=self.sample_rate_hz).shape[0]

    @property
    def busy(self) -> bool:
        """Return True while a source still sounds (its signal or its reverberation)."""
        return any(source.remaining_frames > 0 for source in self._sources if not source.loop)

    @property
    def time_s(self) -> float:
        """Return the time rendered so far (s)."""
        return self.frames_rendered / self.sample_rate_hz

    def play(self, mono: npt.ArrayLike, *, source_rate_hz: int,
             world_azimuth_deg: float | AzimuthTrajectory, speech_db_spl: float = 60.0,
             distance_m: float | None = None, loop: bool = False) -> int:
        """
        Start a source now; return its id (for ``stop``).

        Parameters
        ----------
        mono : numpy.ndarray
            ``(frames,)`` source signal at ``source_rate_hz``.
        source_rate_hz : int
            Its rate.
        world_azimuth_deg : float or callable
            Its direction in the world (robot base) frame, REP 103 degrees; or a function of
            the time since the start (s) for a moving talker.
        speech_db_spl : float
            Active level at the head position (``binaural_ssl.lab.sim.render``).
        distance_m : float or None
            Its distance from the head centre; None = the renderer's ``distance_m``.
        loop : bool
            Repeat the signal for ever (a steady noise; the signal must wrap around
            seamlessly). A looping source is not counted in ``busy``.

        """
        signal = validate_mono(mono)
        source_rate = validate_sample_rate(source_rate_hz)
        level = validate_speech_level(speech_db_spl)
        signal = resample(signal, from_rate_hz=source_rate, to_rate_hz=self.sample_rate_hz)
        signal = scale_to_db_spl(signal, level, sample_rate_hz=self.sample_rate_hz)
        distance = self.distance_m if distance_m is None else validate_distance(distance_m)
        source = _Source(self._next_id, signal.astype(np.float64), world_azimuth_deg,
                         distance_m=distance, loop=bool(loop))
        world = source.world_azimuth_deg(0.0)
        if self.room is None:
            delay = int(round(distance / SPEED_OF_SOUND_M_S * self.sample_rate_hz))
            source.signal = (np.roll(source.signal, delay) if source.loop else
                             np.concatenate([np.zeros(delay), source.signal]))
            source.early_taps = self._taps
        else:
            self._update_response(source, world)
            source.late = self._late_filter(source.response)
            # The tail filter never changes: filter the whole signal once, now.
            source.late_out = scipy.signal.fftconvolve(source.signal[:, None], source.late,
                                                       axes=0)
            if source.loop:              # circular: the tail of one period falls on the next
                period = source.signal.size
                folded = np.zeros((period, 2))
                for start in range(0, source.late_out.shape[0], period):
                    part = source.late_out[start:start + period]
                    folded[:part.shape[0]] += part
                source.late_out = folded
        self._next_id += 1
        self._sources.append(source)
        return source.ident

    def stop(self, ident: int | None = None) -> None:
        """Stop one source (by id) or all sources at once, without their reverberation."""
        self._sources = [s for s in self._sources if ident is not None and s.ident != ident]

    def _update_response(self, source: _Source, world_deg: float) -> None:
        source.response = room_response(self.room, world_azimuth_deg=world_deg,
                                        distance_m=source.distance_m,
                                        sample_rate_hz=self.sample_rate_hz, rng=self._rng)
        source.response_world_deg = world_deg
        source.early_taps = source.response.early_length + self._taps - 1

    def _late_filter(self, response: RoomResponse) -> npt.NDArray[np.float64]:
        """Return the head-fixed binaural tail, starting at time 0 of the response."""
        return response.tail_binaural(self.head, head_yaw_deg=0.0)

    def _direct_filter(self, source: _Source, relative_deg: float) -> tuple:
        """Return ``(key, ir)`` of the direct sound at the exact head-relative azimuth."""
        key = round(relative_deg / YAW_RESOLUTION_DEG)
        old = source.filters.get('direct')
        if old is not None and old[0] == key:
            return old
        hrir = np.asarray(self.head.hrir(relative_deg, sample_rate_hz=self.sample_rate_hz),
                          dtype=np.float64)
        if source.response is None:
            return key, hrir                  # free field: the delay is in the signal
        delay = int(source.response.delays[0])
        ir = np.zeros((delay + hrir.shape[0], 2))
        ir[delay:] = source.response.amplitudes[0] * hrir
        return key, ir

    def _reflection_filter(self, source: _Source, world_deg: float, yaw_deg: float) -> tuple:
        """Return ``(key, ir)`` of the early reflections for the yaw (rounded to a step)."""
        if abs(wrap_deg(world_deg - source.response_world_deg)) >= MOVE_RESOLUTION_DEG:
            self._update_response(source, world_deg)
        yaw = round(yaw_deg / REFLECTION_YAW_STEP_DEG) * REFLECTION_YAW_STEP_DEG
        key = (yaw, source.response_world_deg)
        old = source.filters.get('reflections')
        if old is not None and old[0] == key:
            return old
        return key, source.response.early(self.head, head_yaw_deg=yaw, include_direct=False)

    def render(self, n_frames: int, *, head_yaw_deg: float) -> npt.NDArray[np.float32]:
        """
        Render the next block for the head's current yaw.

        Parameters
        ----------
        n_frames : int
            Block length (>= 1).
        head_yaw_deg : float
            The neck yaw now (REP 103 deg, positive = head turned left).

        Returns
        -------
        numpy.ndarray
            ``(n_frames, 2)`` float32, channel 0 = left ear.

        """
        if int(n_frames) != n_frames or not 1 <= n_frames <= 10 * self.sample_rate_hz:
            raise ParameterError(f'n_frames must be a whole number between 1 and '
                                 f'{10 * self.sample_rate_hz}, got {n_frames}')
        yaw = float(head_yaw_deg)
        if not np.isfinite(yaw):
            raise ParameterError(f'head_yaw_deg must be finite, got {head_yaw_deg}')
        n = int(n_frames)
        out = np.zeros((n, 2))
        for source in list(self._sources):
            out += self._render_source(source, n, yaw)
            if source.remaining_frames <= 0:
                self._sources.remove(source)
        if self._noise is not None:
            out += self._noise.generate(n)
        self.frames_rendered += n
        return out.astype(np.float32)

    def _render_source(self, source: _Source, n: int, yaw: float) -> npt.NDArray[np.float64]:
        start_s = source.position / self.sample_rate_hz
        world = source.world_azimuth_deg(max(0.0, start_s + 0.5 * n / self.sample_rate_hz))
        relative = float(wrap_deg(world - yaw))
        wanted = {}
        if source.response is not None:
            wanted['reflections'] = self._reflection_filter(source, world, yaw)
        wanted['direct'] = self._direct_filter(source, relative)
        begin = source.position
        if source.loop:
            block = np.take(source.signal, np.arange(begin, begin + n), mode='wrap')
        else:
            block = source.signal[begin:begin + n]
        if block.size < n:
            block = np.concatenate([block, np.zeros(n - block.size)])
        source.position += n
        needed = max(ir.shape[0] for _, ir in (*wanted.values(), *source.filters.values())) - 1
        if source.history.size < needed:
            source.history = np.concatenate([np.zeros(needed - source.history.size),
                                             source.history])
        feed = np.concatenate([source.history, block])          # (needed + n,)
        source.history = feed[feed.size - needed:] if needed > 0 else np.zeros(0)

        def filtered(ir: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
            segment = feed[feed.size - n - ir.shape[0] + 1:]
            return scipy.signal.fftconvolve(segment[:, None], ir, mode='valid', axes=0)

        result = np.zeros((n, 2))
        ramp = None
        for name, (key, ir) in wanted.items():
            out = filtered(ir)
            old = source.filters.get(name)
            if old is not None and old[0] != key:
                previous = filtered(old[1])
                if ramp is None:
                    ramp = (0.5 - 0.5 * np.cos(np.pi * (np.arange(n) + 0.5) / n))[:, None]
                out = previous + (out - previous) * ramp
            result += out
        source.filters = wanted
        if source.late_out is not None and source.loop:
            result += np.take(source.late_out, np.arange(begin, begin + n), axis=0, mode='wrap')
        elif source.late_out is not None:
            late = source.late_out[begin:begin + n]
            result[:late.shape[0]] += late
        return result
