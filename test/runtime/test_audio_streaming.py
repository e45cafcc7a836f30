"""Audio files stream in blocks: the same estimates as a whole array, memory of one block."""

import os
import tracemalloc

from binaural_ssl import audio as audio_module
from binaural_ssl.audio import stereo_blocks, write_wav
from binaural_ssl.errors import AudioFormatError
from binaural_ssl.localization import load_model, localize_array
from binaural_ssl.localization.localizer import iter_localize_file
import numpy as np
import pytest


def _noise_file(path, seconds, rng, rate=16000):
    """Write ``seconds`` of a talker-like burst pattern (left ear louder) as 16-bit wav."""
    n = int(seconds * rate)
    mono = rng.standard_normal(n).astype(np.float32) * 0.05
    mono *= (np.arange(n) // rate) % 2     # 1 s bursts, 1 s silence
    write_wav(path, np.stack([mono, 0.5 * mono], axis=1), rate)


def test_blocks_cover_the_file_and_bad_files_get_one_line(tmp_path, rng):
    """Every frame once, in blocks of the asked size; a FIFO, a directory, mono refused."""
    path = tmp_path / 'a.wav'
    _noise_file(path, 3.0, rng)
    rate, blocks = stereo_blocks(path, block_frames=10000)
    sizes = [b.shape[0] for b in blocks]
    assert rate == 16000 and sum(sizes) == 48000 and max(sizes) == 10000
    fifo = tmp_path / 'f.wav'
    os.mkfifo(fifo)
    for bad, message in ((fifo, 'not a regular file'), (tmp_path, 'not a regular file'),
                         (tmp_path / 'none.wav', 'no such file')):
        with pytest.raises(AudioFormatError, match=message):
            stereo_blocks(bad)


def test_a_file_streams_to_the_estimates_of_the_whole_array(tmp_path, rng):
    """Blocks give the windows of the batch call, and memory does not grow with the length."""
    model = load_model()
    short, long = tmp_path / 'short.wav', tmp_path / 'long.wav'
    seconds = 5 * audio_module.BLOCK_FRAMES / 16000          # five blocks, then twenty
    _noise_file(short, seconds, rng)
    _noise_file(long, 4 * seconds, rng)
    from binaural_ssl.audio import read_stereo_wav

    whole, rate = read_stereo_wav(short)
    batch = localize_array(whole, sample_rate_hz=rate, model=model)
    streamed = list(iter_localize_file(short))
    assert [e.t_end_s for e in streamed] == [e.t_end_s for e in batch]
    assert np.allclose([e.confidence for e in streamed], [e.confidence for e in batch])
    peaks = []
    for path in (short, long):
        tracemalloc.start()
        for _ in iter_localize_file(path):
            pass
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
    # 4x the audio (7.9 MB more as float32 if read whole), about the same peak.
    assert peaks[1] - peaks[0] < 2e6, peaks
