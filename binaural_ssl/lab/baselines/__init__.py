"""
Classical sound source localization baselines, measured against the biomimetic model.

These are the methods a user would pick instead of the paper's architecture, run on the same
two ear signals: GCC-PHAT with an ITD-to-azimuth map measured on the same head
(:mod:`binaural_ssl.lab.baselines.gcc_phat`), and pyroomacoustics' SRP-PHAT and NormMUSIC on a
2-microphone linear array at the interaural distance (:mod:`binaural_ssl.lab.baselines.pra_doa`).

Every baseline shares :class:`WindowBaseline`: it validates a ``(frames, 2)`` window (left,
right ear) and returns a head-relative azimuth in degrees in the frontal half-plane
[-90, +90] (REP 103: positive = left). Two microphones cannot tell front from back, so a rear
talker is always reported at its frontal mirror image; the benchmark counts that as a
front/back confusion. A name -> class registry (as pyroomacoustics' ``doa.algorithms``) lets
a parameter choose one: ``make_baseline('gcc_phat', head=head, sample_rate_hz=16000)``.
"""

from binaural_ssl.errors import ParameterError
from binaural_ssl.lab.baselines.base import BaselineConfig, BaselineEstimate, WindowBaseline
from binaural_ssl.lab.baselines.gcc_phat import gcc_phat, GccPhat, ItdMap, measure_itd_map
from binaural_ssl.lab.baselines.pra_doa import NormMusic, SrpPhat

BASELINES = {
    'gcc_phat': GccPhat,
    'srp_phat': SrpPhat,
    'normmusic': NormMusic,
}
"""Registry of the baseline localizers by name."""


def make_baseline(name: str, *, head, config: BaselineConfig | None = None,
                  **kwargs) -> WindowBaseline:
    """
    Build a baseline by its registry name.

    Parameters
    ----------
    name : str
        One of ``BASELINES`` ('gcc_phat', 'srp_phat', 'normmusic').
    head : HeadModel
        The head the audio was recorded on (its HRIRs give GCC-PHAT's ITD map, its
        ``interaural_distance_m`` the array geometry of SRP-PHAT and NormMUSIC).
    config : BaselineConfig, optional
        Sample rate, band and window settings; the defaults when omitted.
    **kwargs
        Passed to the class (e.g. ``itd_map=`` for GCC-PHAT).

    Returns
    -------
    WindowBaseline
        The localizer.

    """
    if name not in BASELINES:
        raise ParameterError(
            f'unknown baseline {name!r}; choose one of {", ".join(sorted(BASELINES))}')
    return BASELINES[name](head=head, config=config or BaselineConfig(), **kwargs)


__all__ = [
    'BASELINES', 'BaselineConfig', 'BaselineEstimate', 'GccPhat', 'ItdMap', 'NormMusic',
    'SrpPhat', 'WindowBaseline', 'gcc_phat', 'make_baseline', 'measure_itd_map',
]
