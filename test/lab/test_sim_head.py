"""Tests of the head models: KEMAR cues, interpolation, measured heads, bad inputs."""

from binaural_ssl.errors import AudioFormatError, DataFormatError, ParameterError
from binaural_ssl.lab.sim import benchmark
from binaural_ssl.lab.sim.head import InterpolatedHead, KemarHead, load_head, MeasuredHead
from binaural_ssl.lab.sim.render import render_source, white_noise_burst
import numpy as np
import pytest
import soundfile

RATE = 16000


def interaural_cues(audio, sample_rate_hz):
    """Return (ITD in s, positive = left ear leads; ILD in dB, positive = left louder)."""
    itd_ms, ild_db = benchmark.interaural_cues(audio, sample_rate_hz)
    return itd_ms / 1000.0, ild_db


@pytest.fixture(scope='module')
def kemar():
    """Load the KEMAR once for the module."""
    return load_head('kemar')


@pytest.fixture(scope='module')
def cues(kemar):
    """Measure ITD and ILD of white noise rendered at the test azimuths."""
    rng = np.random.default_rng(7)
    burst = white_noise_burst(0.5, sample_rate_hz=RATE, rng=rng)
    result = {}
    for azimuth in (-90, -60, -30, 0, 15, 30, 45, 60, 75, 90, 180):
        audio = render_source(burst, source_rate_hz=RATE, azimuth_deg=azimuth, head=kemar,
                              rng=rng)
        result[azimuth] = interaural_cues(audio, RATE)
    return result


def test_kemar_is_the_slab_horizontal_plane(kemar):
    """The KEMAR has 72 measured directions 5 deg apart at 44.1 kHz."""
    assert isinstance(kemar, KemarHead)
    assert kemar.measured_rate_hz == 44100
    np.testing.assert_allclose(kemar.measured_azimuths_deg, np.arange(0.0, 360.0, 5.0))
    assert kemar.hrir(0.0, sample_rate_hz=44100).shape == (512, 2)
    assert kemar.hrir(0.0, sample_rate_hz=RATE).shape == (186, 2)
    assert load_head('kemar') is kemar


def test_left_source_leads_and_is_louder_at_the_left_ear(cues):
    """At +90 deg (left, REP 103) the left ear leads by 0.6-0.75 ms and is several dB louder."""
    itd, ild = cues[90]
    assert 0.6e-3 <= itd <= 0.75e-3
    assert ild > 5.0


def test_sign_flips_on_the_right(cues):
    """At -90 deg the right ear leads and is louder, mirror image of +90 deg."""
    itd, ild = cues[-90]
    assert -0.75e-3 <= itd <= -0.6e-3
    assert ild < -5.0
    for azimuth in (30, 60, 90):
        assert cues[-azimuth][0] == pytest.approx(-cues[azimuth][0], abs=2e-5)


def test_itd_grows_monotonically_to_the_side(cues):
    """ITD increases from 0 at the front to its maximum at 90 deg, in 15-degree steps."""
    itds = [cues[a][0] for a in (0, 15, 30, 45, 60, 75, 90)]
    assert abs(itds[0]) < 2e-5
    assert np.all(np.diff(itds) > 0), itds
    assert abs(cues[180][0]) < 2e-5


def test_interpolation_is_smooth_and_exact_on_measured_directions(kemar):
    """Between measured directions the HRIR changes gradually; on them it is the measurement."""
    rate = 44100
    measured = kemar.hrir(45.0, sample_rate_hz=rate)
    assert np.max(np.abs(measured - kemar._irs[9])) < 1e-3 * np.max(np.abs(kemar._irs[9]))
    azimuths = np.arange(30.0, 60.01, 0.5)
    irs = np.stack([kemar.hrir(a, sample_rate_hz=RATE) for a in azimuths])
    norms = np.linalg.norm(irs[1:], axis=(1, 2))
    steps = np.linalg.norm(np.diff(irs, axis=0), axis=(1, 2)) / norms
    assert steps.max() < 0.1
    assert kemar.itd_s(32.5) == pytest.approx(0.5 * (kemar.itd_s(30) + kemar.itd_s(35)))
    # Full circle: 359.9 deg is next to 0 deg.
    a, b = kemar.hrir(-0.1, sample_rate_hz=RATE), kemar.hrir(0.0, sample_rate_hz=RATE)
    assert np.linalg.norm(a - b) < 0.05 * np.linalg.norm(b)


def test_interpolated_itd_midway_between_measurements(kemar):
    """The ITD of the rendered HRIR halfway between two measurements lies between theirs."""
    rng = np.random.default_rng(3)
    burst = white_noise_burst(0.5, sample_rate_hz=RATE, rng=rng)
    itds = [interaural_cues(render_source(burst, source_rate_hz=RATE, azimuth_deg=a,
                                          head=kemar, rng=rng), RATE)[0]
            for a in (20.0, 22.5, 25.0)]
    assert itds[0] < itds[1] < itds[2]


def test_head_level_reference(kemar):
    """White noise at 60 dB SPL gives ~60 dB SPL at the ears averaged over directions."""
    rng = np.random.default_rng(5)
    burst = white_noise_burst(0.5, sample_rate_hz=RATE, rng=rng)
    powers = [np.mean(render_source(burst, source_rate_hz=RATE, azimuth_deg=a, head=kemar,
                                    speech_db_spl=60.0, rng=rng).astype(np.float64) ** 2)
              for a in range(0, 360, 10)]
    assert 100.0 + 10.0 * np.log10(np.mean(powers)) == pytest.approx(60.0, abs=1.0)


def test_measured_head_from_folder(tmp_path, kemar):
    """A folder of wavs named by azimuth loads as a head with the same responses."""
    for azimuth in range(-180, 180, 30):
        index = int(np.mod(azimuth, 360) // 5)
        soundfile.write(str(tmp_path / f'az{azimuth:+04d}.wav'), kemar._irs[index] * 0.1,
                        44100, subtype='FLOAT')
    head = MeasuredHead.from_folder(tmp_path)
    assert head.full_circle
    np.testing.assert_allclose(head.measured_azimuths_deg, np.arange(0.0, 360.0, 30.0))
    left = head.hrir(90.0, sample_rate_hz=RATE)
    reference = kemar.hrir(90.0, sample_rate_hz=RATE)
    assert np.linalg.norm(left / np.linalg.norm(left) - reference / np.linalg.norm(reference)) \
        < 0.1
    assert head.itd_s(90.0) == pytest.approx(kemar.itd_s(90.0), abs=2e-5)
    assert load_head(str(tmp_path)).measured_azimuths_deg.size == 12


def test_measured_head_with_a_partial_range_refuses_outside(tmp_path, kemar):
    """A head measured only in front renders inside its range and refuses directions behind."""
    irs = np.stack([kemar._irs[int(np.mod(a, 360) // 5)] for a in range(-90, 91, 15)])
    head = InterpolatedHead(irs, np.arange(-90, 91, 15), sample_rate_hz=44100, name='front')
    assert not head.full_circle
    assert head.hrir(-80.0, sample_rate_hz=RATE).shape == (186, 2)
    with pytest.raises(ParameterError, match='outside the measured range'):
        head.hrir(120.0, sample_rate_hz=RATE)


def test_bad_head_inputs(tmp_path):
    """Bad folders, names, channel counts, NaN and azimuths give clear errors."""
    with pytest.raises(DataFormatError, match='no such folder'):
        MeasuredHead.from_folder(tmp_path / 'missing')
    with pytest.raises(DataFormatError, match='no .wav'):
        MeasuredHead.from_folder(tmp_path)
    soundfile.write(str(tmp_path / 'front.wav'), np.ones((64, 2)) * 0.1, 44100)
    with pytest.raises(DataFormatError, match='exactly one number'):
        MeasuredHead.from_folder(tmp_path)
    (tmp_path / 'front.wav').unlink()
    soundfile.write(str(tmp_path / 'az0.wav'), np.ones(64) * 0.1, 44100)
    with pytest.raises(AudioFormatError, match='expected 2 channels'):
        MeasuredHead.from_folder(tmp_path)
    with pytest.raises(AudioFormatError, match='NaN'):
        InterpolatedHead(np.full((2, 16, 2), np.nan), [0, 90], sample_rate_hz=44100)
    with pytest.raises(DataFormatError, match='share one azimuth'):
        InterpolatedHead(np.ones((2, 16, 2)), [0, 360], sample_rate_hz=44100)
    with pytest.raises(ParameterError, match='finite'):
        load_head('kemar').hrir(float('nan'), sample_rate_hz=RATE)
    with pytest.raises(ParameterError, match='sample rate'):
        load_head('kemar').hrir(0.0, sample_rate_hz=100)
    with pytest.raises(ParameterError, match="must be 'kemar'"):
        load_head('no_such_head.txt')


def test_measured_head_from_sofa(tmp_path, kemar):
    """A SOFA file (SimpleFreeFieldHRIR layout) loads its horizontal plane as a head."""
    h5py = pytest.importorskip('h5py')
    azimuths = np.arange(0.0, 360.0, 15.0)
    horizontal = np.stack([kemar._irs[int(a // 5)] for a in azimuths])       # (M, N, 2)
    above = horizontal[:, ::-1, :]                     # a different plane, must be ignored
    irs = np.concatenate([horizontal, above]).transpose(0, 2, 1)             # (2M, 2, N)
    positions = np.concatenate([
        np.stack([azimuths, np.zeros_like(azimuths), np.full_like(azimuths, 1.4)], axis=1),
        np.stack([azimuths, np.full_like(azimuths, 30.0), np.full_like(azimuths, 1.4)], 1)])
    path = tmp_path / 'robot.sofa'
    with h5py.File(str(path), 'w') as sofa:
        sofa.attrs['SOFAConventions'] = b'SimpleFreeFieldHRIR'
        sofa['Data.IR'] = irs
        sofa['Data.SamplingRate'] = np.array([44100.0])
        sofa['SourcePosition'] = positions
        sofa['SourcePosition'].attrs['Type'] = b'spherical'
    head = load_head(str(path))
    assert isinstance(head, MeasuredHead) and head.full_circle
    np.testing.assert_allclose(head.measured_azimuths_deg, azimuths)
    assert head.itd_s(90.0) == pytest.approx(kemar.itd_s(90.0), abs=2e-5)
    assert head.itd_s(-90.0) == pytest.approx(kemar.itd_s(-90.0), abs=2e-5)
    (tmp_path / 'broken.sofa').write_bytes(b'not hdf5')
    with pytest.raises(DataFormatError, match='not a readable SOFA'):
        MeasuredHead.from_sofa(tmp_path / 'broken.sofa')
    with pytest.raises(DataFormatError, match='no such SOFA file'):
        MeasuredHead.from_sofa(tmp_path / 'missing.sofa')


def test_the_kemar_table_is_cached_bit_for_bit(monkeypatch, tmp_path):
    """The KEMAR is read from slab once; later processes load the same arrays from the cache."""
    from binaural_ssl.lab.sim import head

    monkeypatch.setenv('BINAURAL_SSL_CACHE_DIR', str(tmp_path))
    monkeypatch.setattr(head, '_KEMAR_DATA', None)
    first = head._kemar_horizontal()
    assert head.kemar_cache_path().parent == tmp_path / 'hrtf'
    assert head.kemar_cache_path().is_file()
    monkeypatch.setattr(head, '_KEMAR_DATA', None)
    monkeypatch.setattr(head, '_kemar_from_slab', lambda: pytest.fail('slab read again'))
    second = head._kemar_horizontal()
    assert np.array_equal(first[0], second[0]) and np.array_equal(first[1], second[1])
    assert first[2] == second[2] == 44100
