"""The frame counter a relay derives from header stamps: losses show, jitter does not."""

from binaural_ssl.audio_stream import FrameLoss, StampedFrameCounter
import numpy as np

RATE_HZ = 16000
CHUNK = 512                      # 32 ms
CHUNK_NS = CHUNK * 1_000_000_000 // RATE_HZ


def test_consecutive_chunks_count_on_and_a_missing_one_is_skipped():
    """Chunks 0-4 then 6-9: the counter jumps by one chunk where chunk 5 never came."""
    counter = StampedFrameCounter(sample_rate_hz=RATE_HZ)
    firsts = [counter.push(10**9 + k * CHUNK_NS, CHUNK) for k in range(10) if k != 5]
    assert firsts == [k * CHUNK for k in range(10) if k != 5]
    assert counter.lost_frames == CHUNK
    loss = FrameLoss()
    assert [loss.push(f, CHUNK) for f in firsts] == [0] * 5 + [CHUNK] + [0] * 3


def test_stamp_jitter_below_a_quarter_chunk_never_counts(rng):
    """Stamps jittered by up to 24 % of a chunk: the counter runs on without a loss."""
    counter = StampedFrameCounter(sample_rate_hz=RATE_HZ)
    jitter = rng.uniform(-0.24, 0.24, 200) * CHUNK_NS
    firsts = [counter.push(int(10**9 + k * CHUNK_NS + j), CHUNK) for k, j in enumerate(jitter)]
    assert np.ptp(np.diff(jitter)) > 0.8 * CHUNK_NS      # consecutive stamps differ that much
    assert firsts == list(range(0, 200 * CHUNK, CHUNK)) and counter.lost_frames == 0


def test_unset_or_backward_stamps_count_nothing():
    """A driver that stamps 0, or a clock that jumps back, gives plain consecutive counts."""
    counter = StampedFrameCounter(sample_rate_hz=RATE_HZ)
    stamps = [0, 0, 5 * 10**9, 4 * 10**9, 0, 7 * 10**9]
    assert [counter.push(s, CHUNK) for s in stamps] == list(np.arange(6) * CHUNK)
    assert counter.lost_frames == 0
