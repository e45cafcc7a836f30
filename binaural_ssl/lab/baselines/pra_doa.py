"""
pyroomacoustics' SRP-PHAT and NormMUSIC on the two ear signals.

The ears are modelled as a 2-microphone linear array at the head's interaural distance in the
free field (``pyroomacoustics.doa``): left ear at ``y = +d/2``, right ear at ``y = -d/2``, the
nose along ``+x``, so pyroomacoustics' azimuth (counter-clockwise from ``x``) is the REP 103
azimuth. The search grid is the frontal half-plane every degree: two microphones cannot tell
front from back. This is the off-the-shelf choice of a user who does not calibrate on the head
(a head diffracts sound, so its ITDs are larger than the free-field ``d / c`` model predicts).
"""

from binaural_ssl.errors import ParameterError
from binaural_ssl.lab.baselines.base import BaselineConfig, SPEED_OF_SOUND_M_S, WindowBaseline
import numpy as np
import numpy.typing as npt

GRID_AZIMUTHS_DEG = np.arange(-90.0, 90.5, 1.0)
"""Candidate directions of SRP-PHAT and NormMUSIC (frontal half-plane, 1-degree steps)."""


def stft_frames(audio: npt.NDArray[np.float32], *, nfft: int) -> npt.NDArray[np.complex128]:
    """
    Return the STFT of a window in pyroomacoustics' layout.

    Parameters
    ----------
    audio : np.ndarray, shape (frames, 2)
        One analysis window, at least ``nfft`` frames.
    nfft : int
        Frame length (Hann window, hop nfft / 2).

    Returns
    -------
    np.ndarray, shape (2, nfft // 2 + 1, snapshots)
        Microphones x frequency bins x time frames.

    """
    hop = nfft // 2
    n_frames = 1 + (audio.shape[0] - nfft) // hop
    idx = np.arange(nfft)[None, :] + hop * np.arange(n_frames)[:, None]
    frames = audio[idx] * np.hanning(nfft)[None, :, None]
    spec = np.fft.rfft(frames, axis=1)
    return np.transpose(spec, (2, 1, 0))


class _PraBaseline(WindowBaseline):
    """A pyroomacoustics DOA algorithm on a 2-mic array at the interaural distance."""

    algorithm = ''

    def __init__(self, *, head, config: BaselineConfig,
                 interaural_distance_m: float | None = None) -> None:
        super().__init__(head=head, config=config)
        import pyroomacoustics as pra

        distance = (float(head.interaural_distance_m) if interaural_distance_m is None
                    else float(interaural_distance_m))
        if not 0.05 <= distance <= 0.5:
            raise ParameterError(
                f'interaural_distance_m must be between 0.05 and 0.5 m, got {distance}')
        self.interaural_distance_m = distance
        mics = np.array([[0.0, 0.0], [distance / 2.0, -distance / 2.0]])
        self._doa = pra.doa.algorithms[self.algorithm](
            mics, config.sample_rate_hz, config.nfft, c=SPEED_OF_SOUND_M_S, num_src=1,
            azimuth=np.deg2rad(GRID_AZIMUTHS_DEG))
        self._grid_deg = np.rad2deg(self._doa.grid.azimuth)

    def spectrum(self, audio: npt.NDArray[np.float32]) -> npt.NDArray[np.float64]:
        """Return the steered response over ``GRID_AZIMUTHS_DEG`` for one window."""
        spec = stft_frames(audio, nfft=self.config.nfft)
        self._doa.locate_sources(
            spec, num_src=1, freq_range=[self.config.min_freq_hz, self.config.max_freq_hz])
        return np.asarray(self._doa.grid.values, dtype=np.float64)

    def _estimate(self, audio: npt.NDArray[np.float32]) -> tuple[float, float]:
        values = self.spectrum(audio)
        k = int(np.argmax(values))
        azimuth = float(self._grid_deg[k])
        if 0 < k < values.size - 1:
            y0, y1, y2 = values[k - 1], values[k], values[k + 1]
            denom = y0 - 2.0 * y1 + y2
            if denom < 0.0:
                step = float(self._grid_deg[k + 1] - self._grid_deg[k])
                azimuth += step * float(np.clip(0.5 * (y0 - y2) / denom, -0.5, 0.5))
        peak = float(values[k])
        confidence = 0.0 if peak <= 0.0 else 1.0 - float(np.median(values)) / peak
        return azimuth, confidence


class SrpPhat(_PraBaseline):
    """SRP-PHAT (``pyroomacoustics.doa.srp.SRP``) on the two ears."""

    name = 'srp_phat'
    algorithm = 'SRP'


class NormMusic(_PraBaseline):
    """NormMUSIC (MUSIC with per-frequency normalisation, ``pyroomacoustics.doa``)."""

    name = 'normmusic'
    algorithm = 'NormMUSIC'
