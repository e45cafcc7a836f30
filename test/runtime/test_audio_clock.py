"""The audio stream's clock (audio_stream): anchoring, gaps, lost frames, streaming resampling."""

import math

from binaural_ssl.audio_stream import AudioClock, FrameLoss, StreamingResampler
import numpy as np
import pytest
import scipy.signal


def test_streaming_resampler_matches_batch(rng):
    """Chunked output equals batch resample_poly (after the filter's short delay)."""
    for from_rate, to_rate in [(48000, 16000), (44100, 16000), (8000, 16000)]:
        x = rng.standard_normal((from_rate // 2, 2)).astype(np.float32)
        resampler = StreamingResampler(from_rate_hz=from_rate, to_rate_hz=to_rate)
        pieces, start = [], 0
        while start < x.shape[0]:
            size = int(rng.integers(1, 3000))
            pieces.append(resampler.process(x[start:start + size]))
            start += size
        streamed = np.concatenate(pieces)
        divisor = math.gcd(from_rate, to_rate)
        batch = scipy.signal.resample_poly(x, to_rate // divisor, from_rate // divisor, axis=0)
        assert batch.shape[0] - 60 < streamed.shape[0] <= batch.shape[0]
        np.testing.assert_allclose(streamed, batch[:streamed.shape[0]], atol=1e-5)


def test_audio_clock_reanchors_on_gaps_and_backward_jumps():
    """The clock anchors at the first chunk's start and re-anchors on a gap or a jump back."""
    clock = AudioClock(sample_rate_hz=16000, max_gap_s=1.0)
    assert clock.push(10.064, 1024) and clock.anchor_s == pytest.approx(10.0)
    assert not clock.push(10.128, 1024)
    assert not clock.push(10.5, 1024)            # late delivery within the gap tolerance
    assert clock.push(20.0, 1024) and clock.anchor_s == pytest.approx(19.936)
    assert clock.push(5.0, 1024)                 # a bag restarted: time went backwards


def test_audio_clock_never_stamps_audio_after_it_arrived():
    """Queued chunks read at once pull the anchor back: a window never ends after now."""
    clock = AudioClock(sample_rate_hz=16000, max_gap_s=1.0)
    clock.push(10.0, 1024)                       # delivered 0.5 s late, as it turns out:
    for _ in range(8):                           # 8 more chunks queued behind it
        clock.push(10.001, 1024)
        assert clock.anchor_s + clock.frames / 16000 <= 10.001 + 1e-9
    assert clock.anchor_s == pytest.approx(10.001 - 9 * 1024 / 16000)
    assert clock.pulled_back_s == pytest.approx(10.0 - 1024 / 16000 - clock.anchor_s)
    anchor = clock.anchor_s
    assert not clock.push(10.2, 1024)            # then real time again: the anchor stays
    assert clock.anchor_s == anchor
    clock = AudioClock(sample_rate_hz=16000, max_gap_s=1.0)
    clock.push(0.01, 1024)                       # sim time just started: never below 0
    assert clock.anchor_s == 0.0


def test_frame_loss_counts_the_frames_a_counter_skips():
    """Skipped counter values are lost frames; a counter going back is a restart, not a loss."""
    loss = FrameLoss()
    assert loss.push(0, 1024) == 0 and loss.push(1024, 1024) == 0
    assert loss.push(4096, 1024) == 2048                 # two chunks never arrived
    assert (loss.lost_frames, loss.lost_chunks, loss.losses) == (2048, 2, 1)
    assert loss.push(0, 1024) == 0 and loss.restarts == 1   # the publisher restarted
    assert loss.push(None, 1024) == 0 and loss.push(9999, 1024) == 0   # no counter: no loss
    assert loss.push(11023, 512) == 0 and loss.push(12000, 512) == 465
    assert (loss.lost_frames, loss.lost_chunks, loss.losses) == (2048 + 465, 3, 2)


def test_audio_clock_skips_lost_frames():
    """Frames lost in transit move the anchor on: later samples keep their stream time."""
    clock = AudioClock(sample_rate_hz=16000, max_gap_s=1.0)
    clock.push(10.064, 1024)
    clock.skip(2048)                                     # 128 ms lost before the next chunk
    assert not clock.push(10.256, 1024)
    assert clock.anchor_s == pytest.approx(10.128) and clock.end_s == pytest.approx(10.256)


def test_frame_loss_takes_a_jump_beyond_the_bound_as_a_restart():
    """Forged or flapping counters: a jump over an hour of audio is a restart, not a loss."""
    loss = FrameLoss()                                   # an hour at 48 kHz
    assert loss.push(0, 1024) == 0
    for _ in range(100):                                 # flapping between 10^18 and 0
        assert loss.push(10 ** 18, 1024) == 0 and loss.push(0, 1024) == 0
    assert (loss.lost_frames, loss.lost_chunks, loss.losses, loss.restarts) == (0, 0, 0, 200)
    assert loss.push(10 ** 19 - 1, 1024) == 0 and loss.restarts == 201
    hour = FrameLoss(max_lost_frames=3600 * 16000)       # as the nodes make it at 16 kHz
    hour.push(0, 1024)
    assert hour.push(1024 + 3600 * 16000, 1024) == 3600 * 16000   # an hour is still a loss
    assert hour.push(2048 + 2 * 3600 * 16000 + 1, 1024) == 0 and hour.restarts == 1


def test_the_arrival_rate_tells_a_loss_without_a_frame_counter():
    """A quarter of the chunks never arrive: two short windows, the missing frames counted."""
    from binaural_ssl.audio_stream import ArrivalShortfall

    full, lossy = ArrivalShortfall(sample_rate_hz=16000), ArrivalShortfall(sample_rate_hz=16000)
    lost = 0
    for k in range(1, 400):                    # 1024-frame chunks, 64 ms each, ~25 s
        now_s = k * 1024 / 16000
        assert full.push(now_s, 1024) == 0
        if k % 4:
            lost += lossy.push(now_s, 1024)
    assert full.estimated_lost_frames == 0
    missing = 1024 * (399 // 4)
    assert lossy.estimated_lost_frames == lost and 0.6 * missing <= lost <= 1.1 * missing


def test_a_stall_then_a_burst_is_no_loss():
    """Chunks delayed by a busy reader arrive at once: the next window makes up for them."""
    from binaural_ssl.audio_stream import ArrivalShortfall

    shortfall = ArrivalShortfall(sample_rate_hz=16000)
    arrivals = [k * 0.064 for k in range(1, 300)]
    arrivals = [t if not 60 <= k < 100 else 100 * 0.064 for k, t in enumerate(arrivals)]
    assert sum(shortfall.push(t, 1024) for t in arrivals) == 0
