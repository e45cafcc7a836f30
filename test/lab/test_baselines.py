"""Tests of the classical SSL baselines (GCC-PHAT with a measured ITD map, SRP-PHAT, MUSIC)."""

from binaural_ssl.errors import AudioFormatError, DataFormatError, ParameterError
from binaural_ssl.lab.baselines import (
    BaselineConfig, gcc_phat, GccPhat, ItdMap, make_baseline, measure_itd_map, NormMusic,
    SrpPhat)
from binaural_ssl.lab.baselines.base import SPEED_OF_SOUND_M_S
import numpy as np
import pytest

RATE = 16000
DISTANCE_M = 0.18


def fractional_delay(signal, delay_samples, taps=129):
    """Delay a signal by a fractional number of samples (windowed sinc)."""
    n = np.arange(taps) - (taps - 1) / 2
    kernel = np.sinc(n - (delay_samples - int(np.floor(delay_samples)))) * np.hamming(taps)
    out = np.convolve(signal, kernel)[(taps - 1) // 2:][:signal.size]
    return np.roll(out, int(np.floor(delay_samples)))


class DelayHead:
    """A head that is only a free-field interaural delay (no shadow, no pinnae)."""

    interaural_distance_m = DISTANCE_M

    def itd_s(self, azimuth_deg):
        """Return ``t_right - t_left`` of the free-field two-point model."""
        return DISTANCE_M / SPEED_OF_SOUND_M_S * np.sin(np.deg2rad(azimuth_deg))

    def hrir(self, azimuth_deg, *, sample_rate_hz):
        """Return two delayed impulses, shape (taps, 2)."""
        taps = 64
        impulse = np.zeros(taps)
        impulse[taps // 2] = 1.0
        half = self.itd_s(azimuth_deg) * sample_rate_hz / 2.0
        left = fractional_delay(impulse, -half)
        right = fractional_delay(impulse, half)
        return np.stack([left, right], 1).astype(np.float32)


def render(head, azimuth_deg, rng, seconds=0.5):
    """Render white noise through the head, shape (frames, 2)."""
    burst = rng.standard_normal(int(seconds * RATE))
    hrir = head.hrir(azimuth_deg, sample_rate_hz=RATE)
    ears = np.stack([np.convolve(burst, hrir[:, ch])[:burst.size] for ch in (0, 1)], 1)
    return (0.1 * ears / np.abs(ears).max()).astype(np.float32)


@pytest.mark.parametrize('delay_samples', [5.0, -3.0, 2.5, 0.0])
def test_gcc_phat_picks_the_right_lag(rng, delay_samples):
    """A right ear delayed by d samples gives lag +d / rate (left leads = positive)."""
    left = rng.standard_normal(8000)
    right = fractional_delay(left, delay_samples)
    lag_s, peak = gcc_phat(left, right, sample_rate_hz=RATE, max_lag_s=1e-3)
    assert lag_s * RATE == pytest.approx(delay_samples, abs=0.15)
    assert 0.5 < peak <= 1.0


def test_gcc_phat_rejects_bad_shapes():
    """Different lengths or a non-positive lag range are parameter errors."""
    with pytest.raises(ParameterError, match='same length'):
        gcc_phat(np.zeros(10), np.zeros(11), sample_rate_hz=RATE)
    with pytest.raises(ParameterError, match='max_lag_s'):
        gcc_phat(np.ones(10), np.ones(10), sample_rate_hz=RATE, max_lag_s=0.0)


def test_measured_map_inverts_a_pure_delay(rng):
    """The map measured with bursts returns the azimuth of a given ITD within 1.5 deg."""
    head = DelayHead()
    itd_map = measure_itd_map(head, sample_rate_hz=RATE, rng=rng)
    assert np.all(np.diff(itd_map.itds_s) >= 0)
    assert itd_map.max_itd_s == pytest.approx(DISTANCE_M / SPEED_OF_SOUND_M_S, rel=0.05)
    for azimuth in (-75.0, -20.0, 0.0, 12.0, 33.0, 60.0):
        assert itd_map.azimuth_from_itd(head.itd_s(azimuth)) == pytest.approx(azimuth, abs=1.5)


@pytest.mark.parametrize('cls', [GccPhat, SrpPhat, NormMusic])
@pytest.mark.parametrize('azimuth', [-60.0, -15.0, 0.0, 30.0, 75.0])
def test_a_pure_interaural_delay_maps_to_the_right_azimuth(rng, cls, azimuth):
    """Every baseline localizes a free-field delay at its azimuth (sign: + = left)."""
    head = DelayHead()
    baseline = cls(head=head, config=BaselineConfig())
    est = baseline.estimate_window(render(head, azimuth, rng))
    assert est.active
    assert est.azimuth_deg == pytest.approx(azimuth, abs=3.0 if abs(azimuth) < 70 else 6.0)
    assert 0.0 <= est.confidence <= 1.0


def test_rear_talker_is_reported_at_its_frontal_mirror(rng):
    """Two microphones cannot tell back from front: 150 deg comes out near 30 deg."""
    head = DelayHead()
    baseline = GccPhat(head=head, config=BaselineConfig())
    assert baseline.estimate_window(render(head, 150.0, rng)).azimuth_deg == pytest.approx(
        30.0, abs=3.0)


def test_localize_windows_and_silence(rng):
    """Localize cuts window/hop frames; a silent window is inactive with no azimuth."""
    head = DelayHead()
    baseline = make_baseline('gcc_phat', head=head,
                             config=BaselineConfig(window_s=0.25, hop_s=0.125))
    audio = np.concatenate([render(head, 40.0, rng, 0.5), np.zeros((4000, 2), np.float32)])
    estimates = baseline.localize(audio)
    assert [round(e.t_end_s, 3) for e in estimates] == [0.25, 0.375, 0.5, 0.625, 0.75]
    assert estimates[0].azimuth_deg == pytest.approx(40.0, abs=3.0)
    assert not estimates[-1].active and np.isnan(estimates[-1].azimuth_deg)


def test_bad_input_gives_clear_errors(rng):
    """Mono, NaN and too-short windows raise AudioFormatError; bad settings ParameterError."""
    baseline = SrpPhat(head=DelayHead(), config=BaselineConfig())
    with pytest.raises(AudioFormatError, match='shape'):
        baseline.estimate_window(np.zeros(8000, np.float32))
    bad = render(DelayHead(), 0.0, rng)
    bad[10, 0] = np.nan
    with pytest.raises(AudioFormatError, match='NaN'):
        baseline.estimate_window(bad)
    with pytest.raises(AudioFormatError, match='nfft'):
        baseline.estimate_window(np.ones((100, 2), np.float32))
    with pytest.raises(ParameterError, match='window_s'):
        BaselineConfig(window_s=9.0)
    with pytest.raises(ParameterError, match='Nyquist'):
        BaselineConfig(max_freq_hz=9000.0)
    with pytest.raises(ParameterError, match='unknown baseline'):
        make_baseline('beamformer', head=DelayHead())
    itd_map = ItdMap((-90.0, 90.0), (-5e-4, 5e-4), 48000)
    with pytest.raises(ParameterError, match='48000 Hz'):
        GccPhat(head=DelayHead(), config=BaselineConfig(), itd_map=itd_map)


def test_itd_map_round_trip_and_corrupt_file(tmp_path):
    """A saved map loads back equal; a foreign file is a DataFormatError."""
    itd_map = ItdMap((-90.0, 0.0, 90.0), (-6e-4, 0.0, 6e-4), RATE)
    itd_map.save(tmp_path / 'map.json')
    assert ItdMap.load(tmp_path / 'map.json') == itd_map
    (tmp_path / 'bad.json').write_text('{"azimuths": 3}')
    with pytest.raises(DataFormatError, match='not an ITD map'):
        ItdMap.load(tmp_path / 'bad.json')
    with pytest.raises(ParameterError, match='decrease'):
        ItdMap((-90.0, 90.0), (5e-4, -5e-4), RATE)


def test_gcc_phat_on_the_kemar_head(rng):
    """On the measured KEMAR HRTF, GCC-PHAT with its own map localizes noise within 5 deg."""
    head_module = pytest.importorskip('binaural_ssl.lab.sim.head')
    head = head_module.load_head('kemar')
    baseline = GccPhat(head=head, config=BaselineConfig(), rng=rng)
    for azimuth in (-45.0, 0.0, 20.0, 60.0):
        est = baseline.estimate_window(render(head, azimuth, rng))
        assert est.azimuth_deg == pytest.approx(azimuth, abs=5.0)
