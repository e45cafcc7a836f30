"""
Time-varying scenes: talkers that change loudspeaker or move, pauses, a turning head.

A scene (YAML or a dict) lists utterances and a head yaw trajectory; ``render_scene`` renders
it block by block with ``StreamingRenderer``, always relative to where the head points, and
returns the audio with its ground truth. Example (``config/scenes/`` has more)::

    sample_rate_hz: 16000        # output rate
    seed: 7                      # randomness of the room tail and the fan noise
    room: {rt60_s: 0.3}          # null / absent = free field; also size_m, head_position_m
    ego_noise_db_spl: 60         # fan noise at the ears; null = none
    speech_db_spl: 60            # default level of the utterances
    distance_m: 1.6              # loudspeaker distance
    head: kemar                  # or a folder of wavs / a .sofa file
    head_yaw_deg: [[0, 0], [4, 0], [5, 45]]   # [t_s, yaw_deg] keyframes (linear), or a number
    tail_s: 1.0                  # silence after the last utterance (if no duration_s)
    utterances:
      - {text: pick up the red cup, voice: flite_kal, start_s: 0.5, azimuth_deg: 45}
      - {text: go to the kitchen, voice: flite_slt, pause_s: 1.0, loudspeaker: 3}
      - {text: follow me, voice: festival_slt_hts, azimuth_deg: 60, to_azimuth_deg: -30}
      - {wav: hello.wav, text: hello robot, azimuth_deg: -45}

Azimuths are *world* azimuths (REP 103 degrees relative to the robot base, i.e. neck yaw 0);
``loudspeaker: k`` is the paper's loudspeaker k of 13 at theta = 15 k deg, azimuth = theta - 90
(Sec. III-B). An utterance starts at ``start_s`` or ``pause_s`` (default 1.0 s) after the
previous one ends (the first at 0.5 s); with ``to_azimuth_deg`` the talker moves linearly
during it. ``text`` + ``voice`` take a shipped utterance or synthesize it (TTS cache); ``wav``
(relative to the YAML file) plays a recording (mixed to mono), with ``text`` (optional) as
its ground truth.
"""

from dataclasses import dataclass, field
import math
from pathlib import Path
from typing import Any

from binaural_ssl.angles import theta_to_azimuth_deg, wrap_deg
from binaural_ssl.audio import validate_sample_rate
from binaural_ssl.domain import normalize_sentence
from binaural_ssl.errors import AudioFormatError, AuditionError, DataFormatError, ParameterError
import numpy as np
import numpy.typing as npt

DEFAULT_PAUSE_S = 1.0
DEFAULT_FIRST_START_S = 0.5
BLOCK_FRAMES = 320
MAX_DURATION_S = 3600.0
_SCENE_KEYS = {'sample_rate_hz', 'seed', 'room', 'ego_noise_db_spl', 'speech_db_spl',
               'distance_m', 'head', 'head_yaw_deg', 'tail_s', 'duration_s', 'utterances',
               'name', 'description'}
_UTTERANCE_KEYS = {'text', 'voice', 'wav', 'start_s', 'pause_s', 'azimuth_deg',
                   'to_azimuth_deg', 'loudspeaker', 'speech_db_spl'}


@dataclass(frozen=True)
class SceneUtterance:
    """
    One utterance of a scene (validated).

    Attributes
    ----------
    text : str
        The sentence (ground truth; synthesized unless ``wav`` is given).
    voice : str or None
        TTS voice (None with ``wav``).
    wav : pathlib.Path or None
        A recording to play instead of TTS.
    start_s : float or None
        Start time; None = ``pause_s`` after the previous utterance ends.
    pause_s : float
        Pause before it when ``start_s`` is None.
    azimuth_deg : float
        World azimuth at its start (deg).
    to_azimuth_deg : float or None
        World azimuth at its end (a moving talker); None = it stays.
    speech_db_spl : float or None
        Its level; None = the scene's.

    """

    text: str
    voice: str | None
    wav: Path | None
    start_s: float | None
    pause_s: float
    azimuth_deg: float
    to_azimuth_deg: float | None = None
    speech_db_spl: float | None = None


@dataclass(frozen=True)
class Scene:
    """A validated scene (see the module docstring for the fields)."""

    utterances: tuple[SceneUtterance, ...]
    sample_rate_hz: int = 16000
    seed: int = 0
    room: Any = None
    ego_noise_db_spl: float | None = None
    speech_db_spl: float = 60.0
    distance_m: float = 1.6
    head: str = 'kemar'
    head_yaw_keyframes: tuple[tuple[float, float], ...] = ((0.0, 0.0),)
    tail_s: float = 1.0
    duration_s: float | None = None
    name: str = 'scene'

    def head_yaw_deg(self, t_s: float) -> float:
        """Return the head yaw (deg) at ``t_s``: linear between keyframes, held outside."""
        times = [k[0] for k in self.head_yaw_keyframes]
        yaws = [k[1] for k in self.head_yaw_keyframes]
        return float(np.interp(float(t_s), times, yaws))


@dataclass(frozen=True)
class Segment:
    """
    Ground truth of one utterance.

    Attributes
    ----------
    start_s, end_s : float
        When the talker speaks (s from the scene start).
    world_azimuth_deg : float
        Where the talker is at the start (world frame, deg).
    text : str
        The sentence.
    voice : str
        The voice (or ``wav:<file name>``).
    end_world_azimuth_deg : float
        Where the talker is at the end (differs for a moving talker).
    speech_db_spl : float
        Its level.

    """

    start_s: float
    end_s: float
    world_azimuth_deg: float
    text: str
    voice: str
    end_world_azimuth_deg: float
    speech_db_spl: float

    def world_azimuth_at(self, t_s: float) -> float:
        """Return the talker's world azimuth at ``t_s`` (linear while moving)."""
        span = self.end_s - self.start_s
        fraction = 0.0 if span <= 0 else min(max((t_s - self.start_s) / span, 0.0), 1.0)
        delta = float(wrap_deg(self.end_world_azimuth_deg - self.world_azimuth_deg))
        return float(wrap_deg(self.world_azimuth_deg + fraction * delta))

    def to_dict(self) -> dict:
        """Return the segment as JSON-ready dict."""
        return {'start_s': round(self.start_s, 4), 'end_s': round(self.end_s, 4),
                'world_azimuth_deg': self.world_azimuth_deg,
                'end_world_azimuth_deg': self.end_world_azimuth_deg,
                'text': self.text, 'voice': self.voice, 'speech_db_spl': self.speech_db_spl}


@dataclass
class RenderedScene:
    """
    A rendered scene: the ear signals and their ground truth.

    Attributes
    ----------
    audio : numpy.ndarray
        ``(frames, 2)`` float32, channel 0 = left ear.
    sample_rate_hz : int
        Its rate.
    segments : list of Segment
        The utterances, by start time.
    scene : Scene
        What was rendered (its head yaw trajectory is ``head_yaw_deg``).

    """

    audio: npt.NDArray[np.float32]
    sample_rate_hz: int
    segments: list[Segment]
    scene: Scene = field(repr=False)

    @property
    def duration_s(self) -> float:
        """Return the length of the audio (s)."""
        return self.audio.shape[0] / self.sample_rate_hz

    def head_yaw_deg(self, t_s: float) -> float:
        """Return the head yaw (deg) at ``t_s``."""
        return self.scene.head_yaw_deg(t_s)

    def active_segment(self, t_s: float) -> Segment | None:
        """Return the utterance spoken at ``t_s`` (the latest started one), or None."""
        active = [s for s in self.segments if s.start_s <= t_s < s.end_s]
        return active[-1] if active else None

    def ground_truth(self, *, step_s: float = 0.1) -> dict:
        """
        Return the ground truth as a JSON-ready dict.

        Keys: ``sample_rate_hz``, ``duration_s``, ``segments`` (``Segment.to_dict``) and
        ``timeline``, sampled every ``step_s``: ``t_s``, ``head_yaw_deg``, ``active``,
        ``world_azimuth_deg`` and ``head_relative_azimuth_deg`` of the talker (None when
        nobody speaks), ``text``.
        """
        timeline = []
        for t_s in np.arange(0.0, self.duration_s + 1e-9, step_s):
            t_s = float(t_s)
            yaw = self.head_yaw_deg(t_s)
            segment = self.active_segment(t_s)
            world = None if segment is None else segment.world_azimuth_at(t_s)
            timeline.append({
                't_s': round(t_s, 4), 'head_yaw_deg': round(yaw, 4),
                'active': segment is not None,
                'world_azimuth_deg': None if world is None else round(world, 4),
                'head_relative_azimuth_deg': (None if world is None else
                                              round(float(wrap_deg(world - yaw)), 4)),
                'text': None if segment is None else segment.text})
        return {'sample_rate_hz': self.sample_rate_hz, 'duration_s': round(self.duration_s, 4),
                'frames': int(self.audio.shape[0]), 'scene': self.scene.name,
                'angle_convention': 'REP 103 degrees: 0 = ahead, positive = left; '
                                    'world = head_relative + head_yaw',
                'segments': [s.to_dict() for s in self.segments], 'timeline': timeline}


def _where(source: str, key: str) -> str:
    return f'{source}: {key}'


def _number(value: Any, where: str, low: float, high: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise DataFormatError(f'{where} must be a number, got {value!r}')
    value = float(value)
    if not math.isfinite(value) or not low <= value <= high:
        raise ParameterError(f'{where} must be between {low:g} and {high:g}, got {value:g}')
    return value


def _optional_number(value: Any, where: str, low: float, high: float) -> float | None:
    return None if value is None else _number(value, where, low, high)


def _keyframes(value: Any, where: str) -> tuple[tuple[float, float], ...]:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return ((0.0, _number(value, where, -180.0, 180.0)),)
    if not isinstance(value, (list, tuple)) or not value:
        raise DataFormatError(f'{where} must be a number or a list of [t_s, yaw_deg] pairs, '
                              f'got {value!r}')
    frames = []
    for i, item in enumerate(value):
        if isinstance(item, dict):
            item = [item.get('t_s'), item.get('yaw_deg')]
        if not isinstance(item, (list, tuple)) or len(item) != 2:
            raise DataFormatError(f'{where}[{i}] must be [t_s, yaw_deg], got {item!r}')
        t_s = _number(item[0], f'{where}[{i}] t_s', 0.0, MAX_DURATION_S)
        yaw = _number(item[1], f'{where}[{i}] yaw_deg', -180.0, 180.0)
        if frames and t_s <= frames[-1][0]:
            raise DataFormatError(f'{where}: keyframe times must increase, got {t_s:g} after '
                                  f'{frames[-1][0]:g}')
        frames.append((t_s, yaw))
    return tuple(frames)


def _room(value: Any, where: str):
    if value is None or value is False:
        return None
    from binaural_ssl.lab.sim.room import RoomConfig

    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return RoomConfig(rt60_s=float(value))
    if not isinstance(value, dict):
        raise DataFormatError(f'{where} must be a mapping (rt60_s, size_m, ...) or null, '
                              f'got {value!r}')
    allowed = {'rt60_s', 'size_m', 'head_position_m', 'early_s', 'n_tail_directions'}
    unknown = sorted(set(value) - allowed)
    if unknown:
        raise DataFormatError(f'{where}: unknown key(s) {", ".join(map(str, unknown))}; '
                              f'allowed: {", ".join(sorted(allowed))}')
    try:
        return RoomConfig(**value)
    except ParameterError as exc:
        raise ParameterError(f'{where}: {exc}') from None


def _utterance(item: Any, where: str, base: Path | None) -> SceneUtterance:
    from binaural_ssl.lab.sim.tts import validate_voice

    if not isinstance(item, dict):
        raise DataFormatError(f'{where} must be a mapping, got {item!r}')
    unknown = sorted(set(item) - _UTTERANCE_KEYS)
    if unknown:
        raise DataFormatError(f'{where}: unknown key(s) {", ".join(map(str, unknown))}; '
                              f'allowed: {", ".join(sorted(_UTTERANCE_KEYS))}')
    text = item.get('text')
    wav = item.get('wav')
    if wav is not None and text is None:
        text = ''        # a recording without a transcript
    elif not isinstance(text, str) or not normalize_sentence(text):
        raise DataFormatError(f'{where}.text must be a sentence, got {text!r}')
    voice = item.get('voice')
    if wav is not None:
        wav = Path(str(wav))
        if not wav.is_absolute() and base is not None:
            wav = base / wav
        if not wav.is_file():
            raise DataFormatError(f'{where}.wav: no such file {wav}')
    else:
        if voice is None:
            raise DataFormatError(f'{where} needs a voice (or a wav)')
        try:
            validate_voice(voice)
        except ParameterError as exc:
            raise ParameterError(f'{where}.voice: {exc}') from None
    has_azimuth = 'azimuth_deg' in item
    has_speaker = 'loudspeaker' in item
    if has_azimuth == has_speaker:
        raise DataFormatError(f'{where} needs exactly one of azimuth_deg or loudspeaker')
    if has_speaker:
        speaker = item['loudspeaker']
        if isinstance(speaker, bool) or not isinstance(speaker, int) or not 0 <= speaker <= 12:
            raise ParameterError(f'{where}.loudspeaker must be a whole number between 0 and '
                                 f'12, got {speaker!r}')
        azimuth = float(theta_to_azimuth_deg(15.0 * speaker))
    else:
        azimuth = _number(item['azimuth_deg'], f'{where}.azimuth_deg', -180.0, 180.0)
    return SceneUtterance(
        text=normalize_sentence(text), voice=None if wav is not None else str(voice), wav=wav,
        start_s=_optional_number(item.get('start_s'), f'{where}.start_s', 0.0, MAX_DURATION_S),
        pause_s=_number(item.get('pause_s', DEFAULT_PAUSE_S), f'{where}.pause_s', 0.0, 600.0),
        azimuth_deg=azimuth,
        to_azimuth_deg=_optional_number(item.get('to_azimuth_deg'), f'{where}.to_azimuth_deg',
                                        -180.0, 180.0),
        speech_db_spl=_optional_number(item.get('speech_db_spl'), f'{where}.speech_db_spl',
                                       20.0, 100.0))


def load_scene(path_or_dict: str | Path | dict) -> Scene:
    """
    Read and validate a scene from a YAML file or a dict.

    Raises ``DataFormatError`` (structure) or ``ParameterError`` (a value out of range), with
    the file and the key in the message.
    """
    if isinstance(path_or_dict, Scene):
        return path_or_dict
    base: Path | None = None
    if isinstance(path_or_dict, dict):
        data, source = path_or_dict, 'scene'
    else:
        import yaml

        path = Path(path_or_dict)
        source = str(path)
        if not path.is_file():
            raise DataFormatError(f'{path}: no such scene file')
        try:
            data = yaml.safe_load(path.read_text(encoding='utf-8'))
        except (yaml.YAMLError, UnicodeDecodeError) as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise DataFormatError(f'{path}: not valid YAML ({first})') from None
        base = path.resolve().parent
    if not isinstance(data, dict):
        raise DataFormatError(f'{source}: a scene must be a mapping, got {type(data).__name__}')
    unknown = sorted(set(map(str, data)) - _SCENE_KEYS)
    if unknown:
        raise DataFormatError(f'{source}: unknown key(s) {", ".join(unknown)}; allowed: '
                              f'{", ".join(sorted(_SCENE_KEYS))}')
    items = data.get('utterances')
    if not isinstance(items, list) or not items:
        raise DataFormatError(f'{source}: utterances must be a non-empty list')
    try:
        rate = validate_sample_rate(data.get('sample_rate_hz', 16000))
    except ParameterError as exc:
        raise ParameterError(f'{source}: sample_rate_hz: {exc}') from None
    seed = data.get('seed', 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise DataFormatError(f'{source}: seed must be a whole number >= 0, got {seed!r}')
    head = data.get('head', 'kemar')
    if not isinstance(head, str):
        raise DataFormatError(f'{source}: head must be a name or a path, got {head!r}')
    if head.lower() != 'kemar' and base is not None and not Path(head).is_absolute():
        head = str(base / head)
    return Scene(
        utterances=tuple(_utterance(item, _where(source, f'utterances[{i}]'), base)
                         for i, item in enumerate(items)),
        sample_rate_hz=rate, seed=seed, room=_room(data.get('room'), _where(source, 'room')),
        ego_noise_db_spl=_optional_number(data.get('ego_noise_db_spl'),
                                          _where(source, 'ego_noise_db_spl'), 0.0, 110.0),
        speech_db_spl=_number(data.get('speech_db_spl', 60.0), _where(source, 'speech_db_spl'),
                              20.0, 100.0),
        distance_m=_number(data.get('distance_m', 1.6), _where(source, 'distance_m'), 0.3, 20.0),
        head=head,
        head_yaw_keyframes=_keyframes(data.get('head_yaw_deg', 0.0),
                                      _where(source, 'head_yaw_deg')),
        tail_s=_number(data.get('tail_s', 1.0), _where(source, 'tail_s'), 0.0, 60.0),
        duration_s=_optional_number(data.get('duration_s'), _where(source, 'duration_s'), 0.1,
                                    MAX_DURATION_S),
        name=str(data.get('name', Path(source).stem if base is not None else 'scene')))


def _utterance_audio(utterance: SceneUtterance) -> tuple[npt.NDArray[np.float32], int]:
    if utterance.wav is None:
        from binaural_ssl.lab.sim.tts import find_audio

        return find_audio(utterance.text, voice=utterance.voice)
    import soundfile

    try:
        data, rate = soundfile.read(str(utterance.wav), dtype='float32', always_2d=True)
    except (RuntimeError, soundfile.LibsndfileError) as exc:
        raise AudioFormatError(f'{utterance.wav}: not a readable audio file ({exc})') from None
    if data.shape[0] == 0:
        raise AudioFormatError(f'{utterance.wav}: the file holds no audio (0 frames)')
    return np.ascontiguousarray(data.mean(axis=1)), int(rate)


def render_scene(scene: Scene | str | Path | dict) -> RenderedScene:
    """
    Render a scene relative to its head yaw trajectory.

    Returns
    -------
    RenderedScene
        ``audio (frames, 2)`` float32, ``sample_rate_hz``, ``segments`` (ground truth) and
        ``head_yaw_deg(t_s)``.

    """
    from binaural_ssl.lab.sim.head import load_head
    from binaural_ssl.lab.sim.streaming import StreamingRenderer

    scene = load_scene(scene)
    rate = scene.sample_rate_hz
    sources = []
    segments = []
    previous_end = None
    for i, utterance in enumerate(scene.utterances):
        try:
            mono, mono_rate = _utterance_audio(utterance)
        except AuditionError as exc:
            raise type(exc)(f'utterance {i} ({utterance.text!r}): {exc}') from None
        duration = mono.size / mono_rate
        if utterance.start_s is not None:
            start = utterance.start_s
        elif previous_end is None:
            start = DEFAULT_FIRST_START_S
        else:
            start = previous_end + utterance.pause_s
        end = start + duration
        previous_end = end
        level = scene.speech_db_spl if utterance.speech_db_spl is None else \
            utterance.speech_db_spl
        end_azimuth = utterance.azimuth_deg if utterance.to_azimuth_deg is None else \
            utterance.to_azimuth_deg
        segment = Segment(start, end, utterance.azimuth_deg, utterance.text,
                          utterance.voice or f'wav:{utterance.wav.name}', end_azimuth, level)
        segments.append(segment)
        sources.append((int(round(start * rate)), mono, mono_rate, segment))
    last_end = max(s.end_s for s in segments)
    duration_s = scene.duration_s if scene.duration_s is not None else last_end + scene.tail_s
    total = int(round(duration_s * rate))
    renderer = StreamingRenderer(load_head(scene.head), sample_rate_hz=rate, room=scene.room,
                                 ego_noise_db_spl=scene.ego_noise_db_spl,
                                 rng=np.random.default_rng(scene.seed),
                                 distance_m=scene.distance_m)
    audio = np.zeros((total, 2), dtype=np.float32)
    pending = sorted(sources, key=lambda s: s[0])
    frame = 0
    while frame < total:
        while pending and pending[0][0] <= frame:
            _, mono, mono_rate, segment = pending.pop(0)
            azimuth = segment.world_azimuth_deg if segment.end_world_azimuth_deg == \
                segment.world_azimuth_deg else _moving(segment)
            renderer.play(mono, source_rate_hz=mono_rate, world_azimuth_deg=azimuth,
                          speech_db_spl=segment.speech_db_spl)
        stop = min(total, frame + BLOCK_FRAMES)
        if pending:
            stop = min(stop, max(pending[0][0], frame + 1))
        centre_s = 0.5 * (frame + stop) / rate
        audio[frame:stop] = renderer.render(stop - frame,
                                            head_yaw_deg=scene.head_yaw_deg(centre_s))
        frame = stop
    kept = [s for s in sorted(segments, key=lambda s: s.start_s) if s.start_s < duration_s]
    return RenderedScene(audio, rate, kept, scene)


def _moving(segment: Segment):
    """Return the world azimuth of a moving talker as a function of its own time."""
    span = max(segment.end_s - segment.start_s, 1e-9)
    delta = float(wrap_deg(segment.end_world_azimuth_deg - segment.world_azimuth_deg))

    def azimuth(t_s: float) -> float:
        return segment.world_azimuth_deg + delta * min(max(t_s / span, 0.0), 1.0)

    return azimuth
