"""
A reverberant room around the head: early reflections from their own directions, diffuse tail.

The paper's VR lab is a damped room with a reverberation time of 0.25-0.5 s (Sec. III-B).
A binaural room impulse response (BRIR) is built in three parts:

1. the direct sound: the head's HRIR for the source direction, delayed by the travel time;
2. early reflections: pyroomacoustics' image-source model of a shoebox room, up to
   ``early_s`` after the direct sound, each image rendered through the HRIR of its own
   (horizontal) direction as seen from the head, delayed and attenuated (1/r and wall
   reflection coefficients);
3. a late tail: exponentially decaying noise (60 dB in ``rt60_s``) arriving from
   ``n_tail_directions`` random horizontal directions (one in each equal sector) through
   their HRIRs (so the tail is diffuse, with a head-shaped interaural coherence), its level
   continuing the energy of the image sources at the joint.

The wall absorption is chosen with Eyring's formula, ``alpha = 1 - exp(-0.161 V / (S T60))``,
which the image-source decay of a shoebox follows more closely than Sabine's, so the early part
and the tail decay at about the same rate.

Level: the BRIR is scaled so that the same room heard by an omnidirectional microphone at the
head centre (head absent) has unit energy, adding the energies of the direct sound, the
reflections and the tail: a source of L dB SPL then measures about L dB SPL there (direct plus
reverberant sound), as a sound level meter in the lab would.

Room frame: x forward from the robot base (neck yaw 0), y to its left, z up. The head faces
``head_yaw_deg`` (REP 103, counter-clockwise) and a source at head-relative azimuth ``a`` sits
at world azimuth ``a + head_yaw_deg``.
"""

from dataclasses import dataclass
from functools import lru_cache

from binaural_ssl.audio import validate_sample_rate
from binaural_ssl.errors import AudioFormatError, ParameterError
from binaural_ssl.lab.sim.head import HeadModel, SPEED_OF_SOUND_M_S, validate_distance
import numpy as np
import numpy.typing as npt
import scipy.signal

_MIN_CLEARANCE_M = 0.1


def _triple(value, name: str) -> tuple[float, float, float]:
    try:
        triple = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ParameterError(f'{name} must be three numbers (x, y, z) in m, got {value!r}') \
            from None
    if len(triple) != 3 or not all(np.isfinite(triple)):
        raise ParameterError(f'{name} must be three finite numbers (x, y, z) in m, '
                             f'got {value!r}')
    return triple


@dataclass(frozen=True)
class RoomConfig:
    """
    A shoebox room with a reverberation time.

    Attributes
    ----------
    rt60_s : float
        Reverberation time (0.1..2.0 s; the paper's lab has 0.25-0.5 s).
    size_m : tuple of float
        Room dimensions (x, y, z), each 2..50 m.
    head_position_m : tuple of float or None
        Centre of the head; None = slightly off the room's centre at 1.2 m height (a head
        exactly in the centre would get pairs of coincident reflections).
    early_s : float
        Image sources are used up to this time after the direct sound (0.01..0.2 s); the
        diffuse tail takes over from there.
    n_tail_directions : int
        Number of directions the diffuse tail arrives from (4..256).

    """

    rt60_s: float = 0.3
    size_m: tuple[float, float, float] = (6.0, 5.0, 3.0)
    head_position_m: tuple[float, float, float] | None = None
    early_s: float = 0.05
    n_tail_directions: int = 32

    def __post_init__(self) -> None:
        """Validate every field (and normalise the sequences to tuples)."""
        try:
            rt60 = float(self.rt60_s)
        except (TypeError, ValueError):
            raise ParameterError(f'rt60_s must be a number of seconds, got {self.rt60_s!r}') \
                from None
        if not 0.1 <= rt60 <= 2.0:
            raise ParameterError(f'rt60_s must be between 0.1 and 2.0 s, got {self.rt60_s}')
        size = _triple(self.size_m, 'size_m')
        if not all(2.0 <= s <= 50.0 for s in size):
            raise ParameterError(f'each room dimension must be between 2 and 50 m, got {size}')
        object.__setattr__(self, 'size_m', size)
        if self.head_position_m is not None:
            head = _triple(self.head_position_m, 'head_position_m')
            if not all(0.2 <= h <= s - 0.2 for h, s in zip(head, size)):
                raise ParameterError(
                    f'head_position_m must be inside the room {size} at least 0.2 m from '
                    f'the walls, got {head}')
            object.__setattr__(self, 'head_position_m', head)
        if not 0.01 <= float(self.early_s) <= 0.2:
            raise ParameterError(f'early_s must be between 0.01 and 0.2 s, got {self.early_s}')
        if not 4 <= int(self.n_tail_directions) <= 256:
            raise ParameterError(f'n_tail_directions must be between 4 and 256, '
                                 f'got {self.n_tail_directions}')
        # Eyring absorption must stay below 1: very short RT60s in big rooms are impossible.
        if self.absorption >= 0.99:
            raise ParameterError(
                f'rt60_s {rt60} s is too short for a {size} m room (walls would absorb '
                f'{self.absorption:.3f} of the energy; at most 0.99)')

    @property
    def head_m(self) -> tuple[float, float, float]:
        """Return the head centre used (the given one or the default)."""
        if self.head_position_m is not None:
            return self.head_position_m
        x, y, z = self.size_m
        return (0.47 * x, 0.53 * y, min(1.2, z - 0.3))

    @property
    def absorption(self) -> float:
        """Return the walls' energy absorption coefficient (Eyring's formula)."""
        x, y, z = (float(v) for v in self.size_m)
        volume = x * y * z
        surface = 2.0 * (x * y + y * z + x * z)
        return float(1.0 - np.exp(-0.161 * volume / (surface * float(self.rt60_s))))


@lru_cache(maxsize=256)
def _image_sources(room: RoomConfig, source: tuple[float, float, float],
                   max_time_s: float) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """
    Return ``(image positions (3, N), amplitudes (N,))`` of images arriving before a time.

    Amplitudes are the products of the walls' reflection coefficients (no 1/r yet).
    """
    import pyroomacoustics as pra

    head = np.asarray(room.head_m)
    reach_m = max_time_s * SPEED_OF_SOUND_M_S
    max_order = int(min(40, np.ceil(reach_m / min(room.size_m)) + 1))
    shoebox = pra.ShoeBox(list(room.size_m), fs=16000,
                          materials=pra.Material(room.absorption), max_order=max_order,
                          air_absorption=False)
    shoebox.add_source(list(source))
    shoebox.add_microphone(head)
    shoebox.image_source_model()
    src = shoebox.sources[0]
    images = np.asarray(src.images, dtype=np.float64)
    damping = np.asarray(src.damping, dtype=np.float64).mean(axis=0)
    distances = np.linalg.norm(images - head[:, None], axis=0)
    keep = distances <= reach_m
    return images[:, keep], damping[keep]


def _source_position(room: RoomConfig, azimuth_world_deg: float,
                     distance_m: float) -> tuple[float, float, float]:
    head = np.asarray(room.head_m)
    angle = np.radians(azimuth_world_deg)
    position = head + distance_m * np.array([np.cos(angle), np.sin(angle), 0.0])
    size = np.asarray(room.size_m)
    if np.any(position < _MIN_CLEARANCE_M) or np.any(position > size - _MIN_CLEARANCE_M):
        raise ParameterError(
            f'a source {distance_m} m away at world azimuth {azimuth_world_deg:.1f} deg falls '
            f'outside the room {tuple(size)} m (head at {tuple(np.round(head, 2))})')
    return tuple(float(v) for v in position)


@dataclass(frozen=True)
class RoomResponse:
    """
    A source in a room before the head: the arrivals at the head centre and the diffuse tail.

    Built by ``room_response``; ``early`` and ``tail`` render it through a head for any head
    yaw, so a renderer can follow a turning head without recomputing the room. All
    amplitudes already carry the level scaling (module docstring).

    Attributes
    ----------
    sample_rate_hz : int
        Rate of the delays and of the tail.
    length : int
        Length of the room response without the head (samples).
    delays : numpy.ndarray
        ``(N,)`` arrival times (samples) of the direct sound (index 0) and the reflections.
    amplitudes : numpy.ndarray
        ``(N,)`` their pressure amplitudes.
    world_azimuths_deg : numpy.ndarray
        ``(N,)`` their horizontal directions in the room frame.
    tail : numpy.ndarray
        ``(directions, length)`` the late tail, one decaying noise per direction.
    tail_world_azimuths_deg : numpy.ndarray
        ``(directions,)`` the tail's directions in the room frame.

    """

    sample_rate_hz: int
    length: int
    delays: npt.NDArray[np.int64]
    amplitudes: npt.NDArray[np.float64]
    world_azimuths_deg: npt.NDArray[np.float64]
    tail: npt.NDArray[np.float64]
    tail_world_azimuths_deg: npt.NDArray[np.float64]

    @property
    def early_length(self) -> int:
        """Return the number of samples up to the last early arrival (plus one)."""
        return int(self.delays.max()) + 1

    def early(self, head: HeadModel, *, head_yaw_deg: float = 0.0, include_direct: bool = True,
              direct_azimuth_deg: float | None = None,
              azimuth_step_deg: float = 1.0) -> npt.NDArray[np.float64]:
        """
        Render the direct sound and the early reflections, ``(early_length + taps - 1, 2)``.

        Reflection directions are rounded to ``azimuth_step_deg``; the direct sound uses
        ``direct_azimuth_deg`` (head-relative) when given, else its exact direction.
        """
        rate = self.sample_rate_hz
        relative = self.world_azimuths_deg - float(head_yaw_deg)
        rounded = np.round(relative / azimuth_step_deg) * azimuth_step_deg
        taps = head.hrir(0.0, sample_rate_hz=rate).shape[0]
        out = np.zeros((self.early_length + taps - 1, 2))
        if include_direct:
            azimuth = relative[0] if direct_azimuth_deg is None else direct_azimuth_deg
            start = int(self.delays[0])
            out[start:start + taps] += self.amplitudes[0] * head.hrir(float(azimuth),
                                                                      sample_rate_hz=rate)
        if self.delays.size > 1:
            # One HRIR per distinct direction, then one delayed, scaled copy per reflection.
            directions, which = np.unique(rounded[1:], return_inverse=True)
            bank = np.stack([head.hrir(float(a), sample_rate_hz=rate) for a in directions])
            for start, amplitude, k in zip(self.delays[1:], self.amplitudes[1:], which):
                out[start:start + taps] += amplitude * bank[k]
        return out

    def tail_binaural(self, head: HeadModel, *, head_yaw_deg: float = 0.0,
                      azimuth_step_deg: float = 1.0) -> npt.NDArray[np.float64]:
        """Render the diffuse tail through the head, ``(length + taps - 1, 2)``."""
        rate = self.sample_rate_hz
        taps = head.hrir(0.0, sample_rate_hz=rate).shape[0]
        out = np.zeros((self.length + taps - 1, 2))
        for noise, world in zip(self.tail, self.tail_world_azimuths_deg):
            direction = np.round((world - head_yaw_deg) / azimuth_step_deg) * azimuth_step_deg
            response = head.hrir(float(direction), sample_rate_hz=rate).astype(np.float64)
            out += scipy.signal.fftconvolve(noise[:, None], response, axes=0)
        return out


def room_response(room: RoomConfig, *, world_azimuth_deg: float, distance_m: float = 1.6,
                  sample_rate_hz: int, rng: np.random.Generator) -> RoomResponse:
    """
    Compute the arrivals of a source at the head centre: image sources and a diffuse tail.

    Parameters
    ----------
    room : RoomConfig
        The room.
    world_azimuth_deg : float
        Direction of the source from the head centre in the room frame (deg).
    distance_m : float
        Its distance.
    sample_rate_hz : int
        Rate of the response.
    rng : numpy.random.Generator
        Randomness of the tail.

    Returns
    -------
    RoomResponse
        Scaled so that the omnidirectional energy is 1 (module docstring).

    """
    rate = validate_sample_rate(sample_rate_hz)
    distance = validate_distance(distance_m)
    if not isinstance(room, RoomConfig):
        raise ParameterError(f'room must be a RoomConfig, got {type(room).__name__}')
    if not isinstance(rng, np.random.Generator):
        raise ParameterError(f'rng must be a numpy Generator, got {type(rng).__name__}')
    world = float(world_azimuth_deg)
    if not np.isfinite(world):
        raise ParameterError(f'azimuth must be finite, got {world_azimuth_deg}')
    source = _source_position(room, world, distance)
    direct_s = distance / SPEED_OF_SOUND_M_S
    early_end_s = direct_s + float(room.early_s)
    images, damping = _image_sources(room, source, early_end_s)
    head_m = np.asarray(room.head_m)
    vectors = images - head_m[:, None]
    distances = np.linalg.norm(vectors, axis=0)
    order = np.argsort(distances, kind='stable')          # the direct sound first
    vectors, distances, damping = vectors[:, order], distances[order], damping[order]
    world_az = np.degrees(np.arctan2(vectors[1], vectors[0]))
    world_az[0] = world
    amplitudes = damping / distances                       # omni pressure, 1/r law
    delays = np.round(distances / SPEED_OF_SOUND_M_S * rate).astype(np.int64)
    length = int(np.ceil((direct_s + 1.2 * float(room.rt60_s)) * rate))
    # Energies add (statistical room acoustics): the omni energy is the sum of squares.
    omni_energy = float(np.sum(amplitudes ** 2))

    # Late tail (3.): continue the image sources' energy with an exponential decay.
    decay = 3.0 * np.log(10.0) / float(room.rt60_s)            # amplitude: -60 dB in RT60
    t = np.arange(length) / rate
    envelope = np.exp(-decay * (t - early_end_s))
    window = (t >= early_end_s - 0.02) & (t < early_end_s)
    late_images = (delays / rate >= early_end_s - 0.02) & (delays / rate < early_end_s)
    image_energy = float(np.sum(amplitudes[late_images] ** 2))
    tail_gain = np.sqrt(image_energy / np.sum(envelope[window] ** 2)) if image_energy > 0 else 0
    fade = np.clip((t - early_end_s) / 0.005 + 1.0, 0.0, 1.0)
    n_dirs = int(room.n_tail_directions)
    # Stratified directions (one per sector of 360/n deg), so the tail has no side bias.
    tail_dirs = (np.arange(n_dirs) + rng.uniform(0.0, 1.0, n_dirs)) * (360.0 / n_dirs) - 180.0
    tail = rng.standard_normal((n_dirs, length)) * (tail_gain * envelope * fade / np.sqrt(n_dirs))
    omni_energy += float(np.sum(tail ** 2))
    scale = 1.0 / np.sqrt(omni_energy)
    return RoomResponse(rate, length, delays, amplitudes * scale, world_az, tail * scale,
                        tail_dirs)


def room_ir_parts(head: HeadModel, *, azimuth_deg: float, distance_m: float = 1.6,
                  room: RoomConfig, sample_rate_hz: int, rng: np.random.Generator,
                  head_yaw_deg: float = 0.0, azimuth_step_deg: float = 1.0
                  ) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
    """
    Return the two parts ``(direct, reverberant)`` of a BRIR, each ``(taps, 2)`` float32.

    Both share one length and the level scaling of ``binaural_room_ir`` (their sum is the
    BRIR). ``direct`` holds only the direct sound (the HRIR at ``azimuth_deg``, delayed);
    ``reverberant`` the reflections and the tail, whose directions are rounded to
    ``azimuth_step_deg``.
    """
    azimuth = float(azimuth_deg)
    yaw = float(head_yaw_deg)
    if not (np.isfinite(azimuth) and np.isfinite(yaw)):
        raise ParameterError(f'azimuth_deg and head_yaw_deg must be finite, got {azimuth_deg}, '
                             f'{head_yaw_deg}')
    response = room_response(room, world_azimuth_deg=azimuth + yaw, distance_m=distance_m,
                             sample_rate_hz=sample_rate_hz, rng=rng)
    rate = response.sample_rate_hz
    taps = head.hrir(azimuth, sample_rate_hz=rate).shape[0]
    length = response.length + taps - 1
    direct = np.zeros((length, 2))
    start = int(response.delays[0])
    direct[start:start + taps] = response.amplitudes[0] * head.hrir(azimuth, sample_rate_hz=rate)
    reverberant = response.tail_binaural(head, head_yaw_deg=yaw,
                                         azimuth_step_deg=azimuth_step_deg)
    early = response.early(head, head_yaw_deg=yaw, include_direct=False,
                           azimuth_step_deg=azimuth_step_deg)
    reverberant[:early.shape[0]] += early
    return direct.astype(np.float32), reverberant.astype(np.float32)


def binaural_room_ir(head: HeadModel, *, azimuth_deg: float, distance_m: float = 1.6,
                     room: RoomConfig, sample_rate_hz: int, rng: np.random.Generator,
                     head_yaw_deg: float = 0.0) -> npt.NDArray[np.float32]:
    """
    Return the binaural room impulse response of a source, ``(taps, 2)`` float32.

    Parameters
    ----------
    head : HeadModel
        The head.
    azimuth_deg : float
        Head-relative REP 103 azimuth of the source (deg).
    distance_m : float
        Source distance from the head centre.
    room : RoomConfig
        The room.
    sample_rate_hz : int
        Output rate.
    rng : numpy.random.Generator
        Randomness of the diffuse tail.
    head_yaw_deg : float
        Where the head faces in the room (see the module docstring).

    Returns
    -------
    numpy.ndarray
        ``(taps, 2)``, about ``distance / c + 1.2 rt60_s`` long; scaled so that its
        omnidirectional counterpart has unit energy (module docstring).

    """
    direct, reverberant = room_ir_parts(head, azimuth_deg=azimuth_deg, distance_m=distance_m,
                                        room=room, sample_rate_hz=sample_rate_hz, rng=rng,
                                        head_yaw_deg=head_yaw_deg)
    return direct + reverberant


def energy_decay_curve_db(ir: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Return the Schroeder backward-integrated energy decay of an IR, in dB re its total."""
    ir = np.asarray(ir, dtype=np.float64)
    energy = ir ** 2 if ir.ndim == 1 else np.sum(ir ** 2, axis=1)
    edc = np.cumsum(energy[::-1])[::-1]
    with np.errstate(divide='ignore'):
        return 10.0 * np.log10(edc / edc[0])


def measure_rt60_s(ir: npt.ArrayLike, *, sample_rate_hz: int) -> float:
    """
    Measure the reverberation time of an impulse response ``(taps,)`` or ``(taps, channels)``.

    Schroeder backward integration of the energy (summed over channels), a least-squares line
    through the decay from -5 to -25 dB (T20), extrapolated to 60 dB (ISO 3382-1).
    Raises ``AudioFormatError`` when the decay does not reach -25 dB.
    """
    rate = validate_sample_rate(sample_rate_hz)
    ir = np.asarray(ir, dtype=np.float64)
    if ir.ndim not in (1, 2) or ir.shape[0] < 16 or not np.all(np.isfinite(ir)):
        raise AudioFormatError(
            f'impulse response must be a finite (taps,) or (taps, channels) array with at '
            f'least 16 taps, got shape {ir.shape}')
    if not np.any(ir):
        raise AudioFormatError('impulse response is all zeros')
    edc = energy_decay_curve_db(ir)
    if edc[-1] > -25.0:
        raise AudioFormatError(
            f'impulse response decays only {-edc[-1]:.1f} dB; T20 needs at least 25 dB')
    fit = (edc <= -5.0) & (edc >= -25.0)
    t = np.arange(edc.size) / rate
    slope, _ = np.polyfit(t[fit], edc[fit], 1)
    return float(-60.0 / slope)
