"""
The audio rate of a bag: given (its metadata, a parameter) or measured, and the two agreeing.

``Int16MultiArray`` carries no rate, and a bag played at the wrong one gives scattered azimuths
and sentences "recognized" from garbage. So the rate is measured from the frames the bag's
``/audio/stereo`` carries against the bag clock; a rate given by the bag's metadata
(``binaural_ssl.sample_rate_hz``, written by ``binaural-ssl bag record``) or by the user must
agree with it within ``RATE_TOLERANCE``; with none given, the measured rate is taken if it
lies that close to a common audio rate. Anything else is one ``DataFormatError`` line.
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


def measure_rate_hz(path: str | Path, *, topic: str = AUDIO_TOPIC) -> tuple[float, float] | None:
    """
    Return ``(frames per second, span in s)`` of ``topic`` against the bag clock, or None.

    A message's stamp is when its last frame arrived, so the frames after the first message
    are counted over the span from the first stamp to the last. None when the span is shorter
    than ``MIN_MEASURE_S``.
    """
    stamps, frames = [], []
    for _, stamp, msg in read_bag(path, topics=[topic]):
        stamps.append(stamp)
        frames.append(len(msg.data) // 2)
    span_s = (stamps[-1] - stamps[0]) / 1e9 if stamps else 0.0
    if span_s < MIN_MEASURE_S:
        return None
    return sum(frames[1:]) / span_s, span_s


def bag_audio_rate_hz(path: str | Path, *, given_hz: int | None = None,
                      topic: str = AUDIO_TOPIC) -> int:
    """
    Return the audio rate of a bag, or raise ``DataFormatError`` (one line) saying why not.

    ``given_hz`` (a user's parameter) overrides the bag's metadata; either must agree with
    the measured rate within ``RATE_TOLERANCE``.
    """
    source = 'given'
    if given_hz is None:
        recorded = bag_info(path, verify=False)['custom_data'].get(METADATA_KEY)
        if recorded is not None:
            try:
                given_hz, source = int(recorded), f'its metadata ({METADATA_KEY})'
            except ValueError:
                raise DataFormatError(
                    f'bag {path}: metadata {METADATA_KEY} is not a whole number: '
                    f'{recorded!r}') from None
    if given_hz is not None:
        given_hz = validate_sample_rate(given_hz)
    measured = measure_rate_hz(path, topic=topic)
    if measured is None:
        if given_hz is None:
            raise DataFormatError(
                f'bag {path}: {topic} spans less than {MIN_MEASURE_S:g} s of bag time, too '
                'short to measure its rate, and no rate is given: give it (sample_rate_hz)')
        return given_hz
    rate, span_s = measured
    if given_hz is not None:
        if abs(rate / given_hz - 1.0) > RATE_TOLERANCE:
            raise DataFormatError(
                f'bag {path}: {topic} carries {rate:.0f} frames per second of bag time '
                f'(measured over {span_s:.1f} s), but its rate is {given_hz} Hz by {source}: '
                'the audio would be read at the wrong rate; give the right sample_rate_hz')
        return given_hz
    nearest = min(COMMON_RATES_HZ, key=lambda common: abs(rate / common - 1.0))
    if abs(rate / nearest - 1.0) > RATE_TOLERANCE:
        raise DataFormatError(
            f'bag {path}: {topic} carries {rate:.0f} frames per second of bag time (measured '
            f'over {span_s:.1f} s), no common audio rate, and no rate is given: give it '
            '(sample_rate_hz)')
    return nearest
