"""
The audio rate of a bag: given (its metadata, its messages, a parameter) or measured, and agreeing.

``Int16MultiArray`` carries no rate, and a bag played at the wrong one gives scattered azimuths
and sentences "recognized" from garbage. So the rate is measured from the frames the bag's
audio topic carries against the bag clock; a rate given by the user, by the bag's metadata
(``binaural_ssl.sample_rate_hz``, written by ``binaural-ssl bag record``) or by its audio_common
messages (ros-drivers' ``AudioInfo``, mgonzs13's ``AudioStamped.audio.info``; read by the
definitions the bag holds) must agree with it within ``RATE_TOLERANCE``; with none given, the
measured rate is taken if it lies that close to a common audio rate. Anything else is one
``DataFormatError`` line.
"""

from pathlib import Path

from binaural_ssl.audio import validate_sample_rate
from binaural_ssl.bag.read import bag_info, read_bag
from binaural_ssl.bag.topics import AUDIO_TOPIC
from binaural_ssl.errors import DataFormatError

RATE_TOLERANCE = 0.05
"""Largest relative disagreement between a given and a measured rate (a few percent: the
recorder's stamps jitter by a chunk or so over a short bag)."""
MIN_MEASURE_S = 1.0
"""Shortest span of audio stamps a rate is measured over."""
COMMON_RATES_HZ = (8000, 11025, 16000, 22050, 24000, 32000, 44100, 48000, 88200, 96000,
                   176400, 192000)
METADATA_KEY = 'binaural_ssl.sample_rate_hz'
AUDIO_COMMON = 'audio_common_msgs/msg/'


def _audio(path: str | Path, topics: list[str]) -> tuple[list[int], list[int], set[int]]:
    """
    Return the stamps and frame counts of the audio chunks on ``topics``, and the rates declared.

    ``/audio/stereo`` declares none; ros-drivers' ``AudioInfo`` gives the rate and channels of
    the ``AudioDataStamped`` chunks after it (2 channels before the first), mgonzs13's
    ``AudioStamped`` its own.
    """
    stamps, frames, declared = [], [], set()
    channels = 2
    for _, stamp, msg in read_bag(path, topics=topics, bag_types=True):
        msgtype = msg.__msgtype__
        if msgtype == f'{AUDIO_COMMON}AudioInfo':            # ros-drivers': no chunk
            declared.add(int(msg.sample_rate))
            channels = max(int(msg.channels), 1)
            continue
        if msgtype == f'{AUDIO_COMMON}AudioDataStamped':     # int16 bytes
            count = len(msg.audio.data) // (2 * channels)
        elif msgtype == f'{AUDIO_COMMON}AudioStamped':
            info = msg.audio.info
            declared.add(int(info.rate))
            count = len(msg.audio.audio_data.int16_data) // max(int(info.channels), 1)
        else:                                               # Int16MultiArray, L,R
            count = len(msg.data) // 2
        stamps.append(stamp)
        frames.append(count)
    return stamps, frames, declared


def measure_rate_hz(path: str | Path, *, topic: str = AUDIO_TOPIC) -> tuple[float, float] | None:
    """
    Return ``(frames per second, span in s)`` of ``topic`` against the bag clock, or None.

    A message's stamp is when its last frame arrived, so the frames after the first message
    are counted over the span from the first stamp to the last. None when the span is shorter
    than ``MIN_MEASURE_S``.
    """
    return _measure(*_audio(path, [topic])[:2])


def _measure(stamps: list[int], frames: list[int]) -> tuple[float, float] | None:
    span_s = (stamps[-1] - stamps[0]) / 1e9 if stamps else 0.0
    if span_s < MIN_MEASURE_S:
        return None
    return sum(frames[1:]) / span_s, span_s


def _claimed_rate(path: str | Path, value, source: str) -> int:
    """Return a rate the bag declares as a valid whole number of Hz, or raise one line."""
    try:
        return validate_sample_rate(int(value))
    except ValueError as exc:         # ParameterError is one too
        raise DataFormatError(f'bag {path}: the rate by {source}, {value!r}, is not a '
                              f'valid rate: {exc}') from None


def bag_audio_rate_hz(path: str | Path, *, given_hz: int | None = None,
                      topic: str = AUDIO_TOPIC, info_topic: str | None = None) -> int:
    """
    Return the audio rate of a bag, or raise ``DataFormatError`` (one line) saying why not.

    ``topic`` holds the chunks (``/audio/stereo`` or an audio_common driver's), ``info_topic``
    ros-drivers' ``AudioInfo``. ``given_hz`` (a user's parameter) overrides the bag's metadata;
    either, and the rate the messages declare (which a relay checks every chunk against), must
    agree with the measured rate within ``RATE_TOLERANCE``.
    """
    stamps, frames, declared = _audio(path, [topic] + ([info_topic] if info_topic else []))
    claims = []               # (rate, by what), the first one wins
    if given_hz is not None:
        claims.append((validate_sample_rate(given_hz), 'given'))
    elif (recorded := bag_info(path, verify=False)['custom_data'].get(METADATA_KEY)) is not None:
        by_metadata = f'its metadata ({METADATA_KEY})'
        claims.append((_claimed_rate(path, recorded, by_metadata), by_metadata))
    if len(declared) > 1:
        raise DataFormatError(
            f'bag {path}: its audio messages declare several rates '
            f'({", ".join(map(str, sorted(declared)))} Hz); replay one part at a time')
    by_messages = f'its messages ({info_topic or topic})'
    claims += [(_claimed_rate(path, rate, by_messages), by_messages) for rate in declared]
    measured = _measure(stamps, frames)
    if measured is None:
        if not claims:
            raise DataFormatError(
                f'bag {path}: {topic} spans less than {MIN_MEASURE_S:g} s of bag time, too '
                'short to measure its rate, and no rate is given: give it (sample_rate_hz)')
        return claims[0][0]
    rate, span_s = measured
    for claimed_hz, source in claims:
        if abs(rate / claimed_hz - 1.0) > RATE_TOLERANCE:
            raise DataFormatError(
                f'bag {path}: {topic} carries {rate:.0f} frames per second of bag time '
                f'(measured over {span_s:.1f} s), but its rate is {claimed_hz} Hz by {source}: '
                + ('the relay would refuse every chunk' if source == by_messages else
                   'the audio would be read at the wrong rate; give the right sample_rate_hz'))
    if claims:
        return claims[0][0]
    nearest = min(COMMON_RATES_HZ, key=lambda common: abs(rate / common - 1.0))
    if abs(rate / nearest - 1.0) > RATE_TOLERANCE:
        raise DataFormatError(
            f'bag {path}: {topic} carries {rate:.0f} frames per second of bag time (measured '
            f'over {span_s:.1f} s), no common audio rate, and no rate is given: give it '
            '(sample_rate_hz)')
    return nearest
