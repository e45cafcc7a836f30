"""
A stereo stream's clock and its resampler, chunk by chunk (no ROS).

Shared by the SSL node and the ASR bridge. ``AudioClock`` turns "a chunk of N frames arrived
now" into stream time (an anchor plus the samples counted), so that estimates and utterances
carry the time of their audio, not of their delivery. ``StreamingResampler`` resamples a
stream chunk by chunk exactly as a batch ``resample_poly`` of the whole stream would.
``FrameLoss`` counts the frames a publisher's frame counter says never arrived.
"""

import math

from binaural_ssl.audio import resample
import numpy as np
import numpy.typing as npt


class StreamingResampler:
    """
    Resample a ``(frames, 2)`` stream chunk by chunk, matching batch ``resample_poly``.

    The polyphase filter of ``scipy.signal.resample_poly`` reaches ``10 * max(up, down) / up``
    input samples either side, so the resampler keeps that much context and emits each output
    sample once its support has arrived (a delay of a few input samples). Output sample ``n``
    is at input time ``n * from_rate / to_rate`` exactly, so sample counting stays aligned.
    """

    def __init__(self, *, from_rate_hz: int, to_rate_hz: int):
        self.from_rate_hz = int(from_rate_hz)
        self.to_rate_hz = int(to_rate_hz)
        divisor = math.gcd(self.from_rate_hz, self.to_rate_hz)
        self._up = self.to_rate_hz // divisor
        self._down = self.from_rate_hz // divisor
        self._context = int(math.ceil(10 * max(self._up, self._down) / self._up)) + 2
        self.reset()

    def reset(self) -> None:
        """Forget the stream (next chunk starts at time 0)."""
        self._buffer = np.zeros((0, 2), np.float32)
        self._start = 0          # global input index of _buffer[0], a multiple of _down
        self._next_out = 0       # global output index to emit next

    def process(self, chunk: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
        """Push ``(n, 2)`` float32 input; return the ``(m, 2)`` output now complete."""
        if self._up == self._down:
            return chunk
        self._buffer = np.concatenate([self._buffer, chunk.astype(np.float32)])
        end = self._start + self._buffer.shape[0]
        last_out = ((end - 1 - self._context) * self._up) // self._down
        if last_out < self._next_out:
            return np.zeros((0, 2), np.float32)
        out = resample(self._buffer, from_rate_hz=self._down, to_rate_hz=self._up)
        offset = self._start * self._up // self._down
        result = out[self._next_out - offset:last_out + 1 - offset]
        self._next_out = last_out + 1
        keep_from = self._next_out * self._down // self._up - self._context - 1
        keep_from = max(self._start, (keep_from // self._down) * self._down)
        self._buffer = self._buffer[keep_from - self._start:]
        self._start = keep_from
        return result


class AudioClock:
    """
    Time of the audio stream: an anchor from the node clock plus samples counted.

    ``push(now_s, frames)`` returns True when the clock was (re-)anchored, i.e. the stream
    (re)started, fell behind ``now`` by more than ``max_gap_s`` or the clock went backwards. A
    chunk that would end after ``now`` (it was queued: the anchor came from a late delivery)
    moves the anchor back instead, so the anchor follows the earliest delivery seen;
    ``pulled_back_s`` sums those moves, and ``burst`` says the last chunk was read in a burst
    (the anchor is still moving: times computed from it now come out late).
    """

    def __init__(self, *, sample_rate_hz: int, max_gap_s: float):
        self.sample_rate_hz = sample_rate_hz
        self.max_gap_s = max_gap_s
        self.anchor_s: float | None = None
        self.frames = 0
        self.pulled_back_s = 0.0
        self.burst = False
        self._last_now_s = -math.inf

    @property
    def end_s(self) -> float:
        """Return the time of the last sample counted (the anchor must be set)."""
        return self.anchor_s + self.frames / self.sample_rate_hz

    def skip(self, frames: int) -> None:
        """Account for ``frames`` lost in transit: later samples keep their stream time."""
        if self.anchor_s is not None:
            self.anchor_s += frames / self.sample_rate_hz

    def restart(self) -> None:
        """Start the stream afresh: the next chunk re-anchors the clock (a long loss)."""
        self.anchor_s = None

    def push(self, now_s: float, frames: int) -> bool:
        """Account for a chunk of ``frames`` arriving at ``now_s``; True if re-anchored."""
        duration_s = frames / self.sample_rate_hz
        anchored = self.anchor_s is None or now_s - (self.end_s + duration_s) > self.max_gap_s \
            or now_s < self._last_now_s - 1e-9
        if anchored:
            self.anchor_s = max(0.0, now_s - duration_s)
            self.frames = 0
        self.frames += frames
        # Stamps are never negative (a clock at 0 before sim time arrives), hence min().
        ahead_s = min(self.end_s - now_s, self.anchor_s)
        # Read in a burst: the chunk came at least half its length sooner than its audio could
        # (a queue read at once), not a delivery a little earlier than the ones before.
        self.burst = ahead_s > 0.5 * duration_s
        if ahead_s > 0.0:
            self.anchor_s -= ahead_s
            self.pulled_back_s += ahead_s
        self._last_now_s = now_s
        return anchored


FIRST_FRAME_PREFIX = 'frames:first_frame='
"""``/audio/stereo``'s ``layout.dim[0].label`` with a frame counter: this prefix, then the
stream index of the chunk's first frame (docs/interfaces.md); a plain 'frames' has none."""


def frames_label(first_frame: int | None) -> str:
    """Return the frames label of a chunk starting at stream frame ``first_frame`` (or none)."""
    return 'frames' if first_frame is None else f'{FIRST_FRAME_PREFIX}{int(first_frame)}'


def parse_frames_label(label: str) -> int | None:
    """Return the frame counter of a frames label, None when it carries none."""
    if not label.startswith(FIRST_FRAME_PREFIX):
        return None
    digits = label[len(FIRST_FRAME_PREFIX):]
    return int(digits) if digits.isascii() and digits.isdigit() and len(digits) < 20 else None


MAX_LOST_S = 3600.0
"""The longest gap a frame counter's jump may count as lost: beyond an hour of audio the
counter is taken as restarted (forged or flapping counters would count 10^15 frames)."""


class FrameLoss:
    """
    Frames lost between a publisher and this reader, from the publisher's frame counter.

    ``push(first_frame, frames)`` takes each chunk's counter (the stream index of its first
    frame, None when the publisher marks none) and returns the frames missing before it. A
    counter that goes back (the publisher restarted, a bag looped), or jumps ahead by more
    than ``max_lost_frames`` (an hour of audio at 48 kHz unless given), starts counting afresh
    and is counted in ``restarts``, not as a loss; chunks without a counter are never counted
    as lost.
    """

    def __init__(self, *, max_lost_frames: int = int(MAX_LOST_S * 48000)):
        self.max_lost_frames = int(max_lost_frames)
        self.lost_frames = 0
        self.lost_chunks = 0
        self.losses = 0
        self.restarts = 0
        self._next: int | None = None

    def push(self, first_frame: int | None, frames: int) -> int:
        """Account for a chunk of ``frames``; return the frames lost just before it."""
        lost = 0
        if first_frame is not None and self._next is not None:
            if self._next < first_frame <= self._next + self.max_lost_frames:
                lost = first_frame - self._next
                self.lost_frames += lost
                self.lost_chunks += max(1, round(lost / max(frames, 1)))   # chunk size as now
                self.losses += 1
            elif first_frame != self._next:
                self.restarts += 1
        self._next = None if first_frame is None else first_frame + frames
        return lost

    def expect(self, next_frame: int) -> None:
        """Take ``next_frame`` as the counter the next chunk should carry."""
        self._next = int(next_frame)

    def describe(self, lost: int, sample_rate_hz: int) -> str:
        """Return the log text of ``lost`` frames just lost, with the running totals."""
        return (f'/audio/stereo: {lost} frames ({1e3 * lost / sample_rate_hz:.0f} ms) lost '
                f'before this chunk by its frame counter ({self.lost_chunks} chunks, '
                f'{self.lost_frames} frames lost so far)')


SHORTFALL_WINDOW_S = 5.0
SHORTFALL_MIN_SHARE = 0.9
"""``ArrivalShortfall``: a window of the node clock this long that brings less than this share
of the frames the rate promises is short; two short windows in a row are a loss."""


class ArrivalShortfall:
    """
    Frames lost by a publisher without a frame counter, estimated from their arrival rate.

    ``push(now_s, frames)`` counts each chunk's frames against the node clock in windows of
    ``window_s``. A window that brings less than ``min_share`` of ``rate x its length`` is
    short; a burst after a stall fills the next window, so a loss is taken only when two
    windows in a row are short: what both lack is returned (and summed in
    ``estimated_lost_frames``). ``reset()`` starts afresh (a new stream).
    """

    def __init__(self, *, sample_rate_hz: int, window_s: float = SHORTFALL_WINDOW_S,
                 min_share: float = SHORTFALL_MIN_SHARE):
        self.sample_rate_hz = sample_rate_hz
        self.window_s = window_s
        self.min_share = min_share
        self.estimated_lost_frames = 0
        self.shortfalls = 0
        self.reset()

    def reset(self) -> None:
        """Forget the windows (the stream restarted, or a counter now marks the chunks)."""
        self._start_s: float | None = None
        self._frames = 0
        self._pending_short = 0

    def push(self, now_s: float, frames: int) -> int:
        """Account for a chunk of ``frames`` ending at ``now_s``; return the frames lost."""
        if self._start_s is None or now_s < self._start_s:
            self._start_s, self._frames = now_s, 0   # the first chunk's audio precedes now
            return 0
        lost = 0
        elapsed_s = now_s - self._start_s
        if elapsed_s >= self.window_s:
            expected = elapsed_s * self.sample_rate_hz
            short = int(round(expected - self._frames - frames))
            if self._frames + frames < self.min_share * expected:
                if self._pending_short:
                    lost = self._pending_short + short
                    self.estimated_lost_frames += lost
                    self.shortfalls += 1
                    self._pending_short = 0
                else:
                    self._pending_short = short
            else:
                self._pending_short = 0
            self._start_s, self._frames = now_s, 0
            return lost
        self._frames += frames
        return 0


class StampedFrameCounter:
    """
    A frame counter for a stream whose chunks carry header stamps but no counter.

    ``push(stamp_ns, frames)`` returns the chunk's first frame: the frames counted so far plus
    the frames the stamps say never arrived. A chunk stamped at least half a chunk later than
    the previous one's stamp plus its duration follows a loss of that many frames; an earlier
    or unset (0) stamp counts nothing. Each chunk is measured from the previous stamp, so
    neither jitter nor a drift of the driver's clock adds up, and stamps that jitter by less
    than a quarter of a chunk never count a loss. Readers count it from the counter
    (``FrameLoss``).
    """

    def __init__(self, *, sample_rate_hz: int):
        self.sample_rate_hz = int(sample_rate_hz)
        self.next_frame = 0
        self.lost_frames = 0
        self._expected_ns: int | None = None

    def push(self, stamp_ns: int, frames: int) -> int:
        """Account for a chunk of ``frames`` stamped ``stamp_ns``; return its first frame."""
        if stamp_ns > 0 and self._expected_ns is not None:
            gap = round((stamp_ns - self._expected_ns) * self.sample_rate_hz / 1e9)
            if 2 * gap >= frames > 0:
                self.next_frame += gap
                self.lost_frames += gap
        first = self.next_frame
        self.next_frame += frames
        self._expected_ns = (stamp_ns + round(frames * 1e9 / self.sample_rate_hz)
                             if stamp_ns > 0 else None)
        return first


RATE_TOLERANCE = 0.05
"""``RateCheck``: the largest share by which the frames may outrun the clock."""
RATE_MIN_SPAN_S = 2.0
"""``RateCheck``: the shortest span of the node clock it judges."""


class RateCheck:
    """
    A stream whose frames outrun the clock: its audio is at a higher rate than the one declared.

    ``Int16MultiArray`` says no rate, so 48 kHz audio read as 16 kHz only shows as frames
    arriving 3 times faster than the clock runs. ``push(now_s, frames)`` counts the frames of
    the chunks after the stream's first against the node clock since that first one arrived
    and returns True from the first chunk on which they have run ahead by more than
    ``burst_s`` (a queue read at once: the subscriber's depth in chunks) plus ``tolerance``
    of the span, once the span is at least ``RATE_MIN_SPAN_S``. The clock going back (a bag
    looped, sim time restarted) starts afresh. A stream slower than its rate is a loss to the
    reader (``ArrivalShortfall``, ``FrameLoss``), not judged here.
    """

    def __init__(self, *, sample_rate_hz: int, tolerance: float = RATE_TOLERANCE):
        self.sample_rate_hz = sample_rate_hz
        self.tolerance = tolerance
        self.mismatch = False
        self.measured_hz: float | None = None
        self.reset()

    def reset(self) -> None:
        """Forget the stream."""
        self._start_s: float | None = None
        self._frames = 0
        self._last_s = -math.inf
        self.mismatch = False

    def push(self, now_s: float, frames: int, *, burst_s: float) -> bool:
        """Account for ``frames`` arriving at ``now_s``; return True once they outrun it."""
        if now_s < self._last_s:
            self.reset()
        self._last_s = now_s
        if self._start_s is None:      # the frames after the first chunk, over the span since
            self._start_s = now_s
            return False
        self._frames += frames
        span_s = now_s - self._start_s
        if not self.mismatch and span_s >= RATE_MIN_SPAN_S:
            ahead_s = self._frames / self.sample_rate_hz - span_s
            if ahead_s > burst_s + self.tolerance * span_s:
                self.mismatch = True
                self.measured_hz = self._frames / span_s
        return self.mismatch
