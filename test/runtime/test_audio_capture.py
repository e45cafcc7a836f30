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


class _FakeStream:
    """A PortAudio input stream that a test drives by calling its callback."""

    def __init__(self, streams, **settings):
        self.settings = settings
        streams.append(self)

    def start(self):
        pass

    def stop(self):
        self.settings['finished_callback']()       # as PortAudio does once a stream stops

    def close(self):
        pass


@pytest.fixture
def card_of_48k_only(monkeypatch):
    """Give the streams opened on a fake card that records 44.1 or 48 kHz (48 kHz default)."""
    import sounddevice

    def check_input_settings(*, samplerate, **settings):
        if samplerate not in (44100, 48000):
            raise sounddevice.PortAudioError('Invalid sample rate [PaErrorCode -9997]')
    device = {'name': 'USB Audio: - (hw:1,0)', 'max_input_channels': 2,
              'default_samplerate': 48000.0}
    streams = []
    monkeypatch.setattr(sounddevice, 'query_devices', lambda *index: [device] if not index
                        else device)
    monkeypatch.setattr(sounddevice, 'check_input_settings', check_input_settings)
    monkeypatch.setattr(sounddevice, 'InputStream',
                        lambda **settings: _FakeStream(streams, **settings))
    return streams


def test_a_card_that_cannot_record_at_the_rate_is_resampled(card_of_48k_only):
    """16 kHz asked of a 48 kHz card: it records at 48 kHz; 16 kHz chunks of the asked size."""
    from types import SimpleNamespace

    from binaural_ssl.audio import resample
    from binaural_ssl.audio_capture import DeviceSource

    chunks, errors = [], []
    source = DeviceSource('USB', sample_rate_hz=16000, chunk_frames=1024,
                          on_chunk=chunks.append, on_error=errors.append)
    stream, = card_of_48k_only
    assert source.device_rate_hz == 48000
    assert stream.settings['samplerate'] == 48000 and stream.settings['blocksize'] == 3072
    t = np.arange(48000) / 48000
    tone = (0.25 * np.sin(2 * np.pi * 440 * t)[:, None] * [1, -1]).astype(np.float32)
    recorded = np.round(tone * 32768).astype(np.int16)
    for k in range(15):
        stream.settings['callback'](recorded[3072 * k:3072 * (k + 1)], 3072, None,
                                    SimpleNamespace(input_overflow=k == 3))
    assert source.overflows == 1
    assert all(c.dtype == np.int16 and c.shape == (1024, 2) for c in chunks)
    assert len(chunks) == 14                   # 15 blocks of 64 ms, less the resampler's delay
    got = np.concatenate(chunks).astype(np.float32) / 32768
    want = resample(tone[:15 * 3072], from_rate_hz=48000, to_rate_hz=16000)[:got.shape[0]]
    assert np.max(np.abs(got - want)) < 1e-3
    source.close()
    assert errors == []                        # stopped by close(): not a failure


def test_a_card_that_refuses_both_rates_is_one_line(card_of_48k_only, monkeypatch):
    """The asked rate and the default refused: one line naming the card and both rates."""
    import sounddevice

    from binaural_ssl.audio_capture import DeviceSource

    def refuse(**settings):
        raise sounddevice.PortAudioError('Invalid number of channels [PaErrorCode -9998]')
    monkeypatch.setattr(sounddevice, 'check_input_settings', refuse)
    with pytest.raises(AudioFormatError) as error:
        DeviceSource('USB', sample_rate_hz=16000, chunk_frames=1024, on_chunk=print,
                     on_error=print)
    assert str(error.value) == (
        "the input device 'USB Audio: - (hw:1,0)' cannot record 2 channels at 16000 Hz "
        '(Invalid number of channels [PaErrorCode -9998]) or 48000 Hz (Invalid number of '
        'channels [PaErrorCode -9998])')
    assert card_of_48k_only == []
