"""
The audio input of the SSL node and the ASR bridge: ``/audio/stereo`` message -> chunk.

One sequence for both nodes, in the order it must run: read the message (a malformed or empty
one is logged, throttled, counted in ``dropped_malformed`` and dropped), count the frames the
publisher's frame counter says were lost (logged; the audio clock moves on by them, so later
audio keeps its time; a loss longer than ``max_gap_s`` is a gap: the clock re-anchors), put the
chunk on the audio clock (``AudioClock``: stream time from the
node clock plus samples counted; a gap or a clock jump re-anchors it) and resample it to the
consumer's rate. The node then feeds ``InputChunk.audio`` to its core, resetting the core's
stream state first when ``new_stream`` says so.

What the node times from the clock's anchor (estimates, utterances) goes through ``hold`` and
``release``: read in a burst, the anchor is still moving back, so it waits until the burst is
over (``settled``; the node checks on a steady timer) and is then dated from the anchor the
clock settled on; read in real time, it is released with its own chunk, as it was read.
"""

import math
import time
from typing import NamedTuple

from binaural_ssl.audio import to_float32
from binaural_ssl.audio_stream import (ArrivalShortfall, AudioClock, FrameLoss, MAX_LOST_S,
                                       RateCheck, StreamingResampler)
from binaural_ssl.errors import AudioFormatError
from binaural_ssl.nodes.conversions import first_frame_of, msg_to_stereo
from binaural_ssl.nodes.topics import AUDIO_QOS
import numpy as np
import numpy.typing as npt
from std_msgs.msg import Int16MultiArray

WARNING_THROTTLE_S = 2.0
BURST_END_S = 0.25
"""A burst (a queue read at once, maybe with pauses) is over when no chunk came in one for
this long (steady clock)."""


class InputChunk(NamedTuple):
    """One accepted ``/audio/stereo`` message, read and placed on the audio clock."""

    raw: npt.NDArray[np.float32]
    """``(frames, 2)`` float32 in [-1, 1] at the topic's rate."""
    audio: npt.NDArray[np.float32]
    """The same resampled to the consumer's rate (may hold 0 frames while it fills)."""
    new_stream: bool
    """The clock was (re-)anchored: the stream started, had a gap or its clock jumped."""
    gap: bool
    """A new stream that the input did not start itself: a gap or a clock jump (not the
    first chunk, nor the first after ``retarget``)."""
    previous_anchor_s: float | None
    """The anchor of the stream before this chunk (the old stream's, when ``new_stream``)."""
    anchor_s: float
    """Node-clock time (s) of the current stream's first sample."""
    lost_frames: int = 0
    """Frames the frame counter says were lost just before this chunk."""
    lost_from_s: float | None = None
    """Node-clock time (s) where those frames began (the end of the audio before them)."""
    burst: bool = False
    """Read in a burst, or within ``BURST_END_S`` of a chunk read in one (``AudioClock.burst``):
    ``anchor_s`` may still move back, so what is timed from it waits (``AudioInput.hold``) until
    ``AudioInput.settled()``."""


class AudioInput:
    """Read ``/audio/stereo`` messages for one consumer (counts, clock, resampler)."""

    def __init__(self, logger, *, sample_rate_hz: int, to_rate_hz: int, max_gap_s: float):
        self._logger = logger              # the node's: warnings are throttled there
        self.sample_rate_hz = int(sample_rate_hz)
        self.chunks = 0
        self.gaps = 0
        self.dropped_malformed = 0
        self.dropped_no_clock = 0
        self.dropped_rate_mismatch = 0
        self.rate_check = RateCheck(sample_rate_hz=self.sample_rate_hz)
        self.started_s = time.monotonic()    # steady clock: when the input began to listen
        self.listening_node_s: float | None = None   # node clock then (``listening``)
        self._seen = False                   # a chunk with frames came (read or refused)
        self._last_burst_s = -math.inf       # steady clock: the last chunk read in a burst
        self._held = []                      # (item, anchor_s, clock.pulled_back_s) at hold
        self.loss = FrameLoss(max_lost_frames=int(MAX_LOST_S * self.sample_rate_hz))
        self.shortfall = ArrivalShortfall(sample_rate_hz=self.sample_rate_hz)
        self.clock = AudioClock(sample_rate_hz=self.sample_rate_hz, max_gap_s=max_gap_s)
        self.retarget(to_rate_hz)

    def retarget(self, to_rate_hz: int) -> None:
        """Resample to ``to_rate_hz`` from now on, and start a new stream at the next chunk."""
        self.to_rate_hz = int(to_rate_hz)
        self.resampler = None if self.to_rate_hz == self.sample_rate_hz else \
            StreamingResampler(from_rate_hz=self.sample_rate_hz, to_rate_hz=self.to_rate_hz)
        pulled_back_s = self.clock.pulled_back_s     # counted over the node's life
        self.clock = AudioClock(sample_rate_hz=self.sample_rate_hz,
                                max_gap_s=self.clock.max_gap_s)
        self.clock.pulled_back_s = pulled_back_s
        self._starting = True              # the next chunk starts a stream: not a gap

    def drop(self, reason: str) -> None:
        """Count and log (throttled) a message that cannot be used."""
        self.dropped_malformed += 1
        self._logger.warning(
            f'dropped /audio/stereo message ({self.dropped_malformed} so far): {reason}',
            throttle_duration_sec=WARNING_THROTTLE_S)

    def _estimate_loss(self, now_s: float, frames: int) -> None:
        """Count, log and skip on the clock the frames the arrival rate says are missing."""
        lost = self.shortfall.push(now_s, frames)
        if lost:
            self.clock.skip(lost)
            self._logger.warning(
                f'/audio/stereo: about {1e3 * lost / self.sample_rate_hz:.0f} ms of audio '
                f'missing against the clock over the last {2 * self.shortfall.window_s:g} s '
                f'(the publisher marks no frame counter; {self.shortfall.estimated_lost_frames} '
                'frames estimated lost so far)', throttle_duration_sec=WARNING_THROTTLE_S)

    def listening(self, now_s: float) -> None:
        """Note the node clock while the input listens (the node's ready moment), once."""
        if now_s > 0.0 and self.listening_node_s is None:
            self.listening_node_s = now_s

    def _first_loss(self, first_frame: int | None, now_s: float) -> None:
        """
        Count what a stream's counter says was sent before its first chunk, after we began.

        A counter of K on the first chunk means K frames came before it. When they span no
        more than the time since this input began to listen, on the steady clock or on the
        node clock since ``listening`` (a bag played at 4x sends 4 s of audio a second, and
        under ``use_sim_time`` the node clock is the bag's), they were sent to it and lost (a
        queue overwritten while the node was not reading yet); a longer stream was running
        before the node started, and its past is not a loss.
        """
        listened_s = time.monotonic() - self.started_s
        if self.listening_node_s is not None:
            listened_s = max(listened_s, now_s - self.listening_node_s)
        if first_frame and first_frame / self.sample_rate_hz <= listened_s:
            self.loss.expect(0)

    def _refuse(self, now_s: float, frames: int) -> bool:
        """
        Return True (logged once, counted) for a chunk that cannot be put on the clock.

        A clock at 0 is sim time before any ``/clock`` (``use_sim_time`` without a bag player
        or a simulator): stamps would be from 1970. Frames that outrun the clock are audio at
        another rate than ``sample_rate_hz`` (``RateCheck``): localizing or recognizing them
        as if they were at it gives scattered azimuths and sentences "heard" in garbage.
        """
        if now_s <= 0.0:
            if not self.dropped_no_clock:
                self._logger.warning(
                    'the node clock reads 0: use_sim_time is set but no /clock has arrived; '
                    '/audio/stereo is dropped (counted) until it does')
            self.dropped_no_clock += 1
            return True
        if self.rate_check.push(now_s, frames, burst_s=AUDIO_QOS.depth * frames
                                / self.sample_rate_hz):
            if not self.dropped_rate_mismatch:
                self._logger.error(
                    f'/audio/stereo brings {self.rate_check.measured_hz:.0f} frames per second '
                    f'of the node clock, but sample_rate_hz is {self.sample_rate_hz}: the audio '
                    'is at another rate; it is dropped (counted), not read at the wrong one. '
                    'Set sample_rate_hz to the rate of the audio')
            self.dropped_rate_mismatch += 1
            return True
        return False

    def read(self, msg: Int16MultiArray, now_s: float) -> InputChunk | None:
        """Return the message as a chunk arriving at ``now_s``, or None when it is dropped."""
        try:
            frames = msg_to_stereo(msg)
        except AudioFormatError as exc:
            self.drop(str(exc))
            return None
        if frames.shape[0] == 0:
            self.drop('message holds 0 frames')
            return None
        first_frame = first_frame_of(msg)
        if not self._seen:
            self._seen = True
            self._first_loss(first_frame, now_s)
        # Before refusing: a refused chunk is counted (dropped), not lost again by the counter.
        lost = self.loss.push(first_frame, frames.shape[0])
        if self._refuse(now_s, frames.shape[0]):
            return None
        self.chunks += 1
        previous_anchor_s = self.clock.anchor_s
        lost_from_s = None
        if lost:
            lost_from_s = None if self.clock.anchor_s is None else self.clock.end_s
            if lost > self.clock.max_gap_s * self.sample_rate_hz:
                self.clock.restart()       # a long loss is a gap: the stream starts afresh
            else:
                self.clock.skip(lost)
            self._logger.warning(
                f'{self.loss.describe(lost, self.sample_rate_hz)}: delivery is best effort '
                f'and the queue holds {AUDIO_QOS.depth} chunks',
                throttle_duration_sec=WARNING_THROTTLE_S)
        if first_frame is None:          # no counter: the arrival rate tells what is missing
            self._estimate_loss(now_s, frames.shape[0])
        else:
            self.shortfall.reset()
        new_stream = self.clock.push(now_s, frames.shape[0])   # a gap keeps the windows:
        # a stream that stopped fills its next window, a lossy one (re-anchoring) does not
        gap = new_stream and not self._starting
        self.gaps += gap
        self._starting = False
        raw = to_float32(frames)
        audio = raw
        if self.resampler is not None:
            if new_stream:
                self.resampler.reset()
            audio = self.resampler.process(raw)
        if self.clock.burst:
            self._last_burst_s = time.monotonic()
        return InputChunk(raw, audio, new_stream, gap, previous_anchor_s, self.clock.anchor_s,
                          lost, lost_from_s, not self.settled())

    def settled(self) -> bool:
        """Return True unless a chunk was read in a burst within ``BURST_END_S`` (steady)."""
        return time.monotonic() - self._last_burst_s > BURST_END_S

    def hold(self, item) -> None:
        """Keep ``item``, timed from the anchor of the chunk just read, until ``release``."""
        self._held.append((item, self.clock.anchor_s, self.clock.pulled_back_s))

    def release(self) -> list[tuple[object, float]]:
        """
        Return the items held, in order, each with the anchor that dates it now; forget them.

        That is the anchor it was read with, moved back as far as the clock was since (a burst
        still being read): frames lost meanwhile move the anchor on for later audio only. Call
        it when the burst is over (``settled``), with a chunk read in real time, and before a
        new stream (``InputChunk.new_stream``) is timed: its anchor dates none of them.
        """
        held, self._held = self._held, []
        pulled_back_s = self.clock.pulled_back_s
        return [(item, anchor_s - (pulled_back_s - pulled_s))
                for item, anchor_s, pulled_s in held]
