"""
Audio validation, wav reading and resampling shared by every entry point.

Arrays are ``(frames, 2)`` with channel 0 = left ear and channel 1 = right ear
(docs/interfaces.md); samples are float32 in [-1, 1] unless a function says otherwise.
"""

from collections.abc import Iterator
from math import gcd
from pathlib import Path

from binaural_ssl.errors import AudioFormatError, ParameterError
from binaural_ssl.ranges import Range
import numpy as np
import numpy.typing as npt

LEFT, RIGHT = 0, 1
SAMPLE_RATE = Range(8000, 192000, 'Hz', 'audio sample rate')
"""The sample rates every entry point accepts (``validate_sample_rate``)."""


def validate_sample_rate(sample_rate_hz: float) -> int:
    """Return the rate as int, or raise ``ParameterError`` naming the bound."""
    if not np.isfinite(sample_rate_hz) or int(sample_rate_hz) != sample_rate_hz:
        raise ParameterError(f'sample rate must be a whole number of Hz, got {sample_rate_hz}')
    return SAMPLE_RATE.check('sample rate', int(sample_rate_hz))


def validate_stereo(audio: npt.ArrayLike, *, name: str = 'audio',
                    allow_empty: bool = False) -> npt.NDArray[np.float32]:
    """
    Check a ``(frames, 2)`` signal and return it as float32 in [-1, 1].

    int16 input is scaled by 1/32768; float input is taken as is. Raises
    ``AudioFormatError`` for a wrong type, shape, channel count, or non-finite samples.
    """
    if not isinstance(audio, np.ndarray):
        raise AudioFormatError(f'{name} must be a numpy array, got {type(audio).__name__}')
    if audio.ndim != 2 or audio.shape[1] != 2:
        channels = 1 if audio.ndim == 1 else (audio.shape[1] if audio.ndim == 2 else None)
        raise AudioFormatError(
            f'{name} must have shape (frames, 2) (left, right ear), got shape {audio.shape}'
            + (f' ({channels} channel(s))' if channels is not None else ''))
    if audio.shape[0] == 0 and not allow_empty:
        raise AudioFormatError(f'{name} is empty (0 frames)')
    return to_float32(audio, name=name)


def to_float32(audio: npt.NDArray, *, name: str = 'audio') -> npt.NDArray[np.float32]:
    """Convert int16/int32/float audio to float32 in [-1, 1], rejecting NaN and inf."""
    if audio.dtype == np.int16:
        return audio.astype(np.float32) / 32768.0
    if audio.dtype == np.int32:
        return (audio.astype(np.float64) / 2147483648.0).astype(np.float32)
    if not np.issubdtype(audio.dtype, np.floating):
        raise AudioFormatError(f'{name} must be int16, int32 or float, got dtype {audio.dtype}')
    out = np.asarray(audio, dtype=np.float32)
    if not np.all(np.isfinite(out)):
        raise AudioFormatError(f'{name} holds NaN or infinite samples')
    return out


def to_int16(audio: npt.NDArray[np.floating]) -> npt.NDArray[np.int16]:
    """Float audio in [-1, 1] to int16, clipping out-of-range samples."""
    return np.clip(np.round(np.asarray(audio) * 32768.0), -32768, 32767).astype(np.int16)


def resample(audio: npt.NDArray, *, from_rate_hz: int, to_rate_hz: int) -> npt.NDArray[np.float32]:
    """Polyphase resampling along axis 0 (anti-aliased), float32 out."""
    if from_rate_hz == to_rate_hz:
        return np.asarray(audio, dtype=np.float32)
    # Imported here: scipy.signal takes about a second to import, and most importers of this
    # module (every node) never resample.
    import scipy.signal

    divisor = gcd(int(from_rate_hz), int(to_rate_hz))
    out = scipy.signal.resample_poly(audio, int(to_rate_hz) // divisor,
                                     int(from_rate_hz) // divisor, axis=0)
    return out.astype(np.float32)


def regular_file(path: str | Path) -> Path:
    """Return ``path``, or raise ``AudioFormatError``: missing, or not a regular file."""
    path = Path(path)
    if not path.exists():
        raise AudioFormatError(f'{path}: no such file')
    if not path.is_file():
        raise AudioFormatError(f'{path}: not a regular file (a directory, FIFO or device)')
    return path


def read_two_channel_file(path: str | Path, *,
                          dtype: str = 'float32') -> tuple[npt.NDArray, int]:
    """
    Read a 2-channel audio file (wav/flac/ogg) as ``(array (frames, 2), rate_hz)``.

    Raises ``AudioFormatError`` with one clear line for a missing or unreadable file or a
    channel count other than 2. The rate and the samples are not checked here.
    """
    import soundfile

    path = regular_file(path)
    try:
        data, rate = soundfile.read(str(path), dtype=dtype, always_2d=True)
    except (RuntimeError, soundfile.LibsndfileError) as exc:
        raise AudioFormatError(f'{path}: not a readable audio file ({exc})') from None
    if data.shape[1] != 2:
        raise AudioFormatError(
            f'{path}: expected 2 channels (left, right ear), got {data.shape[1]}')
    return data, int(rate)


CLIP_LEVEL = 32767 / 32768
"""Full scale of 16-bit audio as float: a sample at or above it in magnitude has clipped."""


def is_clipped(audio: npt.NDArray[np.float32]) -> bool:
    """Return True when more than 1 % of the samples sit at full scale (the input clipped)."""
    return np.count_nonzero(np.abs(audio) >= CLIP_LEVEL) > audio.size // 100


BLOCK_FRAMES = 1 << 16
"""Frames per block of ``stereo_blocks`` (4 s at 16 kHz): memory does not grow with a file."""


def stereo_blocks(path: str | Path, *, block_frames: int = BLOCK_FRAMES
                  ) -> tuple[int, Iterator[npt.NDArray[np.float32]]]:
    """
    Open a 2-channel audio file for streaming: ``(rate_hz, blocks of float32 (n, 2))``.

    The file is checked before the first block (one ``AudioFormatError`` line for a missing
    or unreadable file, a FIFO or device, a channel count other than 2, no frames, a rate
    out of range); each block is checked as it is read (non-finite samples), so a file of any
    length is read with the memory of one block.
    """
    import soundfile

    path = regular_file(path)
    try:
        handle = soundfile.SoundFile(str(path))
    except (RuntimeError, soundfile.LibsndfileError) as exc:
        raise AudioFormatError(f'{path}: not a readable audio file ({exc})') from None
    if handle.channels != 2:
        handle.close()
        raise AudioFormatError(
            f'{path}: expected 2 channels (left, right ear), got {handle.channels}')
    if handle.frames == 0:
        handle.close()
        raise AudioFormatError(f'{path}: the file holds no audio (0 frames)')
    try:
        rate = validate_sample_rate(handle.samplerate)
    except ParameterError:
        handle.close()
        raise

    def blocks() -> Iterator[npt.NDArray[np.float32]]:
        with handle:
            while True:
                try:
                    block = handle.read(block_frames, dtype='float32', always_2d=True)
                except (RuntimeError, soundfile.LibsndfileError) as exc:
                    raise AudioFormatError(f'{path}: unreadable audio ({exc})') from None
                if block.shape[0] == 0:
                    return
                yield validate_stereo(block, name=str(path))
    return rate, blocks()


def read_stereo_wav(path: str | Path) -> tuple[npt.NDArray[np.float32], int]:
    """
    Read a 2-channel audio file (wav/flac/ogg) as ``(float32 (frames, 2), rate_hz)``.

    Raises ``AudioFormatError`` with one clear line for a missing, unreadable, mono,
    multi-channel, empty or non-finite file.
    """
    data, rate = read_two_channel_file(path)
    if data.shape[0] == 0:
        raise AudioFormatError(f'{path}: the file holds no audio (0 frames)')
    return validate_stereo(data, name=str(path)), validate_sample_rate(rate)


def write_wav(path: str | Path, audio: npt.NDArray, sample_rate_hz: int) -> None:
    """Write float audio as 16-bit PCM wav (clipping beyond full scale)."""
    import soundfile

    soundfile.write(str(path), to_int16(audio), int(sample_rate_hz), subtype='PCM_16')
