"""The capture sources: a file played at its real pace and rate; a missing card in one line."""

import threading
import time

from binaural_ssl.audio import write_wav
from binaural_ssl.audio_capture import FileSource, find_input_device
from binaural_ssl.errors import AudioFormatError
import numpy as np
import pytest


def test_a_file_plays_in_real_time_at_the_capture_rate(tmp_path, rng):
    """0.5 s at 44.1 kHz: 16 kHz int16 chunks of the asked size, over about 0.5 s."""
    path = tmp_path / 'a.wav'
    write_wav(path, 0.1 * rng.standard_normal((22050, 2)), 44100)
    chunks, done = [], threading.Event()
    started = time.monotonic()
    source = FileSource(str(path), sample_rate_hz=16000, chunk_frames=1024,
                        on_chunk=chunks.append, on_end=done.set)
    assert done.wait(5.0)
    elapsed = time.monotonic() - started
    source.close()
    assert all(c.dtype == np.int16 and c.shape[1] == 2 for c in chunks)
    assert {c.shape[0] for c in chunks[:-1]} == {1024}
    assert abs(sum(c.shape[0] for c in chunks) - 8000) < 64
    assert 0.4 < elapsed < 1.5


def test_bad_sources_are_one_line():
    """A file that is not audio and a card that is not there: AudioFormatError, no thread."""
    with pytest.raises(AudioFormatError, match='no such file'):
        FileSource('/nonexistent.wav', sample_rate_hz=16000, chunk_frames=1024,
                   on_chunk=print)
    with pytest.raises(AudioFormatError, match="named like 'no-such-card'"):
        find_input_device('no-such-card')
