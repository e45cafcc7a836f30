"""
Bootstrap intervals for the lab's figures: resample the units of a measurement (utterances).

A figure that decides something carries its 95 % interval. The unit resampled is what was
drawn at random (an utterance: one sentence in one voice with one noise seed, heard at every
angle or by every policy), so the angles or policies it was heard at stay paired. Where the
units sit in clusters that were drawn at random too (the rooms of ``benchmark rooms``),
``cluster_picks`` resamples both stages.
"""

import math

import numpy as np
import numpy.typing as npt

BOOTSTRAP = 2000
"""Resamples per interval."""
LEVEL = 95.0
"""Interval level (%)."""


def unit_picks(groups: npt.ArrayLike, rng: np.random.Generator, *,
               resamples: int = BOOTSTRAP) -> npt.NDArray[np.int64]:
    """
    Return ``(resamples, n)`` row indices: units resampled with replacement within each group.

    ``groups`` labels each of the ``n`` units (e.g. the head it was heard on), so that a
    resample keeps every group's size (a stratified bootstrap); one label = a plain bootstrap.
    """
    groups = np.asarray(groups)
    picks = np.empty((resamples, groups.shape[0]), dtype=np.int64)
    for label in dict.fromkeys(groups.tolist()):
        members = np.flatnonzero(groups == label)
        picks[:, members] = members[rng.integers(0, members.shape[0],
                                                 size=(resamples, members.shape[0]))]
    return picks


def cluster_picks(clusters: npt.ArrayLike, rng: np.random.Generator, *,
                  resamples: int = BOOTSTRAP) -> list[npt.NDArray[np.int64]]:
    """
    Return ``resamples`` index arrays of a two-stage bootstrap: clusters, then units in them.

    ``clusters`` labels each unit (e.g. the room it was heard in). A resample draws as many
    clusters as there are, with replacement, then each drawn cluster's units with
    replacement (independently for a cluster drawn twice), so its spread covers the draw of
    the clusters as well as of the units; ``unit_picks`` stratified by cluster covers only
    the units of the clusters drawn. One cluster = a plain bootstrap of the units.
    """
    clusters = np.asarray(clusters)
    members = [np.flatnonzero(clusters == label)
               for label in dict.fromkeys(clusters.tolist())]
    picks = []
    for chosen in rng.integers(0, len(members), size=(resamples, len(members))):
        picks.append(np.concatenate([members[c][rng.integers(0, members[c].size,
                                                             size=members[c].size)]
                                     for c in chosen]))
    return picks


def interval(samples: npt.ArrayLike) -> tuple[float, float]:
    """Return the central ``LEVEL`` % percentile interval of bootstrap samples (NaN-safe)."""
    samples = np.asarray(samples, dtype=np.float64)
    samples = samples[np.isfinite(samples)]
    if samples.size == 0:
        return math.nan, math.nan
    tail = (100.0 - LEVEL) / 2.0
    low, high = np.percentile(samples, [tail, 100.0 - tail])
    return float(low), float(high)


def estimate_interval(values: npt.ArrayLike, rng: np.random.Generator, *, statistic=np.mean,
                      resamples: int = BOOTSTRAP) -> tuple[float, float, float]:
    """
    Return ``statistic`` of per-unit ``values`` and its bootstrap interval (NaN units ignored).

    ``statistic`` reduces along ``axis`` (``np.mean``, ``np.median``).
    """
    values = np.asarray(values, dtype=np.float64)
    values = values[np.isfinite(values)]
    if values.size == 0:
        return math.nan, math.nan, math.nan
    picks = rng.integers(0, values.size, size=(resamples, values.size))
    return (float(statistic(values)), *interval(statistic(values[picks], axis=1)))


def share_interval(successes: int, trials: int, *, z: float = 1.96) -> tuple[float, float]:
    """
    Return the Wilson score interval (95 % by default) of a share ``successes / trials``.

    Unlike a bootstrap it does not collapse to a point at 0 or 100 %; (NaN, NaN) without trials.
    """
    if trials <= 0:
        return math.nan, math.nan
    p = successes / trials
    denominator = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denominator
    half = z * math.sqrt(p * (1.0 - p) / trials + z * z / (4 * trials * trials)) / denominator
    return max(0.0, centre - half), min(1.0, centre + half)


def poisson_interval(count: int, *, level: float = LEVEL) -> tuple[float, float]:
    """
    Return the exact (Garwood) interval of a Poisson mean from one ``count`` of events.

    Divide by the exposure (hours of audio) for a rate; the lower bound is 0 for no event.
    """
    from scipy.stats import chi2

    if int(count) != count or count < 0:
        raise ValueError(f'count must be a whole number >= 0, got {count}')
    tail = (1.0 - level / 100.0) / 2.0
    lower = 0.0 if count == 0 else float(chi2.ppf(tail, 2 * count)) / 2.0
    return lower, float(chi2.ppf(1.0 - tail, 2 * count + 2)) / 2.0
