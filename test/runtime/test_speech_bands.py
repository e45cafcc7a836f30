"""Per-band better-ear selection (``binaural_ssl.speech.bands``) and the ``bands`` ear policy."""

from binaural_ssl.errors import AudioFormatError
from binaural_ssl.speech.bands import better_ear_bands, third_octave_bands
from binaural_ssl.speech.channels import select_channel, speech_energy
import numpy as np
import pytest
import scipy.signal

SR = 16000
LOW = (250.0, 450.0)
HIGH = (2500.0, 3500.0)


def _band(rng, n, edges):
    sos = scipy.signal.butter(6, edges, btype='bandpass', fs=SR, output='sos')
    return scipy.signal.sosfilt(sos, rng.standard_normal(n))


def _scene(rng, *, n_s=4.0):
    """
    Return ``(mixture, speech, noise)``, each ``(n, 2)``: a talker in a low and a high band.

    The talker (bursts between 1 and 3 s) reaches both ears alike; a noise low in frequency is
    strong at the left ear, one high in frequency strong at the right: the right ear is
    cleaner in the low band, the left in the high band.
    """
    n = int(n_s * SR)
    envelope = np.zeros(n)
    envelope[int(1.0 * SR):int(3.0 * SR)] = 1.0
    talker = (_band(rng, n, LOW) + _band(rng, n, HIGH)) * envelope
    speech = np.stack([talker, talker], axis=1)
    low, high = _band(rng, n, LOW), _band(rng, n, HIGH)
    noise = np.stack([1.0 * low + 0.1 * high, 0.1 * low + 1.0 * high], axis=1)
    return (speech + noise).astype(np.float32), speech, noise


def _band_power(x, edges):
    f, p = scipy.signal.welch(x, fs=SR, nperseg=1024)
    return p[(f >= edges[0]) & (f <= edges[1])].sum()


def test_third_octave_bands_are_centred_on_the_iec_frequencies():
    """1 kHz and its neighbours a third octave apart fall in consecutive bands; < 100 Hz joins."""
    bands = third_octave_bands([0.0, 50.0, 100.0, 794.0, 1000.0, 1260.0])
    assert bands[0] == bands[1] == bands[2] == 0
    assert list(np.diff(bands[3:])) == [1, 1]


def test_each_band_comes_from_the_ear_that_is_cleaner_in_it(rng):
    """The low band from the right ear (its noise is weaker there), the high from the left."""
    mixture, _, _ = _scene(rng)
    mono, ears = better_ear_bands(mixture, sample_rate_hz=SR)
    assert mono.shape == (mixture.shape[0],) and mono.dtype == np.float32
    band_of = third_octave_bands([315.0, 400.0, 2500.0, 3150.0])
    assert list(ears[band_of]) == [1, 1, 0, 0]
    # The output is the right ear in the low band and the left ear in the high band.
    for edges, ear in ((LOW, 1), (HIGH, 0)):
        assert _band_power(mono, edges) == pytest.approx(_band_power(mixture[:, ear], edges),
                                                         rel=0.1)
    # So it is cleaner than either ear overall (the noise power of each ear's bad band gone).
    noise_mono = _band_power(mono[:int(0.9 * SR)], (100, 7000))
    for ear in (0, 1):
        assert noise_mono < 0.2 * _band_power(mixture[:int(0.9 * SR), ear], (100, 7000))


def test_the_bands_policy_returns_the_band_mix():
    """``select_channel(..., 'bands')`` names its channel ``bands``; ties go to the louder ear."""
    mixture, _, _ = _scene(np.random.default_rng(3))
    mono, channel = select_channel(mixture, 'bands', sample_rate_hz=SR)
    assert channel == 'bands' and mono.shape == (mixture.shape[0],) and mono.dtype == np.float32
    energy = speech_energy(mixture, sample_rate_hz=SR)
    louder = 0 if energy[0] >= energy[1] else 1
    expected, _ = better_ear_bands(mixture, sample_rate_hz=SR, fallback=louder)
    np.testing.assert_allclose(mono, expected, atol=1e-6)


def test_silence_short_input_and_nan_are_handled():
    """Silence gives silence (no NaN); too short is the fallback ear; NaN is refused."""
    silent = np.zeros((SR, 2), np.float32)
    mono, ears = better_ear_bands(silent, sample_rate_hz=SR, fallback=1)
    assert np.all(np.isfinite(mono)) and not mono.any() and np.all(ears == 1)
    short = np.random.default_rng(1).standard_normal((600, 2)).astype(np.float32) * 0.1
    mono, ears = better_ear_bands(short, sample_rate_hz=SR, fallback=1)
    assert ears is None and np.array_equal(mono, short[:, 1])
    assert select_channel(short, 'bands', azimuth_deg=30.0)[0].tolist() == short[:, 0].tolist()
    bad = silent.copy()
    bad[10, 0] = np.nan
    with pytest.raises(AudioFormatError, match='NaN|finite'):
        better_ear_bands(bad, sample_rate_hz=SR)
