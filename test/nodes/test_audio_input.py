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
