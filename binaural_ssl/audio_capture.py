"""
Stereo audio sources for ``audio_capture_node``: a sound card, or a file played in real time.

Both deliver ``(frames, 2)`` int16 chunks (channel 0 = left ear) of ``chunk_frames`` to a
callback from their own thread, and count what they lose (``overflows``: the sound card's
input overruns, xruns). ``DeviceSource`` reads the card through PortAudio (``sounddevice``),
at its own rate and resampled when it cannot record at the capture rate; ``FileSource`` reads
a stereo file block by block at the pace of its own clock, resampled to the capture rate, so
that everything after the device read is the same code path as on the robot.
"""

from collections.abc import Callable
import threading
import time

from binaural_ssl.audio import stereo_blocks, to_float32, to_int16
from binaural_ssl.audio_stream import StreamingResampler
from binaural_ssl.errors import AudioFormatError, AuditionError
import numpy as np
import numpy.typing as npt

Chunk = npt.NDArray[np.int16]
START_POLL_S = 0.02   # how often a file source waiting to start checks


class Rechunker:
    """Resample float32 ``(n, 2)`` blocks and cut them into int16 chunks of ``chunk_frames``."""

    def __init__(self, *, from_rate_hz: int, to_rate_hz: int, chunk_frames: int) -> None:
        self._resampler = (None if from_rate_hz == to_rate_hz else
                           StreamingResampler(from_rate_hz=from_rate_hz, to_rate_hz=to_rate_hz))
        self._chunk = chunk_frames
        self._pending = np.zeros((0, 2), np.float32)

    def push(self, block: npt.NDArray[np.float32]) -> list[Chunk]:
        """Take one block; return the chunks now complete."""
        if self._resampler is not None:
            block = self._resampler.process(block)
        self._pending = np.concatenate([self._pending, block])
        count = self._pending.shape[0] // self._chunk
        chunks = [to_int16(self._pending[k * self._chunk:(k + 1) * self._chunk])
                  for k in range(count)]
        self._pending = self._pending[count * self._chunk:]
        return chunks

    def rest(self) -> list[Chunk]:
        """Return what is left as one short chunk (none if nothing is)."""
        rest, self._pending = self._pending, self._pending[:0]
        return [to_int16(rest)] if rest.shape[0] else []


def find_input_device(device: str):
    """
    Return the PortAudio device for ``device`` (an index, or part of a name; '' = default).

    Raises ``AudioFormatError`` in one line naming the input devices there are.
    """
    import sounddevice

    try:
        devices = list(sounddevice.query_devices())
    except sounddevice.PortAudioError as exc:
        raise AudioFormatError(f'no sound card found: {exc}') from None
    inputs = [(i, d['name']) for i, d in enumerate(devices) if d['max_input_channels'] >= 2]
    names = ', '.join(f'{i}: {name}' for i, name in inputs) or 'none'
    if device == '':
        if not inputs:
            raise AudioFormatError(f'no input device with two channels (devices: {names})')
        return None
    if device.isascii() and device.isdigit():     # '²'.isdigit(), but int('²') fails
        if int(device) not in {i for i, _ in inputs}:
            raise AudioFormatError(f'no two-channel input device {device} (there are: {names})')
        return int(device)
    # An exact name wins over the names it is part of ('default' beside 'sysdefault').
    matches = ([i for i, name in inputs if device.lower() == name.lower()]
               or [i for i, name in inputs if device.lower() in name.lower()])
    if len(matches) != 1:
        what = 'no' if not matches else 'more than one'
        raise AudioFormatError(f'{what} two-channel input device named like {device!r} '
                               f'(there are: {names})')
    return matches[0]


class DeviceSource:
    """
    Capture two channels from a sound card (PortAudio) in chunks of ``chunk_frames``.

    A card that cannot record at ``sample_rate_hz`` (many record only 44.1 or 48 kHz) records
    at its default rate, ``device_rate_hz``, resampled. A stream that ends by itself (the card
    unplugged, its sound server gone) reaches ``on_error`` as one line, from PortAudio's
    thread.
    """

    def __init__(self, device: str, *, sample_rate_hz: int, chunk_frames: int,
                 on_chunk: Callable[[Chunk], None], on_error: Callable[[str], None]) -> None:
        import sounddevice

        index = find_input_device(device)
        info = sounddevice.query_devices(index, 'input')
        name = info['name']
        refused = []
        for rate in dict.fromkeys([sample_rate_hz, round(info['default_samplerate'])]):
            try:
                sounddevice.check_input_settings(device=index, channels=2, dtype='int16',
                                                 samplerate=rate)
                break
            except (sounddevice.PortAudioError, ValueError) as exc:
                refused.append(f'{rate} Hz ({exc})')
        else:
            raise AudioFormatError(f'the input device {name!r} cannot record 2 channels at '
                                   f'{" or ".join(refused)}')
        self.device_rate_hz = rate
        self.overflows = 0
        self._closing = False
        chunker = Rechunker(from_rate_hz=rate, to_rate_hz=sample_rate_hz,
                            chunk_frames=chunk_frames)

        def callback(indata, frames, time_info, status) -> None:
            if status.input_overflow:
                self.overflows += 1
            if rate == sample_rate_hz:
                on_chunk(indata.copy())
                return
            for chunk in chunker.push(to_float32(indata)):
                on_chunk(chunk)

        def finished() -> None:
            if not self._closing:
                on_error(f'the input device {name!r} stopped delivering audio (unplugged, or '
                         'its sound server ended)')
        self._stream = sounddevice.InputStream(
            device=index, channels=2, dtype='int16', samplerate=rate,
            blocksize=round(chunk_frames * rate / sample_rate_hz), callback=callback,
            finished_callback=finished)
        self._stream.start()

    def close(self) -> None:
        """Stop capturing."""
        self._closing = True
        self._stream.stop()
        self._stream.close()


class FileSource:
    """
    Play a stereo file in real time as if a sound card recorded it.

    A file shorter than one chunk (at the capture rate) is refused at start-up. With
    ``start_when`` the playing thread first waits (up to ``start_timeout_s``) for it to hold,
    e.g. for a subscriber to be matched so that nothing of the file is lost at the start,
    then calls ``on_start(held)``. Each chunk is paced by its own length, a short last chunk
    included. An error while playing (a NaN sample, the file gone while looping) ends the
    thread and reaches ``on_error`` as one line; without ``on_error`` it is raised there.
    """

    def __init__(self, path: str, *, sample_rate_hz: int, chunk_frames: int,
                 on_chunk: Callable[[Chunk], None], loop: bool = False,
                 on_end: Callable[[], None] | None = None,
                 on_error: Callable[[str], None] | None = None,
                 start_when: Callable[[], bool] | None = None, start_timeout_s: float = 0.0,
                 on_start: Callable[[bool], None] | None = None) -> None:
        import soundfile

        self._path, self._rate, self._chunk = path, sample_rate_hz, chunk_frames
        self._on_chunk, self._on_end, self._loop = on_chunk, on_end, loop
        self._on_error, self._on_start = on_error, on_start
        self._start_when, self._start_timeout_s = start_when, start_timeout_s
        rate, blocks = stereo_blocks(path)  # a bad file fails here, in one line, before the thread
        blocks.close()
        frames = soundfile.info(str(path)).frames
        if frames * sample_rate_hz < chunk_frames * rate:
            raise AudioFormatError(
                f'{path}: {frames} frames ({1e3 * frames / rate:.1f} ms) is shorter than one '
                f'chunk ({chunk_frames} frames at {sample_rate_hz} Hz, '
                f'{1e3 * chunk_frames / sample_rate_hz:.1f} ms)')
        self.overflows = 0       # a file never overruns; kept for the node's counters
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name='file_source', daemon=True)
        self._thread.start()

    def _chunks(self):
        rate, blocks = stereo_blocks(self._path)
        chunker = Rechunker(from_rate_hz=rate, to_rate_hz=self._rate, chunk_frames=self._chunk)
        for block in blocks:
            yield from chunker.push(block)
        yield from chunker.rest()

    def _run(self) -> None:
        try:
            self._play()
        except Exception as exc:   # noqa: B902 - any failure of the thread is reported
            if self._on_error is None:
                raise
            what = str(exc) if isinstance(exc, AuditionError) else \
                f'{self._path}: {type(exc).__name__}: {exc}'
            self._on_error(f'the file source stopped playing: {what}')

    def _play(self) -> None:
        if self._start_when is not None:
            deadline_s = time.monotonic() + self._start_timeout_s
            while not self._start_when() and time.monotonic() < deadline_s:
                if self._stop.wait(START_POLL_S):
                    return
            held = self._start_when()
            if self._on_start is not None:
                self._on_start(held)
        next_s = time.monotonic()
        while not self._stop.is_set():
            played = 0
            for chunk in self._chunks():
                next_s += chunk.shape[0] / self._rate    # "recorded" once its time has passed
                if self._stop.wait(max(0.0, next_s - time.monotonic())):
                    return
                self._on_chunk(chunk)
                played += 1
            if not played:          # never after the start-up check; no busy loop if it did
                raise AudioFormatError(f'{self._path}: the file gave no audio chunk')
            if not self._loop:
                break
        if self._on_end is not None:
            self._on_end()

    def close(self) -> None:
        """Stop playing."""
        self._stop.set()
        self._thread.join(timeout=2.0)
