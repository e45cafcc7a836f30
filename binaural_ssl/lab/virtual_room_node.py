"""
The virtual room: the paper's VR lab (Sec. III-B) in software, as ``/audio/stereo``.

Loudspeakers stand at world azimuths ``loudspeakers_deg`` (default the paper's 13, -90..+90 deg
in 15-degree steps, 1.6 m from the head). A talker reads a playlist of domain utterances: from
each loudspeaker of ``speaker_sequence`` in turn, ``utterances_per_speaker`` sentences with
``gap_s`` of silence between them (like the paper's compound sounds). The sound is rendered
binaurally by ``binaural_ssl.lab.sim.streaming.StreamingRenderer`` for the head's *current* yaw
(``neck_yaw`` in ``/joint_states``), with reverberation (``rt60_s``) and the fan's ego noise
(``ego_noise_db_spl``), and published in chunks of ``chunk_frames`` on a wall-clock timer
(``speed`` x real time). Ground truth goes out on ``/scene/source_azimuth`` (Float64, world rad,
with every audio chunk while a playlist runs) and ``/scene/utterance`` (String, at the start of
each utterance). Everything random (sentence order, noise) comes from ``seed``: the same
parameters give the same audio for the same head trajectory.

An external noise source (an air conditioner, a TV) can stand in the room: a steady
speech-shaped noise (``sim.noise.speech_shaped_noise``, the long-term spectrum of the
playlist's sentences) at world azimuth ``noise_source_azimuth_deg`` (NaN = none, the default),
``noise_source_distance_m`` from the head, ``noise_source_db_spl`` at the head centre (head
absent). It plays from the start and never stops (an ``NOISE_PERIOD_S`` loop) and is rendered
by the same ``StreamingRenderer`` as the talker, for the current yaw (direct sound, early
reflections and tail). Its truth goes out once on the latched ``/scene/noise_azimuth``
(Float64, world rad).

Sentences: ``sentences`` empty = the shipped pre-synthesized utterances
(``binaural_ssl.lab.sim.tts.shipped_utterances``); otherwise each sentence is synthesized with the
offline TTS (``voices``, cycled); a ``|`` in one is a hesitation (``tts.HESITATION``), and the
sentence goes out on ``/scene/utterance`` without it.
"""

from dataclasses import dataclass
import math
import time
from typing import Callable

from binaural_ssl.angles import PAPER_AZIMUTHS_DEG, wrap_deg
from binaural_ssl.audio import validate_sample_rate
from binaural_ssl.errors import ParameterError
from binaural_ssl.nodes.conversions import stereo_to_msg
from binaural_ssl.nodes.node_main import log_at_exit, spin_node
from binaural_ssl.nodes.startup import StartupTimer
from binaural_ssl.nodes.topics import (AUDIO, AUDIO_OUT_QOS, JOINT_STATE_QOS, JOINT_STATES,
                                       SCENE_AZIMUTH, SCENE_NOISE_AZIMUTH, SCENE_UTTERANCE,
                                       TRUTH_QOS)
import numpy as np
import numpy.typing as npt
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Int16MultiArray, String


# Behind real time by more than this (a busy machine), the room skips ahead instead of
# catching up: the subscribers see a gap rather than a long burst of stale audio.
MAX_LAG_S = 1.0
NOISE_PERIOD_S = 8.0
"""The external noise source's signal repeats after this long (it wraps around seamlessly)."""


@dataclass(frozen=True)
class Source:
    """One recorded or synthesized utterance: ``mono`` ``(n,)`` float32 at ``rate_hz``."""

    text: str
    voice: str
    mono: npt.NDArray[np.float32]
    rate_hz: int


@dataclass(frozen=True)
class PlaylistItem:
    """One utterance of the playlist, spoken from loudspeaker ``speaker`` (index)."""

    source: Source
    speaker: int
    world_azimuth_deg: float


def build_playlist(sources: list[Source], *, loudspeakers_deg: npt.ArrayLike,
                   speaker_sequence: list[int], utterances_per_speaker: int,
                   rng: np.random.Generator) -> list[PlaylistItem]:
    """
    Return the playlist: ``utterances_per_speaker`` sentences per loudspeaker in sequence.

    Sentences are drawn without repetition in a seeded random order (cycling when the
    playlist is longer than ``sources``). Raises ``ParameterError`` for an index outside the
    loudspeakers or an empty source list.
    """
    loudspeakers_deg = np.asarray(loudspeakers_deg, dtype=np.float64)
    if not sources:
        raise ParameterError('the virtual room needs at least one utterance, got none')
    if utterances_per_speaker < 1:
        raise ParameterError(
            f'utterances_per_speaker must be at least 1, got {utterances_per_speaker}')
    for index in speaker_sequence:
        if not 0 <= index < loudspeakers_deg.size:
            raise ParameterError(
                f'speaker_sequence index must be between 0 and {loudspeakers_deg.size - 1} '
                f'(the loudspeakers), got {index}')
    order: list[int] = []
    items = []
    for index in speaker_sequence:
        for _ in range(utterances_per_speaker):
            if not order:
                order = list(rng.permutation(len(sources)))
            items.append(PlaylistItem(sources[order.pop(0)], int(index),
                                      float(loudspeakers_deg[index])))
    return items


def load_shipped_sources() -> list[Source]:
    """Return the shipped pre-synthesized utterances (no TTS needed)."""
    from binaural_ssl.lab.sim.tts import load_utterance, shipped_utterances

    sources = []
    for utterance in shipped_utterances():
        mono, rate = load_utterance(utterance)
        sources.append(Source(utterance.text, utterance.voice, mono, int(rate)))
    return sources


def synthesize_sources(sentences: list[str], voices: list[str]) -> list[Source]:
    """Synthesize ``sentences`` with the offline TTS, cycling through ``voices`` (cached)."""
    from binaural_ssl.domain import normalize_sentence
    from binaural_ssl.lab.sim.tts import synthesize, VOICES

    voices = list(voices) or list(VOICES)
    sources = []
    for i, text in enumerate(sentences):
        voice = voices[i % len(voices)]
        mono, rate = synthesize(text, voice=voice)
        sources.append(Source(normalize_sentence(text), voice, np.asarray(mono, np.float32),
                              int(rate)))
    return sources


def noise_source_signal(sources: list[Source], *, sample_rate_hz: int,
                        rng: np.random.Generator) -> npt.NDArray[np.float32]:
    """Return ``NOISE_PERIOD_S`` of steady noise shaped like the sentences' spectrum."""
    from binaural_ssl.audio import resample
    from binaural_ssl.lab.sim.noise import speech_shaped_noise

    reference = np.concatenate([
        resample(np.asarray(s.mono, np.float64), from_rate_hz=s.rate_hz,
                 to_rate_hz=sample_rate_hz) for s in sources])
    return speech_shaped_noise(int(round(NOISE_PERIOD_S * sample_rate_hz)), reference=reference,
                               sample_rate_hz=sample_rate_hz, rng=rng)


def default_renderer_factory(*, sample_rate_hz: int, rt60_s: float,
                             ego_noise_db_spl: float | None, head: str,
                             rng: np.random.Generator):
    """Build the real ``StreamingRenderer`` (imported here so tests can run without it)."""
    from binaural_ssl.lab.sim.head import load_head
    from binaural_ssl.lab.sim.room import RoomConfig
    from binaural_ssl.lab.sim.streaming import StreamingRenderer

    room = RoomConfig(rt60_s=rt60_s) if rt60_s > 0 else None
    return StreamingRenderer(load_head(head), sample_rate_hz=sample_rate_hz, room=room,
                             ego_noise_db_spl=ego_noise_db_spl, rng=rng)


class VirtualRoomNode(Node):
    """Render the talker's playlist for the current head yaw and publish it as audio."""

    def __init__(self, *, renderer_factory: Callable | None = None,
                 source_loader: Callable[[list[str], list[str]], list[Source]] | None = None,
                 **kwargs):
        self._startup = StartupTimer()
        super().__init__('virtual_room_node', **kwargs)
        self._declare_parameters()
        # Publishers first: DDS discovery then runs while the sources and the head load (the
        # timer that publishes starts only with spinning, after the constructor).
        self._audio_pub = self.create_publisher(Int16MultiArray, AUDIO, AUDIO_OUT_QOS)
        self._azimuth_pub = self.create_publisher(Float64, SCENE_AZIMUTH, TRUTH_QOS)
        self._utterance_pub = self.create_publisher(String, SCENE_UTTERANCE, TRUTH_QOS)
        self._noise_pub = self.create_publisher(Float64, SCENE_NOISE_AZIMUTH, TRUTH_QOS)
        value = lambda name: self.get_parameter(name).value   # noqa: E731
        self.sample_rate_hz = validate_sample_rate(value('sample_rate_hz'))
        self.chunk_frames = int(value('chunk_frames'))
        self.joint_name = value('joint_name')
        self.speech_db_spl = float(value('speech_db_spl'))
        self.gap_s = float(value('gap_s'))
        self.start_delay_s = float(value('start_delay_s'))
        self.loop = bool(value('loop'))
        self.min_subscribers = int(value('min_subscribers'))
        self.speed = float(value('speed'))
        seed = int(value('seed'))
        loudspeakers_deg = np.asarray(value('loudspeakers_deg'), dtype=np.float64)
        if loudspeakers_deg.size == 0 or np.any(np.abs(loudspeakers_deg) > 180.0):
            raise ParameterError('loudspeakers_deg must hold azimuths between -180 and 180 '
                                 f'deg, got {list(loudspeakers_deg)}')
        sequence = [int(i) for i in value('speaker_sequence')]
        if not sequence:
            sequence = list(range(loudspeakers_deg.size))
        sentences = [str(s) for s in value('sentences') if str(s).strip()]
        voices = [str(v) for v in value('voices') if str(v).strip()]
        if source_loader is None:
            sources = synthesize_sources(sentences, voices) if sentences \
                else load_shipped_sources()
        else:
            sources = source_loader(sentences, voices)
        self.playlist = build_playlist(
            sources, loudspeakers_deg=loudspeakers_deg, speaker_sequence=sequence,
            utterances_per_speaker=int(value('utterances_per_speaker')),
            rng=np.random.default_rng(seed))
        ego = float(value('ego_noise_db_spl'))
        self._renderer = (renderer_factory or default_renderer_factory)(
            sample_rate_hz=self.sample_rate_hz, rt60_s=float(value('rt60_s')),
            ego_noise_db_spl=ego if ego > 0 else None, head=value('head'),
            rng=np.random.default_rng(seed + 1))
        self.noise_source_azimuth_deg = float(value('noise_source_azimuth_deg'))
        if math.isfinite(self.noise_source_azimuth_deg):
            if abs(self.noise_source_azimuth_deg) > 180.0:
                raise ParameterError('noise_source_azimuth_deg must be between -180 and 180 deg '
                                     f'or NaN (none), got {self.noise_source_azimuth_deg}')
            noise = noise_source_signal(sources, sample_rate_hz=self.sample_rate_hz,
                                        rng=np.random.default_rng(seed + 2))
            self._renderer.play(noise, source_rate_hz=self.sample_rate_hz,
                                world_azimuth_deg=self.noise_source_azimuth_deg,
                                speech_db_spl=float(value('noise_source_db_spl')),
                                distance_m=float(value('noise_source_distance_m')), loop=True)
            self._noise_pub.publish(Float64(data=math.radians(self.noise_source_azimuth_deg)))
        self._startup.mark('model')

        self.head_yaw_rad = 0.0
        self.joint_states = 0
        self.chunks = 0
        self.skipped_chunks = 0
        self._next_frame = 0      # the frame counter in each message's label (conversions.py)
        self.next_item = 0
        self.started = 0          # utterances started, over every loop of the playlist
        self.loops = 0            # times the playlist started again (``loop``)
        self.current: PlaylistItem | None = None
        self.finished = False
        self._silence_frames = int(round(self.start_delay_s * self.sample_rate_hz))
        self._started_at: float | None = None

        self._joint_sub = self.create_subscription(
            JointState, JOINT_STATES, self._on_joint_states, JOINT_STATE_QOS)
        period_s = self.chunk_frames / self.sample_rate_hz / self.speed
        self._timer = self.create_timer(period_s / 2.0, self._on_timer)
        noise = ('' if not math.isfinite(self.noise_source_azimuth_deg) else
                 f'; steady noise source at {self.noise_source_azimuth_deg:+g} deg, '
                 f'{float(value("noise_source_db_spl")):g} dB SPL')
        self.get_logger().info(
            f'{loudspeakers_deg.size} loudspeakers, playlist of {len(self.playlist)} '
            f'utterances from speakers {sequence}; {self.chunk_frames}-frame chunks at '
            f'{self.sample_rate_hz} Hz, {self.speed:g} x real time{noise}')

    def _declare_parameters(self) -> None:
        def describe(text, *, low=None, high=None, integer=False, read_only=True):
            descriptor = ParameterDescriptor(description=text, read_only=read_only)
            if integer and low is not None:
                descriptor.integer_range = [IntegerRange(from_value=low, to_value=high, step=1)]
            elif low is not None:
                descriptor.floating_point_range = [
                    FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]
            return descriptor

        self.declare_parameters('', [
            ('sample_rate_hz', 16000, describe(
                'rate of /audio/stereo (Hz)', low=8000, high=192000, integer=True)),
            ('chunk_frames', 1024, describe(
                'frames per /audio/stereo message', low=64, high=16384, integer=True)),
            ('loudspeakers_deg', [float(a) for a in PAPER_AZIMUTHS_DEG], describe(
                'world azimuths of the loudspeakers (deg, REP 103)')),
            ('speaker_sequence', [6, 2, 10, 4, 8], describe(
                'loudspeaker indices the talker speaks from, in turn; [] = all in order')),
            ('utterances_per_speaker', 2, describe(
                'sentences spoken from each loudspeaker before moving', low=1, high=1000,
                integer=True)),
            ('sentences', [''], describe(
                'sentences to synthesize with TTS; [""] or [] = the shipped utterances')),
            ('voices', [''], describe('TTS voices to cycle through; [""] = all')),
            ('gap_s', 1.5, describe('silence between utterances (s)', low=0.0, high=60.0)),
            ('start_delay_s', 2.0, describe(
                'silence (noise only) before the first utterance (s)', low=0.0, high=600.0)),
            ('loop', False, describe('start the playlist again when it ends')),
            ('speech_db_spl', 60.0, describe(
                'speech level at the head (dB SPL)', low=20.0, high=100.0)),
            ('ego_noise_db_spl', 45.0, describe(
                'fan (ego) noise level (dB SPL); 0 = none', low=0.0, high=100.0)),
            ('rt60_s', 0.3, describe('room reverberation time (s); 0 = anechoic',
                                     low=0.0, high=2.0)),
            ('noise_source_azimuth_deg', math.nan, describe(
                'world azimuth of a steady external noise source (deg, REP 103); NaN = none')),
            ('noise_source_db_spl', 55.0, describe(
                'its level at the head centre, head absent (dB SPL)', low=20.0, high=100.0)),
            ('noise_source_distance_m', 2.0, describe(
                'its distance from the head centre (m)', low=0.3, high=10.0)),
            ('head', 'kemar', describe('head model: kemar or a folder/SOFA file')),
            ('joint_name', 'neck_yaw', describe('neck yaw joint in /joint_states')),
            ('seed', 0, describe('seed of sentence order and noise', low=0, high=2 ** 31 - 1,
                                 integer=True)),
            ('speed', 1.0, describe('multiple of real time', low=0.1, high=20.0)),
            ('min_subscribers', 0, describe(
                'publish only once /audio/stereo has this many subscribers', low=0, high=100,
                integer=True)),
        ])

    def _on_joint_states(self, msg: JointState) -> None:
        try:
            index = list(msg.name).index(self.joint_name)
            yaw = float(msg.position[index])
        except (ValueError, IndexError):
            return
        if math.isfinite(yaw):
            self.head_yaw_rad = yaw
            self.joint_states += 1

    def _on_timer(self) -> None:
        if self._started_at is None:
            if self._audio_pub.get_subscription_count() < self.min_subscribers:
                return
            self._started_at = time.monotonic()
            self.get_logger().info(self._startup.ready_line())
        elapsed_s = (time.monotonic() - self._started_at) * self.speed
        due = int(elapsed_s * self.sample_rate_hz / self.chunk_frames) + 1 - self.chunks
        if due * self.chunk_frames / self.sample_rate_hz > MAX_LAG_S:
            # Far behind (machine busy): skip ahead rather than flood the subscribers.
            self.get_logger().warning(
                f'virtual room {due} chunks behind real time; skipping ahead',
                throttle_duration_sec=5.0)
            self._started_at += (due - 1) * self.chunk_frames / self.sample_rate_hz / \
                self.speed
            self.skipped_chunks += due - 1
            self._next_frame += (due - 1) * self.chunk_frames   # subscribers count them lost
            due = 1
        for _ in range(max(due, 0)):
            self.step()

    def step(self) -> npt.NDArray[np.float32]:
        """Render and publish one chunk; return it ``(chunk_frames, 2)``."""
        self._advance_playlist()
        yaw_deg = math.degrees(self.head_yaw_rad)
        audio = self._renderer.render(self.chunk_frames, head_yaw_deg=yaw_deg)
        self._audio_pub.publish(stereo_to_msg(audio, first_frame=self._next_frame))
        self._next_frame += self.chunk_frames
        if self.current is not None:
            self._azimuth_pub.publish(Float64(data=math.radians(self.current.world_azimuth_deg)))
        self.chunks += 1
        self._silence_frames -= self.chunk_frames
        return audio

    def _advance_playlist(self) -> None:
        if self._renderer.busy or self._silence_frames > 0 or self.finished:
            return
        if self.next_item >= len(self.playlist):
            if not self.loop:
                self.finished = True
                self.get_logger().info('playlist finished')
                return
            self.next_item = 0
            self.loops += 1
        item = self.playlist[self.next_item]
        self.next_item += 1
        self.started += 1
        self.current = item
        self._renderer.play(item.source.mono, source_rate_hz=item.source.rate_hz,
                            world_azimuth_deg=item.world_azimuth_deg,
                            speech_db_spl=self.speech_db_spl)
        self._silence_frames = int(round(self.gap_s * self.sample_rate_hz))
        self._silence_frames += int(math.ceil(
            item.source.mono.size / item.source.rate_hz * self.sample_rate_hz))
        # Truth first: whoever reads /scene/utterance already knows where the talker is.
        self._azimuth_pub.publish(Float64(data=math.radians(item.world_azimuth_deg)))
        self._utterance_pub.publish(String(data=item.source.text))
        relative = wrap_deg(item.world_azimuth_deg - math.degrees(self.head_yaw_rad))
        self.get_logger().info(
            f'utterance {self.next_item}/{len(self.playlist)} from loudspeaker {item.speaker} '
            f'at {item.world_azimuth_deg:+.0f} deg (head-relative {relative:+.0f}): '
            f'"{item.source.text}"')

    def summary(self) -> str:
        """Return what was played: chunks, and the utterances started over every loop."""
        started = f'{self.started}/{len(self.playlist)} utterances started'
        if self.loops:
            started = (f'{self.started} utterances started ({len(self.playlist)} in the '
                       f'playlist, looped {self.loops} times)')
        return (f'{self.chunks} chunks published, {self.skipped_chunks} skipped (behind real '
                f'time), {started}')

    def destroy_node(self) -> None:
        """Log what was played and destroy the node."""
        log_at_exit(self, self.summary)
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Run the virtual room (``virtual_room_node --ros-args --params-file ...``)."""
    return spin_node(VirtualRoomNode, name='virtual_room_node', args=args)


if __name__ == '__main__':
    raise SystemExit(main())
