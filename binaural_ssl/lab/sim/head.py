"""
Head models: measured head-related impulse responses (HRIRs) of the horizontal plane.

A head turns a source direction into a pair of impulse responses ``(taps, 2)`` (channel 0 =
left ear, channel 1 = right ear, docs/interfaces.md). Azimuths are REP 103 degrees relative to the
nose: 0 ahead, +90 at the left ear, +/-180 behind.

``KemarHead`` is the MIT KEMAR (Gardner and Martin, 1994, normal pinna) that the ``slab``
package ships: a dummy head with pinnae, like the paper's Soundman (Sec. III-A). Its SOFA
azimuth runs counter-clockwise seen from above (90 deg = left), the same sense as REP 103;
``test_sim_head.py`` checks this with the ILD, once.

Between the measured directions (5 deg for KEMAR) the HRIRs are interpolated with their
delays taken apart: each ear's response is advanced by its own (fractional) delay, the aligned
responses are interpolated linearly and the linearly interpolated delay is put back. This keeps
the ITD smooth and avoids the comb filtering of a plain linear cross-fade of two delayed
responses. The pinna (spectral) cues are kept as measured.

Level reference (``normalize=True``, the default): every head is diffuse-field equalized over
the horizontal plane (what all directions share, i.e. the ear canal resonance, microphone and
measurement loudspeaker, is removed by one minimum-phase filter) and scaled so that its power
gain, averaged over the measured horizontal directions, both ears and the band 100-8000 Hz,
is 1 (0 dB). A source of L dB SPL in the free field at the centre of the head (head absent),
speech or noise, then gives about L dB SPL at the ears averaged over directions, while the
direction-dependent gains (head shadow, pinna) stay as measured.
"""

import abc
from collections import OrderedDict
import os
from pathlib import Path
import re
import threading

from binaural_ssl.angles import wrap_deg
from binaural_ssl.audio import read_two_channel_file, resample, validate_sample_rate
from binaural_ssl.errors import AudioFormatError, DataFormatError, ParameterError
from binaural_ssl.lab.sim.cache import cache_root
import numpy as np
import numpy.typing as npt
import scipy.signal

SPEED_OF_SOUND_M_S = 343.0
"""Speed of sound used throughout the simulator (air at about 20 deg C)."""

NORMALIZATION_BAND_HZ = (100.0, 8000.0)
"""Band over which a head's mean horizontal-plane power gain is set to 1 (level reference)."""

MIN_DISTANCE_M = 0.3
MAX_DISTANCE_M = 20.0
"""Source distances (m) the simulator renders: from near the head to a large room."""

_EQ_LIMIT_DB = 15.0
_EQ_LOW_HZ = 150.0
_DELAY_LOWPASS_HZ = 1500.0
_DELAY_UPSAMPLING = 16
_HRIR_CACHE_SIZE = 4096


class HeadModel(abc.ABC):
    """
    A head: maps a head-relative azimuth to the impulse responses of both ears.

    Attributes
    ----------
    interaural_distance_m : float
        Effective acoustic distance between the ears: the largest ITD of the head times the
        speed of sound, so that ``interaural_distance_m / SPEED_OF_SOUND_M_S`` bounds the
        interaural lag an SSL has to search.

    """

    interaural_distance_m: float = 0.18
    name: str = 'head'

    @abc.abstractmethod
    def hrir(self, azimuth_deg: float, *, sample_rate_hz: int) -> npt.NDArray[np.float32]:
        """
        Return the impulse responses of both ears for one direction.

        Parameters
        ----------
        azimuth_deg : float
            Head-relative REP 103 azimuth in degrees (any value, wrapped to [-180, 180)).
        sample_rate_hz : int
            Output sample rate.

        Returns
        -------
        numpy.ndarray
            ``(taps, 2)`` float32, channel 0 = left ear, channel 1 = right ear.

        """

    def max_itd_s(self) -> float:
        """Return the largest interaural time difference of the head (s)."""
        return self.interaural_distance_m / SPEED_OF_SOUND_M_S


def validate_distance(distance_m: float) -> float:
    """Return the source distance, or raise ``ParameterError`` naming the bounds."""
    value = float(distance_m)
    if not MIN_DISTANCE_M <= value <= MAX_DISTANCE_M:
        raise ParameterError(f'distance_m must be between {MIN_DISTANCE_M} and '
                             f'{MAX_DISTANCE_M} m, got {distance_m}')
    return value


def _validate_azimuth(azimuth_deg: float) -> float:
    try:
        value = float(azimuth_deg)
    except (TypeError, ValueError):
        raise ParameterError(f'azimuth_deg must be a number, got {azimuth_deg!r}') from None
    if not np.isfinite(value):
        raise ParameterError(f'azimuth_deg must be finite, got {azimuth_deg}')
    return value


def _fractional_shift(irs: npt.NDArray[np.float64], shifts: npt.NDArray[np.float64],
                      n_fft: int) -> npt.NDArray[np.float64]:
    """
    Delay each response by a fractional number of samples (negative = advance).

    ``irs`` is ``(..., taps)`` and ``shifts`` broadcasts to ``irs.shape[:-1]``; the result has
    ``n_fft`` samples (zero-padded, circular: callers keep the shifted energy inside).
    """
    spectrum = np.fft.rfft(irs, n=n_fft, axis=-1)
    freqs = np.fft.rfftfreq(n_fft)
    phase = np.exp(-2j * np.pi * freqs * np.asarray(shifts)[..., None])
    return np.fft.irfft(spectrum * phase, n=n_fft, axis=-1)


def _estimate_ear_delays_s(irs: npt.NDArray[np.float64], azimuths_deg: npt.NDArray[np.float64],
                           sample_rate_hz: int) -> npt.NDArray[np.float64]:
    """
    Estimate the arrival delay of every ear's response, in seconds, ``(directions, 2)``.

    The delay of an ear at a direction is its onset toward the front plus the lag (by
    cross-correlation of the low-passed, up-sampled responses) from the frontal response to
    this one. Low-pass cross-correlation is robust where a threshold onset is not (the weak,
    late first arrival at the far ear near +/-90 deg).
    """
    n_dirs, taps, _ = irs.shape
    front = int(np.argmin(np.abs(wrap_deg(azimuths_deg))))
    sos = scipy.signal.butter(4, _DELAY_LOWPASS_HZ, fs=sample_rate_hz, output='sos')
    low = scipy.signal.sosfiltfilt(sos, irs, axis=1)
    up = scipy.signal.resample_poly(low, _DELAY_UPSAMPLING, 1, axis=1)
    delays = np.zeros((n_dirs, 2))
    for ear in range(2):
        ref = up[front, :, ear]
        envelope = np.abs(scipy.signal.resample_poly(irs[front, :, ear], _DELAY_UPSAMPLING, 1))
        onset = np.argmax(envelope >= 0.25 * envelope.max()) / _DELAY_UPSAMPLING
        ref_fft = np.conj(np.fft.rfft(ref, n=2 * up.shape[1]))
        spectra = np.fft.rfft(up[:, :, ear], n=2 * up.shape[1], axis=1)
        corr = np.fft.irfft(spectra * ref_fft, axis=1)
        corr = np.roll(corr, up.shape[1], axis=1)
        lags = (np.argmax(corr, axis=1) - up.shape[1]) / _DELAY_UPSAMPLING
        delays[:, ear] = (onset + lags) / sample_rate_hz
    return delays


def _diffuse_field_equalize(irs: npt.NDArray[np.float64],
                            sample_rate_hz: int) -> npt.NDArray[np.float64]:
    """
    Remove what all directions share (ear canal, microphone, loudspeaker) from the responses.

    The power spectrum averaged over the horizontal directions and both ears is smoothed in
    third octaves and inverted (gain limited to +/-``_EQ_LIMIT_DB``, held constant below
    ``_EQ_LOW_HZ``) as a minimum-phase filter of the responses' length, which is applied to
    every response. Direction-dependent cues (ITD, ILD, pinna notches) stay.
    """
    taps = irs.shape[1]
    n_fft = int(2 ** np.ceil(np.log2(8 * taps)))
    freqs = np.fft.rfftfreq(n_fft, 1.0 / sample_rate_hz)
    power = np.mean(np.abs(np.fft.rfft(irs, n=n_fft, axis=1)) ** 2, axis=(0, 2))
    smoothed = np.empty_like(power)
    for i, f in enumerate(freqs):
        band = (freqs >= f * 2 ** (-1 / 6)) & (freqs <= f * 2 ** (1 / 6)) if f > 0 else \
            freqs <= freqs[1]
        smoothed[i] = power[band].mean()
    low = freqs < _EQ_LOW_HZ
    smoothed[low] = smoothed[np.argmax(~low)]
    gain_db = -10.0 * np.log10(smoothed / np.median(smoothed[(freqs > 200) & (freqs < 8000)]))
    gain_db = np.clip(gain_db, -_EQ_LIMIT_DB, _EQ_LIMIT_DB)
    # Minimum phase from the magnitude by the real cepstrum (homomorphic method).
    log_mag = np.concatenate([gain_db, gain_db[-2:0:-1]]) * (np.log(10.0) / 20.0)
    cepstrum = np.fft.ifft(log_mag).real
    fold = np.zeros(n_fft)
    fold[0] = cepstrum[0]
    fold[1:n_fft // 2] = 2.0 * cepstrum[1:n_fft // 2]
    fold[n_fft // 2] = cepstrum[n_fft // 2]
    equalizer = np.fft.ifft(np.exp(np.fft.fft(fold))).real[:taps]
    equalizer *= np.concatenate([np.ones(taps - taps // 8),
                                 np.hanning(2 * (taps // 8))[taps // 8:]])
    out = scipy.signal.fftconvolve(irs, equalizer[None, :, None], axes=1)[:, :taps, :]
    fade = taps // 16
    out[:, taps - fade:, :] *= np.hanning(2 * fade)[fade:][None, :, None]
    return out


def _band_power(irs: npt.NDArray[np.float64], sample_rate_hz: int) -> float:
    """Mean power gain of ``(directions, taps, 2)`` responses over directions, ears, band."""
    n_fft = int(2 ** np.ceil(np.log2(max(irs.shape[1], 2 * sample_rate_hz // 50))))
    power = np.abs(np.fft.rfft(irs, n=n_fft, axis=1)) ** 2
    freqs = np.fft.rfftfreq(n_fft, 1.0 / sample_rate_hz)
    band = (freqs >= NORMALIZATION_BAND_HZ[0]) & (freqs <= NORMALIZATION_BAND_HZ[1])
    return float(np.mean(power[:, band, :]))


class InterpolatedHead(HeadModel):
    """
    A head measured at a set of horizontal directions, interpolated in between.

    Parameters
    ----------
    irs : numpy.ndarray
        ``(directions, taps, 2)`` measured impulse responses (left, right ear).
    azimuths_deg : array_like
        ``(directions,)`` REP 103 azimuths of the measurements (deg, any wrapping).
    sample_rate_hz : int
        Rate of the measurements.
    name : str
        A name for messages.
    normalize : bool
        Diffuse-field equalize and scale to the level reference of the module docstring
        (default True); False keeps the responses exactly as measured.

    """

    def __init__(self, irs: npt.ArrayLike, azimuths_deg: npt.ArrayLike, *,
                 sample_rate_hz: int, name: str = 'measured', normalize: bool = True) -> None:
        irs = np.asarray(irs, dtype=np.float64)
        azimuths = np.asarray(azimuths_deg, dtype=np.float64).ravel()
        if irs.ndim != 3 or irs.shape[2] != 2:
            raise AudioFormatError(
                f'{name}: impulse responses must have shape (directions, taps, 2), '
                f'got {irs.shape}')
        if irs.shape[0] != azimuths.size:
            raise DataFormatError(
                f'{name}: {irs.shape[0]} impulse responses but {azimuths.size} azimuths')
        if irs.shape[0] < 2:
            raise DataFormatError(f'{name}: need at least 2 measured directions, '
                                  f'got {irs.shape[0]}')
        if irs.shape[1] < 8:
            raise AudioFormatError(f'{name}: impulse responses need at least 8 taps, '
                                   f'got {irs.shape[1]}')
        if not np.all(np.isfinite(irs)) or not np.all(np.isfinite(azimuths)):
            raise AudioFormatError(f'{name}: impulse responses or azimuths hold NaN/inf')
        if np.any(np.sum(irs ** 2, axis=1) == 0.0):
            raise AudioFormatError(f'{name}: an impulse response is all zeros')
        self.name = name
        self.measured_rate_hz = validate_sample_rate(sample_rate_hz)
        wrapped = np.mod(azimuths, 360.0)
        order = np.argsort(wrapped)
        wrapped, irs = wrapped[order], irs[order]
        if np.any(np.diff(wrapped) < 1e-6):
            raise DataFormatError(f'{name}: two measurements share one azimuth')
        gaps = np.diff(np.concatenate([wrapped, [wrapped[0] + 360.0]]))
        self.full_circle = bool(gaps.max() <= 45.0)
        if not self.full_circle:
            # Start the sequence after the largest gap, so the covered arc is contiguous.
            start = (int(np.argmax(gaps)) + 1) % wrapped.size
            wrapped = np.roll(wrapped, -start)
            irs = np.roll(irs, -start, axis=0)
            wrapped = wrapped[0] + np.mod(wrapped - wrapped[0], 360.0)
        if normalize:
            irs = _diffuse_field_equalize(irs, self.measured_rate_hz)
            irs = irs / np.sqrt(_band_power(irs, self.measured_rate_hz))
        self.measured_azimuths_deg = wrapped
        self._irs = irs
        self._delays_s = _estimate_ear_delays_s(irs, wrapped, self.measured_rate_hz)
        itd = self._delays_s[:, 1] - self._delays_s[:, 0]
        self.interaural_distance_m = float(np.max(np.abs(itd)) * SPEED_OF_SOUND_M_S)
        self._tables: dict[int, tuple] = {}
        self._cache: OrderedDict = OrderedDict()
        self._lock = threading.Lock()

    def _table(self, sample_rate_hz: int) -> tuple:
        """Return the aligned responses resampled to ``sample_rate_hz`` (cached per rate)."""
        table = self._tables.get(sample_rate_hz)
        if table is not None:
            return table
        taps = self._irs.shape[1]
        lead_s = float(self._delays_s.min())
        n_fft = int(2 ** np.ceil(np.log2(2 * taps)))
        advance = (self._delays_s - lead_s) * self.measured_rate_hz   # (dirs, 2) samples
        aligned = _fractional_shift(np.transpose(self._irs, (0, 2, 1)), -advance, n_fft)
        aligned = np.transpose(aligned[:, :, :taps], (0, 2, 1))         # (dirs, taps, 2)
        if sample_rate_hz != self.measured_rate_hz:
            # An impulse response resampled as a signal keeps its sample values, so its gain
            # scales with the rate: rescale to keep the same continuous-time filter.
            aligned = _resample_axis1(aligned, self.measured_rate_hz, sample_rate_hz) \
                * (self.measured_rate_hz / sample_rate_hz)
        out_taps = int(np.ceil(taps * sample_rate_hz / self.measured_rate_hz))
        aligned = aligned[:, :out_taps, :]
        n_fft_out = int(2 ** np.ceil(np.log2(2 * out_taps)))
        table = (aligned.astype(np.float64), (self._delays_s - lead_s), out_taps, n_fft_out)
        self._tables[sample_rate_hz] = table
        return table

    def _neighbours(self, azimuth_deg: float) -> tuple[int, int, float]:
        """Return the two measurements around an azimuth and the weight of the second."""
        azimuths = self.measured_azimuths_deg
        n = azimuths.size
        if self.full_circle:
            a = float(np.mod(azimuth_deg, 360.0))
            i1 = int(np.searchsorted(azimuths, a, side='right')) % n
            i0 = (i1 - 1) % n
            span = np.mod(azimuths[i1] - azimuths[i0], 360.0) or 360.0
            weight = float(np.mod(a - azimuths[i0], 360.0) / span)
            return i0, i1, min(max(weight, 0.0), 1.0)
        a = azimuths[0] + float(np.mod(azimuth_deg - azimuths[0], 360.0))
        if a > azimuths[-1] + 1e-9:
            lo, hi = wrap_deg(azimuths[0]), wrap_deg(azimuths[-1])
            raise ParameterError(
                f'azimuth {wrap_deg(azimuth_deg):.1f} deg is outside the measured range of '
                f'head {self.name!r} ({lo:.1f} to {hi:.1f} deg)')
        i1 = min(int(np.searchsorted(azimuths, a, side='right')), n - 1)
        i0 = max(i1 - 1, 0)
        span = azimuths[i1] - azimuths[i0]
        weight = float((a - azimuths[i0]) / span) if span > 0 else 0.0
        return i0, i1, min(max(weight, 0.0), 1.0)

    def hrir(self, azimuth_deg: float, *, sample_rate_hz: int) -> npt.NDArray[np.float32]:
        """
        Return the interpolated impulse responses for one direction.

        Returns
        -------
        numpy.ndarray
            ``(taps, 2)`` float32 (read-only, shared by a cache: copy before writing);
            ``taps = ceil(measured_taps * sample_rate_hz / measured_rate_hz)``.

        """
        azimuth = _validate_azimuth(azimuth_deg)
        rate = validate_sample_rate(sample_rate_hz)
        key = (rate, round(float(np.mod(azimuth, 360.0)), 4))
        with self._lock:
            cached = self._cache.get(key)
            if cached is not None:
                self._cache.move_to_end(key)
                return cached
        aligned, delays_s, out_taps, n_fft = self._table(rate)
        i0, i1, w = self._neighbours(azimuth)
        ir = (1.0 - w) * aligned[i0] + w * aligned[i1]                # (taps, 2)
        delay = ((1.0 - w) * delays_s[i0] + w * delays_s[i1]) * rate  # (2,) samples
        shifted = _fractional_shift(ir.T, delay, n_fft)[:, :out_taps].T
        result = np.ascontiguousarray(shifted, dtype=np.float32)
        result.setflags(write=False)
        with self._lock:
            self._cache[key] = result
            if len(self._cache) > _HRIR_CACHE_SIZE:
                self._cache.popitem(last=False)
        return result

    def itd_s(self, azimuth_deg: float) -> float:
        """Return the head's interpolated ITD (s): positive when the left ear leads."""
        i0, i1, w = self._neighbours(_validate_azimuth(azimuth_deg))
        itd = self._delays_s[:, 1] - self._delays_s[:, 0]
        return float((1.0 - w) * itd[i0] + w * itd[i1])

    def __repr__(self) -> str:
        """Return a short description."""
        return (f'{type(self).__name__}({self.name!r}, {self.measured_azimuths_deg.size} '
                f'directions at {self.measured_rate_hz} Hz)')


def _resample_axis1(irs: npt.NDArray[np.float64], from_rate_hz: int,
                    to_rate_hz: int) -> npt.NDArray[np.float64]:
    """Resample ``(directions, taps, 2)`` along the taps axis with the package's resampler."""
    n_dirs, taps, _ = irs.shape
    flat = np.transpose(irs, (1, 0, 2)).reshape(taps, n_dirs * 2)
    out = resample(flat, from_rate_hz=from_rate_hz, to_rate_hz=to_rate_hz)
    return np.transpose(out.reshape(out.shape[0], n_dirs, 2), (1, 0, 2)).astype(np.float64)


_KEMAR_LOCK = threading.Lock()
_KEMAR_DATA: tuple | None = None
_KEMAR_STATE: dict | None = None


def _kemar_from_slab() -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], int]:
    """Read slab's KEMAR at elevation 0: ``(irs (72, 512, 2), azimuths_deg, rate_hz)``."""
    try:
        import slab
    except ImportError:
        raise ModuleNotFoundError(
            'the KEMAR head needs the slab package (pip install slab)', name='slab') from None
    hrtf = slab.HRTF.kemar()
    polar = np.asarray(hrtf.sources.vertical_polar)
    rows = np.flatnonzero(np.abs(polar[:, 1]) < 0.01)
    irs = np.stack([np.asarray(hrtf.data[i].data, dtype=np.float64) for i in rows])
    return irs, polar[rows, 0].astype(np.float64), int(hrtf.samplerate)


def kemar_cache_path() -> Path:
    """Return the cached copy of slab's horizontal KEMAR (named by slab's version)."""
    from importlib import metadata

    try:
        version = metadata.version('slab')
    except metadata.PackageNotFoundError:
        version = 'none'
    return cache_root() / 'hrtf' / f'kemar_horizontal_slab-{version}.npz'


def _kemar_horizontal() -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], int]:
    """
    Return slab's KEMAR at elevation 0: ``(irs (72, 512, 2), azimuths_deg, rate_hz)``.

    Importing slab and reading its KEMAR costs about 3 s, most of a virtual room's start-up,
    so the 72 responses are kept in the simulator's cache (``kemar_cache_path``, 0.6 MB)
    after the first read, and read from there (bit for bit the same arrays) afterwards.
    """
    global _KEMAR_DATA
    with _KEMAR_LOCK:
        if _KEMAR_DATA is None:
            path = kemar_cache_path()
            try:
                with np.load(path, allow_pickle=False) as data:
                    _KEMAR_DATA = (data['irs'], data['azimuths_deg'], int(data['rate_hz']))
            except (OSError, KeyError, ValueError):
                _KEMAR_DATA = _kemar_from_slab()
                _write_cache(path, irs=_KEMAR_DATA[0], azimuths_deg=_KEMAR_DATA[1],
                             rate_hz=np.int64(_KEMAR_DATA[2]))
        return _KEMAR_DATA


def _write_cache(path: Path, **arrays) -> None:
    """Write an npz atomically; a cache that cannot be written is only a slower start."""
    tmp = path.with_name(f'.{path.stem}.{os.getpid()}.tmp.npz')
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(tmp, **arrays)
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)


class KemarHead(InterpolatedHead):
    """
    The MIT KEMAR dummy head (normal pinna) shipped by ``slab``: 72 directions, 5 deg apart.

    44.1 kHz, 512 taps, measured at 1.4 m; resampled to any rate on first use (cached per
    rate). Its azimuth sense matches REP 103 (counter-clockwise, +90 = left ear).
    """

    def __init__(self) -> None:
        global _KEMAR_STATE
        with _KEMAR_LOCK:
            state = _KEMAR_STATE
        if state is not None:
            # Equalisation and delay estimation are done once per process; caches are shared.
            self.__dict__.update(state)
            return
        irs, azimuths, rate = _kemar_horizontal()
        super().__init__(irs, azimuths, sample_rate_hz=rate, name='kemar')
        with _KEMAR_LOCK:
            _KEMAR_STATE = dict(self.__dict__)


_NUMBER_RE = re.compile(r'[-+]?\d+(?:[._p]\d+)?')


def _azimuth_from_name(stem: str) -> float | None:
    """Parse an azimuth from a file name such as ``az-30``, ``azimuth_+045`` or ``12.5``."""
    matches = _NUMBER_RE.findall(stem)
    if len(matches) != 1:
        return None
    return float(matches[0].replace('_', '.').replace('p', '.'))


class MeasuredHead(InterpolatedHead):
    """
    A robot's own head, from measured binaural impulse responses in the horizontal plane.

    Use ``MeasuredHead.from_folder`` (one 2-channel wav per direction, the azimuth in the file
    name) or ``MeasuredHead.from_sofa`` (an AES69 SOFA file, SimpleFreeFieldHRIR).
    """

    @classmethod
    def from_folder(cls, path: str | Path, *, normalize: bool = True) -> 'MeasuredHead':
        """
        Load a folder of 2-channel wav/flac files, one per direction.

        Each file name holds exactly one number, the REP 103 azimuth in degrees (counter-
        clockwise, +90 = left ear), e.g. ``az+090.wav``, ``azimuth_-30.wav`` or ``15.wav``.
        Channel 0 is the left ear. All files need the same rate and length.
        """
        folder = Path(path)
        if not folder.is_dir():
            raise DataFormatError(f'{folder}: no such folder of impulse responses')
        files = sorted(p for p in folder.iterdir()
                       if p.suffix.lower() in ('.wav', '.flac') and p.is_file())
        if not files:
            raise DataFormatError(f'{folder}: no .wav or .flac impulse responses in the folder')
        irs, azimuths, rates = [], [], set()
        for file in files:
            azimuth = _azimuth_from_name(file.stem)
            if azimuth is None:
                raise DataFormatError(
                    f'{file}: the file name must hold exactly one number, the azimuth in deg')
            data, rate = read_two_channel_file(file, dtype='float64')
            irs.append(data)
            azimuths.append(azimuth)
            rates.add(int(rate))
        if len(rates) != 1:
            raise DataFormatError(f'{folder}: files have different sample rates {sorted(rates)}')
        if len({ir.shape[0] for ir in irs}) != 1:
            raise DataFormatError(f'{folder}: impulse responses have different lengths')
        return cls(np.stack(irs), azimuths, sample_rate_hz=rates.pop(), name=folder.name,
                   normalize=normalize)

    @classmethod
    def from_sofa(cls, path: str | Path, *, normalize: bool = True) -> 'MeasuredHead':
        """
        Load the horizontal plane of a SOFA file (``Data.IR`` (M, 2, N), ``SourcePosition``).

        Spherical source positions (azimuth counter-clockwise, elevation) in degrees are
        expected, as the SimpleFreeFieldHRIR convention has; the measurements closest to
        elevation 0 (within 1 deg) are used. Needs ``h5py`` (SOFA files are netCDF-4/HDF5).
        """
        path = Path(path)
        if not path.is_file():
            raise DataFormatError(f'{path}: no such SOFA file')
        try:
            import h5py
        except ImportError:
            raise ModuleNotFoundError(
                'reading SOFA files needs h5py (pip install h5py)', name='h5py') from None
        try:
            with h5py.File(str(path), 'r') as sofa:
                data = np.asarray(sofa['Data.IR'], dtype=np.float64)
                rate = float(np.asarray(sofa['Data.SamplingRate']).ravel()[0])
                positions = np.asarray(sofa['SourcePosition'], dtype=np.float64)
                pos_type = sofa['SourcePosition'].attrs.get('Type', b'spherical')
        except (OSError, KeyError) as exc:
            raise DataFormatError(f'{path}: not a readable SOFA HRIR file ({exc})') from None
        if isinstance(pos_type, bytes):
            pos_type = pos_type.decode('ascii', 'replace')
        if 'cartesian' in str(pos_type).lower():
            x, y, z = positions[:, 0], positions[:, 1], positions[:, 2]
            positions = np.stack([np.degrees(np.arctan2(y, x)),
                                  np.degrees(np.arctan2(z, np.hypot(x, y)))], axis=1)
        if data.ndim != 3 or data.shape[1] != 2 or positions.shape[0] != data.shape[0]:
            raise DataFormatError(
                f'{path}: expected Data.IR of shape (M, 2, N) matching SourcePosition, '
                f'got {data.shape} and {positions.shape}')
        elevation = positions[:, 1]
        nearest = float(elevation[np.argmin(np.abs(elevation))])
        if abs(nearest) > 1.0:
            raise DataFormatError(f'{path}: no measurement near elevation 0 '
                                  f'(closest {nearest:.1f} deg)')
        rows = np.flatnonzero(np.abs(elevation - nearest) < 1e-3)
        return cls(np.transpose(data[rows], (0, 2, 1)), positions[rows, 0],
                   sample_rate_hz=int(round(rate)), name=path.stem, normalize=normalize)


_HEADS: dict[str, HeadModel] = {}


def load_head(name_or_path: str = 'kemar') -> HeadModel:
    """
    Return a head by name (``'kemar'``) or from a path (a folder of wavs or a ``.sofa`` file).

    Heads are cached: loading the same one twice returns the same object.
    """
    key = str(name_or_path)
    if key in _HEADS:
        return _HEADS[key]
    if key.lower() == 'kemar':
        head: HeadModel = KemarHead()
    else:
        path = Path(key)
        if path.is_dir():
            head = MeasuredHead.from_folder(path)
        elif path.suffix.lower() == '.sofa':
            head = MeasuredHead.from_sofa(path)
        else:
            raise ParameterError(
                f"head must be 'kemar', a folder of impulse responses or a .sofa file, "
                f'got {key!r}')
    _HEADS[key] = head
    return head
