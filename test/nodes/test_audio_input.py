"""The nodes' audio input: losses by the frame counter, or by the arrival rate without one."""

from binaural_ssl.nodes.audio_input import AudioInput
from binaural_ssl.nodes.conversions import stereo_to_msg
import numpy as np
import pytest


class Logger:
    """Collect warnings as the node's logger would take them."""

    def __init__(self):
        self.warnings = []

    def warning(self, text, **_):
        """Keep the text."""
        self.warnings.append(text)


def feed(audio_input, *, counter: bool, seconds: float = 25.0, keep=lambda k: k % 4):
    """Send 64 ms chunks arriving in real time, dropping those ``keep`` refuses."""
    chunk = np.zeros((1024, 2), np.int16)
    for k in range(int(seconds * 16000 / 1024)):
        if keep(k):
            msg = stereo_to_msg(chunk, first_frame=1024 * k if counter else None)
            audio_input.read(msg, (k + 1) * 1024 / 16000)


def test_a_publisher_without_a_counter_that_loses_chunks_is_warned_and_counted():
    logger = Logger()
    audio_input = AudioInput(logger, sample_rate_hz=16000, to_rate_hz=16000, max_gap_s=1.0)
    feed(audio_input, counter=False)
    assert audio_input.loss.lost_frames == 0                       # nothing to count by
    assert audio_input.shortfall.estimated_lost_frames > 0.6 * 1024 * 97
    assert any('missing against the clock' in w for w in logger.warnings)
    # The clock moved on by the estimate: the last chunk's audio ends near its arrival.
    assert abs(audio_input.clock.end_s - 390 * 1024 / 16000) < 1.5


def test_with_a_counter_the_loss_is_counted_once():
    logger = Logger()
    audio_input = AudioInput(logger, sample_rate_hz=16000, to_rate_hz=16000, max_gap_s=1.0)
    feed(audio_input, counter=True)
    assert audio_input.loss.lost_frames > 0
    assert audio_input.shortfall.estimated_lost_frames == 0
    assert not any('missing against the clock' in w for w in logger.warnings)


def test_a_full_stream_without_a_counter_is_no_loss():
    logger = Logger()
    audio_input = AudioInput(logger, sample_rate_hz=16000, to_rate_hz=16000, max_gap_s=1.0)
    feed(audio_input, counter=False, keep=lambda k: True)
    assert audio_input.shortfall.estimated_lost_frames == 0 and logger.warnings == []


def test_a_loss_longer_than_the_gap_restarts_the_stream_and_says_where_it_began():
    """5 s lost (a link down): a gap, re-anchored at the arrival; 64 ms lost: the clock skips."""
    audio_input = AudioInput(Logger(), sample_rate_hz=16000, to_rate_hz=16000, max_gap_s=1.0)
    quiet = np.zeros((1024, 2), np.int16)
    for k in range(10):
        chunk = audio_input.read(stereo_to_msg(quiet, first_frame=1024 * k), (k + 1) * 0.064)
    assert not chunk.new_stream and chunk.lost_frames == 0 and chunk.lost_from_s is None
    short = audio_input.read(stereo_to_msg(quiet, first_frame=1024 * 11), 12 * 0.064)
    assert not short.new_stream and short.lost_frames == 1024
    assert short.lost_from_s == pytest.approx(10 * 0.064)
    end_s = audio_input.clock.end_s
    lost = 5 * 16000
    long = audio_input.read(stereo_to_msg(quiet, first_frame=1024 * 12 + lost), end_s + 5.064)
    assert long.new_stream and long.gap and long.lost_frames == lost
    assert long.lost_from_s == pytest.approx(end_s)
    assert long.anchor_s == pytest.approx(end_s + 5.0)
    assert audio_input.gaps == 1 and audio_input.loss.lost_frames == 1024 + lost


class Logged(Logger):
    """Also keep errors."""

    def __init__(self):
        super().__init__()
        self.errors = []

    def error(self, text, **_):
        """Keep the text."""
        self.errors.append(text)


def _input(logger, rate_hz=16000):
    return AudioInput(logger, sample_rate_hz=rate_hz, to_rate_hz=16000, max_gap_s=1.0)


def test_audio_at_another_rate_than_declared_is_flagged_once_counted_and_dropped():
    """48 kHz chunks read as 16 kHz (issue 36: scattered azimuths, a false sentence): refused."""
    logger = Logged()
    audio_input = _input(logger)
    chunk = np.zeros((3072, 2), np.int16)            # 64 ms at 48 kHz
    read = [audio_input.read(stereo_to_msg(chunk), 100.0 + (k + 1) * 0.064) is not None
            for k in range(125)]                     # 8 s
    assert len(logger.errors) == 1 and 'sample_rate_hz is 16000' in logger.errors[0]
    assert '48000 frames per second' in logger.errors[0]
    # Refused once the frames run a full queue (50 chunks, 9.6 s at 16 kHz) ahead of the clock
    # plus 5 %: after about 5 s. A queue read at once looks the same before (next test).
    first_refused = read.index(False)
    assert first_refused * 0.064 <= 5.5 and not any(read[first_refused:])
    assert audio_input.dropped_rate_mismatch == 125 - first_refused


def test_a_queue_read_at_once_is_no_rate_mismatch():
    """A node started on a running stream reads its 50 queued chunks at once: no flag."""
    logger = Logged()
    audio_input = _input(logger)
    chunk = np.zeros((1024, 2), np.int16)
    for k in range(50):
        assert audio_input.read(stereo_to_msg(chunk), 100.0 + k * 1e-4) is not None
    for k in range(200):                                 # then 12.8 s at the right pace
        assert audio_input.read(stereo_to_msg(chunk), 100.0 + (k + 1) * 0.064) is not None
    assert logger.errors == [] and audio_input.dropped_rate_mismatch == 0


def test_a_clock_at_zero_is_one_warning_and_no_stamps_from_1970():
    """use_sim_time without /clock: the node clock reads 0; one warning, chunks counted."""
    logger = Logged()
    audio_input = _input(logger)
    chunk = np.zeros((1024, 2), np.int16)
    assert all(audio_input.read(stereo_to_msg(chunk), 0.0) is None for _ in range(5))
    assert audio_input.dropped_no_clock == 5 and len(logger.warnings) == 1
    assert 'no /clock has arrived' in logger.warnings[0]
    assert audio_input.read(stereo_to_msg(chunk), 1000.0).anchor_s > 999.0


def test_chunks_lost_before_the_first_read_are_counted():
    """
    A queue overwritten before the node read it (issue 36: 41 of 99 chunks lost, 0 counted).

    The first chunk read carries counter 41 x 1024, sent after the input began to listen: 41
    chunks lost. A stream running long before the node started is not a loss.
    """
    import time
    chunk = np.zeros((1024, 2), np.int16)
    late = _input(Logged())
    late.started_s = time.monotonic() - 5.0              # listening for 5 s
    late.read(stereo_to_msg(chunk, first_frame=41 * 1024), 10.0)
    assert (late.loss.lost_chunks, late.loss.lost_frames) == (41, 41 * 1024)
    running = _input(Logged())
    running.read(stereo_to_msg(chunk, first_frame=16000 * 600), 10.0)   # 10 min of stream
    assert running.loss.lost_frames == 0


def test_what_a_burst_held_is_dated_as_its_audio_lies_even_across_a_loss():
    """
    Ten 64 ms chunks read at once at 100 s, chunks 3 and 4 lost: each chunk's end, held as read.

    Released, each is dated where its audio lies (the last ends at 100 s): the loss moves the
    anchor on for the audio after it only, so chunks 0-2 are not 128 ms late.
    """
    audio_input = AudioInput(Logger(), sample_rate_hz=16000, to_rate_hz=16000, max_gap_s=1.0)
    for k in (0, 1, 2, 5, 6, 7, 8, 9):
        chunk = audio_input.read(stereo_to_msg(np.zeros((1024, 2), np.int16),
                                               first_frame=1024 * k), 100.0)
        audio_input.hold((k, audio_input.clock.frames / 16000))     # the chunk's end
        assert chunk.burst == (k > 0)
    dated = [(k, anchor_s + end_s) for (k, end_s), anchor_s in audio_input.release()]
    assert [k for k, _ in dated] == [0, 1, 2, 5, 6, 7, 8, 9]
    np.testing.assert_allclose([t for _, t in dated],
                               [100.0 - (9 - k) * 1024 / 16000 for k, _ in dated], atol=1e-9)
    assert audio_input.release() == []


def test_a_bag_played_fast_counts_what_it_lost_before_the_first_read():
    """
    At 4x, 10 s of the bag go out in 2.5 s: a loss longer than the steady time listened.

    The node clock (sim time: the bag's) since the node's ready moment bounds it instead; a
    stream that ran before the node listened is still no loss.
    """
    import time
    chunk = np.zeros((1024, 2), np.int16)
    fast = _input(Logged())
    fast.started_s = time.monotonic() - 2.6              # listening for 2.6 s of the steady clock
    fast.listening(1000.0)                               # ready at the bag's start
    fast.read(stereo_to_msg(chunk, first_frame=160 * 1024), 1000.0 + 161 * 0.064)
    assert (fast.loss.lost_chunks, fast.loss.lost_frames) == (160, 160 * 1024)
    running = _input(Logged())
    running.listening(1000.0)
    running.read(stereo_to_msg(chunk, first_frame=16000 * 600), 1000.5)
    assert running.loss.lost_frames == 0


def test_chunks_dropped_before_the_clock_runs_are_not_counted_lost_as_well():
    """Chunks refused for a clock at 0 are counted there; the next one read lost nothing."""
    import time
    chunk = np.zeros((1024, 2), np.int16)
    audio_input = _input(Logged())
    audio_input.started_s = time.monotonic() - 5.0
    for k in range(3):
        assert audio_input.read(stereo_to_msg(chunk, first_frame=k * 1024), 0.0) is None
    assert audio_input.read(stereo_to_msg(chunk, first_frame=3 * 1024), 1000.0) is not None
    assert audio_input.dropped_no_clock == 3 and audio_input.loss.lost_frames == 0
