"""The capture sources: a file played at its real pace and rate; a missing card in one line."""

import threading
import time

from binaural_ssl.audio import stereo_blocks, write_wav
from binaural_ssl.audio_capture import FileSource, find_input_device
from binaural_ssl.errors import AudioFormatError
import numpy as np
import pytest


def test_a_file_plays_in_real_time_at_the_capture_rate(tmp_path, rng):
    """0.5 s at 44.1 kHz: 16 kHz int16 chunks of the asked size, over about 0.5 s."""
    path = tmp_path / 'a.wav'
    write_wav(path, 0.1 * rng.standard_normal((22050, 2)), 44100)
    chunks, arrivals, done = [], [], threading.Event()

    def on_chunk(chunk):
        chunks.append(chunk)
        arrivals.append(time.monotonic())

    started = time.monotonic()
    source = FileSource(str(path), sample_rate_hz=16000, chunk_frames=1024,
                        on_chunk=on_chunk, on_end=done.set)
    assert done.wait(30.0)
    source.close()
    assert all(c.dtype == np.int16 and c.shape[1] == 2 for c in chunks)
    assert {c.shape[0] for c in chunks[:-1]} == {1024}
    assert abs(sum(c.shape[0] for c in chunks) - 8000) < 64
    # Real time: no chunk comes before its audio has passed since the start (a loaded
    # machine may only make it later, so there is no upper bound here).
    recorded_s = np.cumsum([c.shape[0] for c in chunks]) / 16000
    assert all(t - started >= 0.99 * r for t, r in zip(arrivals, recorded_s))


def test_bad_sources_are_one_line():
    """A file that is not audio and a card that is not there: AudioFormatError, no thread."""
    with pytest.raises(AudioFormatError, match='no such file'):
        FileSource('/nonexistent.wav', sample_rate_hz=16000, chunk_frames=1024,
                   on_chunk=print)
    with pytest.raises(AudioFormatError, match="named like 'no-such-card'"):
        find_input_device('no-such-card')


def _wait(predicate, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)
    return True


def test_a_nan_sample_while_playing_is_one_error_line(tmp_path, monkeypatch):
    """A NaN past the first block: on_error gets one line naming the file; the thread ends."""
    import soundfile

    from binaural_ssl import audio_capture

    audio = np.full((4000, 2), 0.1, np.float32)
    audio[3000, 0] = np.nan
    path = tmp_path / 'nan.wav'
    soundfile.write(str(path), audio, 16000, subtype='FLOAT')
    monkeypatch.setattr(audio_capture, 'stereo_blocks',
                        lambda p: stereo_blocks(p, block_frames=1600))
    errors, chunks = [], []
    source = FileSource(str(path), sample_rate_hz=16000, chunk_frames=160,
                        on_chunk=chunks.append, on_error=errors.append)
    assert _wait(lambda: errors)
    source.close()
    assert not source._thread.is_alive()
    assert len(errors) == 1 and '\n' not in errors[0] and str(path) in errors[0], errors
    assert 'finite' in errors[0] or 'NaN' in errors[0], errors
    assert sum(c.shape[0] for c in chunks) == 1600       # the first block played, then it stopped


def test_a_looping_file_deleted_is_one_error_line(tmp_path):
    """The file removed while looping: the next pass reports it once, no traceback."""
    path = tmp_path / 'gone.wav'
    write_wav(path, np.full((800, 2), 0.1), 16000)
    errors, chunks = [], []
    source = FileSource(str(path), sample_rate_hz=16000, chunk_frames=160,
                        on_chunk=chunks.append, on_error=errors.append, loop=True)
    assert _wait(lambda: chunks)
    path.unlink()
    assert _wait(lambda: errors)
    source.close()
    assert len(errors) == 1 and 'no such file' in errors[0], errors


@pytest.mark.parametrize('frames, rate', [(1, 44100), (10, 16000), (1023, 16000)])
def test_a_file_shorter_than_one_chunk_is_refused(tmp_path, frames, rate):
    """One frame at 44.1 kHz would loop without a chunk, spinning a core: refused in one line."""
    path = tmp_path / 'short.wav'
    write_wav(path, np.full((frames, 2), 0.1), rate)
    with pytest.raises(AudioFormatError, match='shorter than one chunk'):
        FileSource(str(path), sample_rate_hz=16000, chunk_frames=1024, on_chunk=print,
                   loop=True)


def test_a_short_looping_file_plays_in_real_time(tmp_path):
    """1.1 chunks looped (chunks of 1024 and 102 frames): each paced by its own length."""
    path = tmp_path / 'short.wav'
    write_wav(path, np.full((1126, 2), 0.1), 16000)
    chunks = []
    started = time.monotonic()
    source = FileSource(str(path), sample_rate_hz=16000, chunk_frames=1024,
                        on_chunk=chunks.append, loop=True)
    assert _wait(lambda: len(chunks) >= 20)
    elapsed = time.monotonic() - started
    source.close()
    played_s = sum(c.shape[0] for c in chunks[:20]) / 16000    # 0.70 s; 1.28 s of wall before
    assert played_s - 0.05 < elapsed < played_s + 0.25, (played_s, elapsed)


def test_a_file_waits_to_start_until_asked_then_says_so(tmp_path):
    """start_when: nothing plays before it holds; past start_timeout_s it plays anyway."""
    path = tmp_path / 'a.wav'
    write_wav(path, np.full((1600, 2), 0.1), 16000)
    matched, starts, chunks = threading.Event(), [], []
    source = FileSource(str(path), sample_rate_hz=16000, chunk_frames=160,
                        on_chunk=chunks.append, start_when=matched.is_set,
                        start_timeout_s=30.0, on_start=starts.append)
    time.sleep(0.3)
    assert chunks == [] and starts == []
    matched.set()
    assert _wait(lambda: len(chunks) == 10)
    source.close()
    assert starts == [True]
    starts, chunks = [], []
    source = FileSource(str(path), sample_rate_hz=16000, chunk_frames=160,
                        on_chunk=chunks.append, start_when=lambda: False,
                        start_timeout_s=0.2, on_start=starts.append)
    assert _wait(lambda: len(chunks) == 10)
    source.close()
    assert starts == [False]


def test_a_device_of_unicode_digits_is_one_line():
    """device:=² is a digit to str.isdigit() but no index: the named-like error, not int()."""
    with pytest.raises(AudioFormatError, match="named like '²'"):
        find_input_device('²')


def test_an_exact_device_name_wins_over_longer_names(monkeypatch):
    """On ALSA, PortAudio lists 'sysdefault' beside 'default': device:=default is 'default'."""
    import sounddevice

    names = ['HDA Intel PCH: ALC892 Analog (hw:0,0)', 'sysdefault', 'pulse', 'default']
    monkeypatch.setattr(sounddevice, 'query_devices',
                        lambda: [{'name': n, 'max_input_channels': 2} for n in names])
    assert find_input_device('default') == 3
    assert find_input_device('DEFAULT') == 3
    assert find_input_device('hw:0') == 0
    with pytest.raises(AudioFormatError, match="more than one .* named like 'def'"):
        find_input_device('def')
