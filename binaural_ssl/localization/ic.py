"""
Inferior colliculus (Sec. II, Fig. 5): Bayesian MSO/LSO -> IC connection weights, Eqs. (1)-(9).

Weights are learned from spike counts at the ``K`` trained angles ``theta_k``:

- Eq. (3): ``lambda_k`` is the mean spike count of each neuron over the training windows of
  angle ``theta_k`` (maximum-likelihood Poisson rate).
- Eq. (2): Poisson likelihood of one spike of neuron ``(i, j)``, ``lambda exp(-lambda) / 1!``.
  The rate is taken per sample slot (``lambda_k / n_slots``, with ``n_slots`` the window length
  in samples), so it is below 1 and the likelihood grows with the rate, as a neuron fires at
  most once per sample.
- Eqs. (4)-(5): uniform prior ``1/K``, evidence and Bayes rule give ``P_k`` per neuron.
- Eqs. (6)-(8): pruning by the thresholds omega (relative to the largest ``P_k`` of the
  neuron), LSO connections only in channels with ``f_i >= f_tau``.
- Eq. (1): ``S^IC = S^MSO * E^MSO + S^LSO * E^LSO - S^LSO * I^LSO`` summed over the neurons
  ``j`` feeding IC neuron ``c_{i,k}``. The spike counts enter as fractions of the channel's
  coincidences in the window, so that ``S^IC`` does not scale with sound level, window length
  or ``f_i``.
- Eq. (9): softmax over the ``K`` IC neurons of each channel.
"""

from dataclasses import asdict, dataclass

from binaural_ssl.errors import ParameterError
from binaural_ssl.ranges import check_ranges, Range
import numpy as np
import numpy.typing as npt

F_TAU_HZ = 1400.0


# ICConfig's bounds (``binaural_ssl.ranges``).
RANGES = {
    'omega_e_mso': Range(0.0, 1.0, '', 'MSO excitatory pruning threshold (Eq. 6)'),
    'omega_e_lso': Range(0.0, 1.0, '', 'LSO excitatory pruning threshold (Eq. 7)'),
    'omega_i_lso': Range(0.0, 1.0, '', 'LSO inhibitory pruning threshold (Eq. 8)'),
    'f_tau_hz': Range(0.0, 24000.0, 'Hz', 'LSO connections only from channels above this'),
}


@dataclass(frozen=True)
class ICConfig:
    """
    Pruning thresholds of Eqs. (6)-(8) and the LSO frequency threshold ``f_tau``.

    Attributes
    ----------
    omega_e_mso, omega_e_lso, omega_i_lso : float
        Thresholds in [0, 1], relative to each neuron's largest posterior (the paper gives no
        values). ``omega_i_lso`` 0.05 keeps Eq. (8)'s inhibition only for the angles a neuron
        almost never fires at (why 0.05, not 0.2: docs/results.md, 'Why the localizer departs
        from the paper').
    f_tau_hz : float
        LSO connections only for channels with ``f_i >= f_tau_hz`` (1400 Hz in the paper).

    """

    omega_e_mso: float = 0.5
    omega_e_lso: float = 0.5
    omega_i_lso: float = 0.05
    f_tau_hz: float = F_TAU_HZ

    def __post_init__(self) -> None:
        """Validate the thresholds."""
        check_ranges(self, RANGES)

    def to_dict(self) -> dict:
        """Return a JSON-ready description."""
        return asdict(self)


@dataclass(frozen=True)
class ICWeights:
    """
    Connection weights, each of shape (I, J, K).

    Attributes
    ----------
    e_mso, e_lso, i_lso : np.ndarray, shape (I, J, K)
        ``E^MSO``, ``E^LSO`` and ``I^LSO`` of Eqs. (6)-(8).

    """

    e_mso: npt.NDArray[np.float64]
    e_lso: npt.NDArray[np.float64]
    i_lso: npt.NDArray[np.float64]


def mean_counts(counts: npt.NDArray[np.floating], labels: npt.NDArray[np.integer], *,
                n_angles: int) -> npt.NDArray[np.float64]:
    """
    Return Eq. (3): the mean spike count ``lambda_k`` of each neuron per angle.

    Parameters
    ----------
    counts : np.ndarray, shape (N, I, J)
        Spike counts of the training windows.
    labels : np.ndarray, shape (N,), int
        Index ``k`` of each window's angle.
    n_angles : int
        ``K``; every angle needs at least one window.

    Returns
    -------
    np.ndarray, shape (K, I, J)

    """
    counts = np.asarray(counts, dtype=np.float64)
    labels = np.asarray(labels)
    n_per_angle = np.bincount(labels, minlength=n_angles)
    if n_per_angle.size > n_angles or np.any(n_per_angle == 0):
        raise ParameterError(
            f'every one of the {n_angles} angles needs training windows, got counts '
            f'{n_per_angle.tolist()}')
    sums = np.zeros((n_angles,) + counts.shape[1:])
    np.add.at(sums, labels, counts)
    return sums / n_per_angle[:, None, None]


def neuron_posteriors(lam: npt.NDArray[np.float64], *, n_slots: int) -> npt.NDArray[np.float64]:
    """
    Return Eqs. (2)-(5): the posterior ``P_k`` of each angle for each neuron.

    Parameters
    ----------
    lam : np.ndarray, shape (K, I, J)
        Mean counts per window (Eq. 3).
    n_slots : int
        Samples per training window; ``lam / n_slots`` is the rate per sample slot.

    Returns
    -------
    np.ndarray, shape (I, J, K)
        ``p(theta_k | m_ij)``, summing to 1 over ``k`` (uniform where a neuron never fired).

    """
    rate = np.asarray(lam, dtype=np.float64) / float(n_slots)
    likelihood = rate * np.exp(-rate)                       # Eq. (2), one spike (S! = 1)
    prior = 1.0 / lam.shape[0]                              # uniform p(theta_k)
    evidence = np.sum(likelihood * prior, axis=0)           # Eq. (4)
    n_angles = lam.shape[0]
    posterior = np.where(evidence > 0, likelihood * prior / np.where(evidence > 0, evidence, 1),
                         1.0 / n_angles)                    # Eq. (5)
    return np.moveaxis(posterior, 0, -1)


def prune_weights(p_mso: npt.NDArray[np.float64], p_lso: npt.NDArray[np.float64], *,
                  centres_hz: npt.NDArray[np.float64], config: ICConfig) -> ICWeights:
    """
    Return Eqs. (6)-(8): the pruned excitatory and inhibitory weights.

    Parameters
    ----------
    p_mso, p_lso : np.ndarray, shape (I, J, K)
        Neuron posteriors (Eq. 5) of the MSO and the LSO.
    centres_hz : np.ndarray, shape (I,)
        Channel centre frequencies (LSO weights only where ``f_i >= f_tau``).
    config : ICConfig
        The thresholds omega.

    Returns
    -------
    ICWeights

    """
    max_mso = p_mso.max(axis=-1, keepdims=True)
    max_lso = p_lso.max(axis=-1, keepdims=True)
    high = (np.asarray(centres_hz) >= config.f_tau_hz)[:, None, None]
    e_mso = np.where(p_mso > config.omega_e_mso * max_mso, p_mso, 0.0)             # Eq. (6)
    e_lso = np.where((p_lso > config.omega_e_lso * max_lso) & high, p_lso, 0.0)     # Eq. (7)
    i_lso = np.where((p_lso < config.omega_i_lso * max_lso) & high, 1.0 - p_lso, 0.0)  # (8)
    return ICWeights(e_mso=e_mso, e_lso=e_lso, i_lso=i_lso)


def fit_ic(s_mso: npt.NDArray[np.floating], s_lso: npt.NDArray[np.floating],
           labels: npt.NDArray[np.integer], *, n_angles: int, n_slots: int,
           centres_hz: npt.NDArray[np.float64], config: ICConfig) -> ICWeights:
    """Fit the IC weights (Eqs. 2-8) from training counts of shape (N, I, J) and labels (N,)."""
    p_mso = neuron_posteriors(mean_counts(s_mso, labels, n_angles=n_angles), n_slots=n_slots)
    p_lso = neuron_posteriors(mean_counts(s_lso, labels, n_angles=n_angles), n_slots=n_slots)
    return prune_weights(p_mso, p_lso, centres_hz=centres_hz, config=config)


def channel_fractions(counts: npt.NDArray[np.floating]) -> npt.NDArray[np.float64]:
    """Return counts divided by each channel's total over its ``J`` neurons, shape as input."""
    counts = np.asarray(counts, dtype=np.float64)
    total = counts.sum(axis=-1, keepdims=True)
    return counts / np.where(total > 0, total, 1.0)


def ic_response(s_mso: npt.NDArray[np.floating], s_lso: npt.NDArray[np.floating],
                weights: ICWeights) -> npt.NDArray[np.float64]:
    """
    Return Eq. (1): the IC activity ``S^IC``.

    Parameters
    ----------
    s_mso, s_lso : np.ndarray, shape (..., I, J)
        Spike counts of one or more windows.
    weights : ICWeights
        Weights of shape (I, J, K).

    Returns
    -------
    np.ndarray, shape (..., I, K)

    """
    f_mso = channel_fractions(s_mso)
    f_lso = channel_fractions(s_lso)
    return (np.einsum('...ij,ijk->...ik', f_mso, weights.e_mso)
            + np.einsum('...ij,ijk->...ik', f_lso, weights.e_lso - weights.i_lso))


def channel_softmax(s_ic: npt.NDArray[np.floating], *, gain: float = 1.0
                    ) -> npt.NDArray[np.float64]:
    """Return Eq. (9): softmax over the ``K`` IC neurons of each channel, shape as input."""
    z = gain * np.asarray(s_ic, dtype=np.float64)
    z = z - z.max(axis=-1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=-1, keepdims=True)


def ic_posterior(s_ic: npt.NDArray[np.floating], *, gain: float) -> npt.NDArray[np.float64]:
    """
    Return the IC-only posterior over angles (no MLP), shape (..., K).

    The product over channels of the Eq. (9) softmaxes (channels as independent experts),
    i.e. a softmax of ``gain * sum_i S^IC_i``; ``gain`` is fitted on the training set.
    """
    z = gain * np.asarray(s_ic, dtype=np.float64).sum(axis=-2)
    z = z - z.max(axis=-1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=-1, keepdims=True)
