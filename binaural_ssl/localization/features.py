"""
From band signals to the spiking matrices of one analysis window: ``S^MSO`` and ``S^LSO``.

``FeatureSpec`` fixes everything that must match between training and use (sample rate,
filterbank, number of neurons, LSO range); it is stored in every model file.
"""

from dataclasses import asdict, dataclass, field
import math

from binaural_ssl.audio import SAMPLE_RATE, validate_stereo
from binaural_ssl.errors import ParameterError
from binaural_ssl.localization.filterbank import FilterbankConfig, GammatoneFilterbank
from binaural_ssl.localization.lso import DEFAULT_LSO_RANGE_DB, lso_counts
from binaural_ssl.localization.mso import mso_counts, mso_valid_pairs, n_delay_neurons
from binaural_ssl.localization.spikes import pair_spikes, phase_locked_spikes, Spikes
from binaural_ssl.ranges import Range
import numpy as np
import numpy.typing as npt

LSO_RANGE = Range(3.0, 60.0, 'dB', 'ILD range the LSO neurons span')
MAX_ITD = Range(1e-4, 3e-3, 's', 'largest ITD of the MSO delay line (None: the head width)')


@dataclass(frozen=True)
class FeatureSpec:
    """
    Front end shared by training and localization.

    Attributes
    ----------
    sample_rate_hz : int
        Sample rate the filters are designed for.
    interaural_distance_m : float
        Distance between the ears; sets the number of MSO/LSO neurons ``J``.
    filterbank : FilterbankConfig
        Gammatone design (20 ERB-spaced channels, 200-4000 Hz by default).
    lso_range_db : float
        Level difference mapped to the outermost LSO neurons.
    max_itd_s : float or None
        Largest ITD of the head (e.g. measured on its HRIRs); None derives it from the
        interaural distance (Woodworth's spherical head).
    spike_weighting : str
        ``'count'``: every coincidence counts 1 (the paper). ``'energy'``: each counts with
        the product of its two peak amplitudes, normalized to a mean of 1 per channel and
        window (so totals stay spike counts). Loud parts of a window (the talker) then
        outweigh its quiet parts (reverberant tails, noise between words), as firing rates
        grow with level.

    """

    sample_rate_hz: int = 16000
    interaural_distance_m: float = 0.18
    filterbank: FilterbankConfig = field(default_factory=FilterbankConfig)
    lso_range_db: float = DEFAULT_LSO_RANGE_DB
    max_itd_s: float | None = None
    spike_weighting: str = 'energy'

    def __post_init__(self) -> None:
        """Validate the values against each other."""
        SAMPLE_RATE.check('sample_rate_hz', self.sample_rate_hz)
        if self.filterbank.high_hz >= self.sample_rate_hz / 2:
            raise ParameterError(
                f'filterbank high_hz must be below {self.sample_rate_hz / 2:g} Hz (Nyquist), '
                f'got {self.filterbank.high_hz}')
        LSO_RANGE.check('lso_range_db', self.lso_range_db)
        n_delay_neurons(self.interaural_distance_m, sample_rate_hz=self.sample_rate_hz)
        if self.spike_weighting not in ('count', 'energy'):
            raise ParameterError(
                f"spike_weighting must be 'count' or 'energy', got {self.spike_weighting!r}")
        if self.max_itd_s is not None:
            MAX_ITD.check('max_itd_s', self.max_itd_s)

    @property
    def n_neurons(self) -> int:
        """Return ``J = m_J = l_J``, the MSO and LSO neurons per channel."""
        if self.max_itd_s is not None:
            return 2 * int(math.ceil(self.max_itd_s * self.sample_rate_hz)) + 1
        return n_delay_neurons(self.interaural_distance_m, sample_rate_hz=self.sample_rate_hz)

    @property
    def n_channels(self) -> int:
        """Return the number of frequency channels ``I``."""
        return self.filterbank.n_channels

    def to_dict(self) -> dict:
        """Return a JSON-ready description."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> 'FeatureSpec':
        """Build from ``to_dict`` output."""
        data = dict(data)
        data.setdefault('spike_weighting', 'count')   # files written before the option
        data['filterbank'] = FilterbankConfig(**data.get('filterbank', {}))
        return cls(**data)

    def make_filterbank(self) -> GammatoneFilterbank:
        """Return a fresh streaming filterbank for this spec."""
        return GammatoneFilterbank(self.filterbank, sample_rate_hz=self.sample_rate_hz)


def window_features(bands: npt.NDArray[np.floating], *, spec: FeatureSpec,
                    centres_hz: npt.NDArray[np.float64]
                    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """
    Compute the MSO and LSO spike counts of one analysis window.

    Parameters
    ----------
    bands : np.ndarray, shape (2, I, n)
        Band signals of the window (left, right ear).
    spec : FeatureSpec
        Front-end description.
    centres_hz : np.ndarray, shape (I,)
        Channel centre frequencies.

    Returns
    -------
    s_mso, s_lso : np.ndarray, shape (I, J)
        Spike counts ``S^MSO`` and ``S^LSO``.

    """
    return spike_features(phase_locked_spikes(bands[0]), phase_locked_spikes(bands[1]),
                          n_samples=bands.shape[-1], spec=spec, centres_hz=centres_hz)


def spike_features(left: Spikes, right: Spikes, *, n_samples: int, spec: FeatureSpec,
                   centres_hz: npt.NDArray[np.float64]
                   ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Return ``S^MSO, S^LSO`` (each (I, J)) from the two ears' spikes of one window."""
    pairs = pair_spikes(left, right, n_samples=n_samples)
    n_neurons = spec.n_neurons
    valid = mso_valid_pairs(pairs, centres_hz=centres_hz, n_neurons=n_neurons,
                            sample_rate_hz=spec.sample_rate_hz)
    weights = None
    if spec.spike_weighting == 'energy':
        energy = pairs.amplitude_left * pairs.amplitude_right
        n_per = np.bincount(pairs.channel[valid], minlength=spec.n_channels)
        sum_per = np.bincount(pairs.channel[valid], weights=energy[valid],
                              minlength=spec.n_channels)
        mean_per = np.where(n_per > 0, sum_per / np.maximum(n_per, 1), 1.0)
        mean_per = np.where(mean_per > 0, mean_per, 1.0)
        weights = energy / mean_per[pairs.channel]
    s_mso = mso_counts(pairs, centres_hz=centres_hz, n_neurons=n_neurons,
                       sample_rate_hz=spec.sample_rate_hz, weights=weights)
    s_lso = lso_counts(pairs, valid=valid, n_channels=spec.n_channels, n_neurons=n_neurons,
                       range_db=spec.lso_range_db, weights=weights)
    return s_mso, s_lso


def clip_features(audio: npt.NDArray, *, spec: FeatureSpec, window_s: float, hop_s: float,
                  skip_s: float = 0.0
                  ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64],
                             npt.NDArray[np.float64]]:
    """
    Filter a whole clip from rest and return the features of its analysis windows.

    Parameters
    ----------
    audio : np.ndarray, shape (frames, 2)
        Stereo clip at ``spec.sample_rate_hz``.
    spec : FeatureSpec
        Front-end description.
    window_s, hop_s : float
        Window length and hop. A clip shorter than one window gives one window (the clip).
    skip_s : float
        Leading time to leave out (e.g. silence before a rendered source).

    Returns
    -------
    s_mso, s_lso : np.ndarray, shape (W, I, J)
        Spike counts per window.
    energy : np.ndarray, shape (W, I)
        Mean band power per window (both ears averaged).

    """
    audio = validate_stereo(audio)
    bank = spec.make_filterbank()
    bands = bank.process(audio)
    rate = spec.sample_rate_hz
    win = int(round(window_s * rate))
    hop = max(1, int(round(hop_s * rate)))
    start = min(int(round(skip_s * rate)), max(0, bands.shape[-1] - win))
    starts = list(range(start, max(start, bands.shape[-1] - win) + 1, hop))
    mso, lso, energy = [], [], []
    for s in starts:
        seg = bands[:, :, s:s + win]
        a, b = window_features(seg, spec=spec, centres_hz=bank.centres_hz)
        mso.append(a)
        lso.append(b)
        energy.append(np.mean(np.square(seg, dtype=np.float64), axis=(0, 2)))
    return np.stack(mso), np.stack(lso), np.stack(energy)
