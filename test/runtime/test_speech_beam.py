"""The two-ear MVDR beamformer (``binaural_ssl.speech.beam``) and the ``beam`` ear policy."""

from binaural_ssl.errors import ParameterError
from binaural_ssl.speech.beam import mvdr, mvdr_weights
from binaural_ssl.speech.channels import select_channel
import numpy as np
import pytest
import scipy.signal

SR = 16000


def _delayed(x: np.ndarray, samples: int, gain: float) -> np.ndarray:
    return gain * np.concatenate([np.zeros(samples), x[:x.size - samples]])


def _scene(rng, *, n_s=4.0):
    """Speech-like bursts from the left (left ear louder) and a coherent noise from the right."""
    n = int(n_s * SR)
    envelope = np.zeros(n)
    envelope[int(1.0 * SR):int(3.0 * SR)] = 1.0
    sos = scipy.signal.butter(4, [300, 3000], btype='bandpass', fs=SR, output='sos')
    target = scipy.signal.sosfilt(sos, rng.standard_normal(n)) * envelope
    noise = scipy.signal.sosfilt(sos, rng.standard_normal(n))
    speech = np.stack([target, _delayed(target, 6, 0.6)], axis=1)
    fan = np.stack([_delayed(noise, 5, 0.7), noise], axis=1) + 0.05 * rng.standard_normal((n, 2))
    return speech, fan


def _snr_db(signal: np.ndarray, noise: np.ndarray) -> float:
    active = slice(int(1.1 * SR), int(2.9 * SR))
    return 10 * np.log10(np.mean(signal[active] ** 2) / np.mean(noise ** 2))


def test_mvdr_suppresses_a_coherent_noise_and_keeps_the_reference_ear(rng):
    """The noise's cross-spectra learned in the pauses: >= 10 dB better than the left ear."""
    speech, fan = _scene(rng)
    mixture = (speech + fan).astype(np.float32)
    weights = mvdr_weights(mixture, sample_rate_hz=SR, reference=0)
    from binaural_ssl.speech.beam import apply_weights

    out_speech = apply_weights(speech, weights, sample_rate_hz=SR)
    out_noise = apply_weights(fan, weights, sample_rate_hz=SR)
    assert _snr_db(out_speech, out_noise) >= _snr_db(speech[:, 0], fan[:, 0]) + 10.0
    # Distortionless: the talker as the left ear hears it.
    active = slice(int(1.1 * SR), int(2.9 * SR))
    assert np.corrcoef(out_speech[active], speech[active, 0])[0, 1] > 0.95
    assert np.std(out_speech[active]) == pytest.approx(np.std(speech[active, 0]), rel=0.15)


def test_beam_policy_and_its_bad_input(rng):
    """``select_channel(..., 'beam')`` beamforms; too short falls back; a bad ear is refused."""
    speech, fan = _scene(rng)
    mono, channel = select_channel((speech + fan).astype(np.float32), 'beam')
    assert channel == 'beam' and mono.shape == (speech.shape[0],) and mono.dtype == np.float32
    short = (speech + fan)[:400].astype(np.float32)
    np.testing.assert_array_equal(mvdr(short, sample_rate_hz=SR, reference=1), short[:, 1])
    with pytest.raises(ParameterError, match='reference ear must be 0'):
        mvdr(short, sample_rate_hz=SR, reference=2)
