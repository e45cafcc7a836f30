"""
The streaming localizer: audio chunks in, one ``Estimate`` per analysis window out.

Pipeline per window (Sec. II): gammatone filterbank (state kept across chunks) -> phase-locked
spikes -> MSO (ITD) and LSO (ILD) counts -> IC (Eq. 1) -> channel softmax (Eq. 9) -> MLP
(Eq. 10) -> posterior over the trained angles; then optionally the Bayesian tracking filter,
and a continuous azimuth: from the model's regression head (the paper's future work,
"1-degree resolution by regression") where the posterior puts the talker within
``SSLModel.regression_within_deg`` of the nose with confidence, and the head agrees with it to
within half a bin spacing, else by interpolating the posterior around its peak. An activity gate
(band-energy noise-floor tracker) marks windows of silence or steady ego noise as inactive;
those carry no azimuth.
"""

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
import math
from pathlib import Path
import time

from binaural_ssl.angles import mirror_front_back_deg, wrap_deg
from binaural_ssl.audio import (BLOCK_FRAMES, is_clipped, SAMPLE_RATE, stereo_blocks,
                                validate_stereo)
from binaural_ssl.audio_stream import StreamingResampler
from binaural_ssl.errors import ModelError
from binaural_ssl.localization.features import spike_features
from binaural_ssl.localization.gate import ActivityGate
from binaural_ssl.localization.ic import channel_softmax, ic_posterior, ic_response
from binaural_ssl.localization.mlp import MLPClassifier, regression_features, Regressor
from binaural_ssl.localization.model import load_model, SSLModel
from binaural_ssl.localization.spikes import SpikeStream
from binaural_ssl.localization.tracking import BinTracker
from binaural_ssl.ranges import check_ranges, Range
import numpy as np
import numpy.typing as npt


# LocalizerConfig's bounds (``binaural_ssl.ranges``; ssl_node's parameters use them too).
RANGES = {
    'sample_rate_hz': SAMPLE_RATE,
    'window_s': Range(0.05, 2.0, 's', 'analysis window'),
    'hop_s': Range(0.01, 2.0, 's', 'hop between windows (at most window_s): one SSL '
                   'iteration per hop'),
    'activity_db': Range(0.0, 40.0, 'dB', 'activity gate: band-power excess over the noise '
                         'floor that makes a window hold sound; quieter windows give no '
                         'estimate'),
    'noise_floor_s': Range(0.05, 60.0, 's', 'history of the noise-floor tracker (at least '
                           'window_s)'),
    'silence_db': Range(-200.0, 0.0, 'dB', 'windows whose loudest band is below this (re '
                        'full scale) are silent'),
    'tracking_speed_deg_s': Range(0.0, 1000.0, 'deg/s', 'largest expected angular speed of '
                                  'the talker'),
    'tracking_jump_probability': Range(0.0, 1.0, '', 'probability per hop that the talker '
                                       'jumps anywhere'),
    'regression_min_confidence': Range(0.0, 1.0, '', 'smallest posterior peak for which the '
                                       'regression head is used'),
    'ambiguity_ratio': Range(0.0, 1.0, '', 'mirror-direction mass that flags front/back '
                             'ambiguity'),
    'noise_every': Range(0, 1000, '', 'classify every Nth window of the noise floor (inactive, '
                         'not silent) as the direction of the noise; 0 = never'),
    'channel_snr_db': Range(0.0, 40.0, 'dB', 'drop the evidence of the channels whose window '
                            'power exceeds their noise floor by less than this (noise-dominated '
                            'channels); 0 = keep every channel'),
}


@dataclass(frozen=True)
class LocalizerConfig:
    """
    Run-time settings of the localizer (the model fixes the rest).

    Attributes
    ----------
    sample_rate_hz : int
        Rate of the incoming audio; must equal the model's.
    window_s, hop_s : float
        Analysis window length and hop (one estimate per hop once a window is full).
    activity_db : float
        Band-power excess over the noise floor (mean over the quarter of the bands that
        rise most) that makes a window active.
    noise_floor_s : float
        History of the noise-floor tracker.
    silence_db : float
        Windows whose loudest band is below this (dB re full scale) are silent.
    tracking : bool
        Integrate windows over time with the Bayesian bin filter (off by default).
    tracking_speed_deg_s : float
        Largest expected angular speed of the talker (motion model width).
    tracking_jump_probability : float
        Probability per hop that the talker jumps anywhere.
    use_mlp : bool
        Classify with the MLP (Eq. 10); False uses the IC posterior alone (and no
        regression head).
    use_regression : bool
        Take the continuous azimuth of frontal windows from the model's regression head
        when it has one (with the MLP only); False always interpolates the posterior.
    regression_min_confidence : float
        The regression head is used only for windows whose own posterior peak (Eq. 10) is at
        least this (0..1): on a flat posterior the head is unreliable too (why 0.6:
        docs/results.md, 'Why the localizer departs from the paper').
    ambiguity_ratio : float
        Full-circle models: flag front/back ambiguity when the posterior mass around the
        mirror direction is at least this fraction of the mass around the estimate.
    device : str
        torch device of the MLP ('cpu' or 'cuda').
    noise_every : int
        Classify every Nth inactive, non-silent window too, as an estimate of where the steady
        noise comes from (``Estimate.noise``; the ``snr`` listening policy's noise source,
        ``binaural_ssl.control.listening``); 0 never does (no cost).
    channel_snr_db : float
        Per-channel SNR masking (channel selection as in May, van de Par and Kohlrausch
        2011): in an active window, a channel whose band power exceeds the activity gate's
        noise floor of that channel by less than this (dB) is dominated by the steady noise;
        its MSO/LSO counts are dropped, so that Eq. (9) gives it a uniform distribution (as
        a channel without spikes). 0 keeps every channel (the default).

    """

    sample_rate_hz: int = 16000
    window_s: float = 0.5
    hop_s: float = 0.25
    activity_db: float = 3.5
    noise_floor_s: float = 4.0
    silence_db: float = -90.0
    tracking: bool = False
    tracking_speed_deg_s: float = 60.0
    tracking_jump_probability: float = 0.05
    use_mlp: bool = True
    use_regression: bool = True
    regression_min_confidence: float = 0.6
    ambiguity_ratio: float = 0.5
    device: str = 'cpu'
    noise_every: int = 0
    channel_snr_db: float = 0.0

    def __post_init__(self) -> None:
        """Validate every value against its bound."""
        check_ranges(self, RANGES)
        RANGES['hop_s'].check('hop_s', self.hop_s, high=self.window_s)
        RANGES['noise_floor_s'].check('noise_floor_s', self.noise_floor_s, low=self.window_s)


@dataclass
class Estimate:
    """
    The result of one analysis window.

    Attributes
    ----------
    t_end_s : float
        Time of the end of the window from the start of the stream, s.
    azimuth_deg : float
        Head-relative azimuth (REP 103, degrees, continuous); NaN when inactive.
    confidence : float
        Largest posterior probability (Eq. 10), 0..1; 0 when inactive.
    variance_deg2 : float
        Posterior variance of the azimuth, deg^2 (inf when inactive).
    posterior : np.ndarray, shape (K,)
        Probability per bin of ``Localizer.bin_centres_deg`` (sums to 1; uniform when
        inactive).
    active : bool
        The window holds a sound (activity gate).
    front_back_ambiguous : bool
        The estimate may be the mirror image (180 - azimuth) of the true direction: always
        for a frontal-only model away from +-90 deg; for a full-circle model when the posterior
        holds comparable mass at the mirror direction.
    compute_s : float
        Processing time of this window (features, classification, tracking), s.
    excess_db : float
        Band-power excess over the noise floor (activity gate), dB.
    noise : bool
        An inactive window classified as the direction of the noise floor
        (``LocalizerConfig.noise_every``): azimuth, confidence, variance and posterior are
        the noise's, ``active`` stays False.

    """

    t_end_s: float
    azimuth_deg: float
    confidence: float
    variance_deg2: float
    posterior: npt.NDArray[np.float64]
    active: bool
    front_back_ambiguous: bool
    compute_s: float = 0.0
    excess_db: float = field(default=float('nan'))
    noise: bool = False

    def to_dict(self) -> dict:
        """Return the docs/interfaces.md JSON keys (``t_s, azimuth_deg, confidence, active``)."""
        return {'t_s': round(self.t_end_s, 4),
                'azimuth_deg': (None if not math.isfinite(self.azimuth_deg)
                                else round(self.azimuth_deg, 2)),
                'confidence': round(self.confidence, 4),
                'active': bool(self.active)}


def summarize_posterior(posterior: npt.NDArray[np.float64], *,
                        centres_deg: npt.NDArray[np.float64], full_circle: bool
                        ) -> tuple[float, float, float]:
    """
    Return ``(azimuth_deg, confidence, variance_deg2)`` of a posterior over bins.

    The azimuth is the posterior-weighted mean of the peak bin and its two neighbours (on the
    circle for a full-circle model), which is continuous between bin centres; the variance is
    the posterior's second moment about it plus 1 deg^2 (resolution floor).
    """
    k = int(np.argmax(posterior))
    n = posterior.size
    if full_circle:
        idx = np.array([(k - 1) % n, k, (k + 1) % n])
    else:
        idx = np.arange(max(0, k - 1), min(n, k + 2))
    offsets = wrap_deg(centres_deg[idx] - centres_deg[k])
    weights = posterior[idx]
    azimuth = float(wrap_deg(centres_deg[k] + np.sum(weights * offsets) / np.sum(weights)))
    diff = centres_deg - azimuth
    if full_circle:
        diff = wrap_deg(diff)
    variance = float(np.sum(posterior * diff ** 2)) + 1.0
    return azimuth, float(posterior[k]), variance


class Localizer:
    """Streaming binaural sound source localizer (see the module docstring)."""

    def __init__(self, model: SSLModel, *, config: LocalizerConfig | None = None) -> None:
        """Check the model against the configuration and set up the streaming state."""
        if config is None:
            config = LocalizerConfig(sample_rate_hz=model.sample_rate_hz)
        if config.sample_rate_hz != model.sample_rate_hz:
            raise ModelError(
                f'the model is for {model.sample_rate_hz} Hz audio but the localizer is '
                f'configured for {config.sample_rate_hz} Hz; resample the audio or use a model '
                f'trained at {config.sample_rate_hz} Hz (binaural-ssl train --sample-rate)')
        self.model = model
        self.config = config
        self.sample_rate_hz = model.sample_rate_hz
        self.bin_centres_deg = np.asarray(model.angles_deg, dtype=np.float64)
        self.full_circle = model.full_circle
        self._spacing = float(np.min(np.diff(self.bin_centres_deg))) \
            if self.bin_centres_deg.size > 1 else 360.0
        self._win = int(round(config.window_s * self.sample_rate_hz))
        self._hop = int(round(config.hop_s * self.sample_rate_hz))
        self._mlp = MLPClassifier(model.mlp, device=config.device) if config.use_mlp else None
        self._regressor = (Regressor(model.regression, device=config.device)
                           if config.use_regression and model.regression is not None else None)
        self._filterbank = model.spec.make_filterbank()
        self._gate = ActivityGate(model.spec.n_channels, sample_rate_hz=self.sample_rate_hz,
                                  activity_db=config.activity_db,
                                  floor_s=config.noise_floor_s, silence_db=config.silence_db)
        self._spikes = (SpikeStream(), SpikeStream())
        self._tracker = BinTracker(self.bin_centres_deg, full_circle=self.full_circle,
                                   speed_deg_s=config.tracking_speed_deg_s, hop_s=config.hop_s,
                                   jump_probability=config.tracking_jump_probability)
        self.reset()

    @classmethod
    def from_file(cls, path: str | Path | None = None, *,
                  config: LocalizerConfig | None = None) -> 'Localizer':
        """Load a model file (None = the shipped default KEMAR model) and build a localizer."""
        return cls(load_model(path), config=config)

    def reset(self) -> None:
        """Start a new stream: zero filter state, gate history, tracker and clock."""
        self._filterbank.reset()
        self._gate.reset()
        self._tracker.reset()
        n_ch = self.model.spec.n_channels
        self._power = np.zeros((n_ch, 0))
        self._pending: list[npt.NDArray[np.float64]] = []
        self._power_start = 0
        for stream in self._spikes:
            stream.reset()
        self._total = 0
        self._next_end = self._win
        self._inactive = 0
        self.timing = {'compute_s': 0.0, 'audio_s': 0.0, 'windows': 0}

    def process(self, chunk: npt.NDArray) -> list[Estimate]:
        """
        Feed the next audio chunk; return the estimates of the windows it completes.

        Parameters
        ----------
        chunk : np.ndarray, shape (n, 2), float32 in [-1, 1] or int16
            Left, right ear. Any ``n`` (also 0); the result does not depend on how a signal
            is cut into chunks.

        Returns
        -------
        list of Estimate
            One per window ending inside this chunk, in time order.

        """
        audio = validate_stereo(chunk, name='audio chunk', allow_empty=True)
        started = time.perf_counter()
        bands = self._filterbank.process(audio)
        self._pending.append(self._gate.push(bands))
        self._spikes[0].push(bands[0])
        self._spikes[1].push(bands[1])
        self._total += audio.shape[0]
        out = []
        if self._next_end <= self._total:
            self._power = np.concatenate([self._power] + self._pending, axis=1)
            self._pending = []
            while self._next_end <= self._total:
                start = self._next_end - self._win
                lo = start - self._power_start
                power = np.mean(self._power[:, lo:lo + self._win], axis=1)
                out.append(self._estimate_stream(start, power))
                self._next_end += self._hop
            keep_from = self._next_end - self._win - self._power_start
            if keep_from > 0:
                self._power = self._power[:, keep_from:]
                self._power_start += keep_from
            for stream in self._spikes:
                stream.discard_before(self._next_end - self._win)
        self.timing['compute_s'] += time.perf_counter() - started
        self.timing['audio_s'] += audio.shape[0] / self.sample_rate_hz
        self.timing['windows'] += len(out)
        return out

    def flush(self) -> list[Estimate]:
        """
        End the stream, then ``reset()``.

        A stream shorter than one window gets one estimate, its window completed with
        silence; otherwise the audio after the last full window (less than a hop) is dropped,
        as padding it would analyse an artificial offset.
        """
        out = []
        if 0 < self._total < self._win:
            out = self.process(np.zeros((self._win - self._total, 2), dtype=np.float32))
        self.reset()
        return out

    def _classify(self, s_mso: npt.NDArray[np.float64], s_lso: npt.NDArray[np.float64]
                  ) -> tuple[npt.NDArray[np.float64], npt.NDArray | None]:
        """Return the posterior over the bins and the Eq. (9) inputs (None without MLP)."""
        s_ic = ic_response(s_mso, s_lso, self.model.ic)                        # Eq. (1)
        if self._mlp is not None:
            inputs = channel_softmax(s_ic, gain=self.model.softmax_gain)        # Eq. (9)
            return self._mlp.posterior(inputs[None])[0], inputs                 # Eq. (10)
        return ic_posterior(s_ic, gain=self.model.ic_gain), None

    def _refine(self, azimuth: float, inputs: npt.NDArray | None,
                posterior: npt.NDArray[np.float64]) -> float:
        """
        Return the regression head's azimuth for a frontal window, else ``azimuth``.

        ``azimuth`` comes from the (tracked) posterior; the head, reading the window's Eq. (9)
        input and its own ``posterior`` (before tracking), is used where that lies within
        ``regression_within_deg`` of the nose, the window's posterior peak reaches
        ``regression_min_confidence`` and the head's answer lies within half a bin spacing
        of ``azimuth`` (a head far from the posterior's peak is extrapolating). These gates
        cost no bin accuracy on held-out speech, where a gate of one bin spacing without the
        confidence test lost 0.4 (iCub-like) to 4.6 (hard) points.
        """
        if self._regressor is None or inputs is None:
            return azimuth
        if (abs(azimuth) > self.model.regression_within_deg
                or float(np.max(posterior)) < self.config.regression_min_confidence):
            return azimuth
        regressed = float(self._regressor.azimuth_deg(
            regression_features(inputs[None], posterior[None]))[0])
        if abs(regressed - azimuth) > 0.5 * self._spacing:
            return azimuth
        return regressed

    def _estimate_stream(self, start: int, power: npt.NDArray[np.float64]) -> Estimate:
        """Estimate the window ``start..start+win`` of the stream (gated, tracked)."""
        started = time.perf_counter()
        end_sample = start + self._win
        active, excess_db = self._gate.decide(power, end_sample=end_sample)
        n_bins = self.bin_centres_deg.size
        if not active:
            if self.config.tracking:
                self._tracker.predict()
            self._inactive += 1
            every = self.config.noise_every
            if every and self._inactive % every == 0 and \
                    10.0 * math.log10(float(np.max(power)) + 1e-20) >= self.config.silence_db:
                return self._noise_estimate(start, started, excess_db)
            return Estimate(t_end_s=end_sample / self.sample_rate_hz, azimuth_deg=float('nan'),
                            confidence=0.0, variance_deg2=float('inf'),
                            posterior=np.full(n_bins, 1.0 / n_bins), active=False,
                            front_back_ambiguous=False,
                            compute_s=time.perf_counter() - started, excess_db=excess_db)
        dropped = None
        if self.config.channel_snr_db > 0.0:
            dropped = self._gate.channel_excess_db(power) < self.config.channel_snr_db
        window_posterior, inputs = self._window_posterior(start, dropped=dropped)
        posterior = window_posterior
        if self.config.tracking:
            posterior = self._tracker.update(window_posterior).copy()
        azimuth, confidence, variance = summarize_posterior(
            posterior, centres_deg=self.bin_centres_deg, full_circle=self.full_circle)
        azimuth = self._refine(azimuth, inputs, window_posterior)
        return Estimate(t_end_s=end_sample / self.sample_rate_hz, azimuth_deg=azimuth,
                        confidence=confidence, variance_deg2=variance, posterior=posterior,
                        active=True, front_back_ambiguous=self._ambiguous(azimuth, posterior),
                        compute_s=time.perf_counter() - started, excess_db=excess_db)

    def _window_posterior(self, start: int, *, dropped: npt.NDArray[np.bool_] | None = None
                          ) -> tuple[npt.NDArray[np.float64], npt.NDArray | None]:
        """
        Return the posterior (Eqs. 1-10) of the window from ``start`` and its MLP inputs.

        ``dropped`` (shape (I,)) marks channels whose counts are zeroed (no evidence).
        """
        end_sample = start + self._win
        s_mso, s_lso = spike_features(self._spikes[0].window(start, end_sample),
                                      self._spikes[1].window(start, end_sample),
                                      n_samples=self._win, spec=self.model.spec,
                                      centres_hz=self._filterbank.centres_hz)
        if dropped is not None and np.any(dropped):
            s_mso = np.where(dropped[:, None], 0.0, s_mso)
            s_lso = np.where(dropped[:, None], 0.0, s_lso)
        return self._classify(s_mso, s_lso)

    def _noise_estimate(self, start: int, started: float, excess_db: float) -> Estimate:
        """Classify an inactive window as the noise's direction (no tracking, no regression)."""
        posterior, _ = self._window_posterior(start)
        azimuth, confidence, variance = summarize_posterior(
            posterior, centres_deg=self.bin_centres_deg, full_circle=self.full_circle)
        return Estimate(t_end_s=(start + self._win) / self.sample_rate_hz, azimuth_deg=azimuth,
                        confidence=confidence, variance_deg2=variance, posterior=posterior,
                        active=False, front_back_ambiguous=self._ambiguous(azimuth, posterior),
                        compute_s=time.perf_counter() - started, excess_db=excess_db, noise=True)

    def _ambiguous(self, azimuth: float, posterior: npt.NDArray[np.float64]) -> bool:
        mirror = float(mirror_front_back_deg(azimuth))
        separation = abs(float(wrap_deg(azimuth - mirror)))
        if not self.full_circle:
            return separation > self._spacing
        if separation <= 2.0 * self._spacing:
            return False
        near = np.abs(wrap_deg(self.bin_centres_deg - azimuth)) <= self._spacing
        near_mirror = np.abs(wrap_deg(self.bin_centres_deg - mirror)) <= self._spacing
        return bool(posterior[near_mirror].sum()
                    >= self.config.ambiguity_ratio * posterior[near].sum())


def localize_array(audio: npt.NDArray, *, sample_rate_hz: int, model: SSLModel | None = None,
                   config: LocalizerConfig | None = None) -> list[Estimate]:
    """Localize a whole ``(frames, 2)`` signal (streamed in 1 s blocks, then flushed)."""
    model = load_model() if model is None else model
    if config is None:
        config = LocalizerConfig(sample_rate_hz=int(sample_rate_hz))
    localizer = Localizer(model, config=config)
    if int(sample_rate_hz) != localizer.sample_rate_hz:
        raise ModelError(f'the audio is at {sample_rate_hz} Hz but the model is for '
                         f'{localizer.sample_rate_hz} Hz')
    audio = validate_stereo(audio)
    block = localizer.sample_rate_hz     # 1 s blocks keep memory flat for long files
    out = []
    for start in range(0, audio.shape[0], block):
        out += localizer.process(audio[start:start + block])
    return out + localizer.flush()


def localize_file(path: str | Path, *, model_path: str | Path | None = None,
                  config: LocalizerConfig | None = None,
                  log: Callable[[str], None] | None = None) -> list[Estimate]:
    """Localize a stereo audio file, one estimate per window (``iter_localize_file``)."""
    return list(iter_localize_file(path, model_path=model_path, config=config, log=log))


def iter_localize_file(path: str | Path, *, model_path: str | Path | None = None,
                       config: LocalizerConfig | None = None,
                       log: Callable[[str], None] | None = None,
                       model: SSLModel | None = None) -> Iterator[Estimate]:
    """
    Yield the estimates of a stereo audio file as its blocks are read (memory of one block).

    A file at another sample rate than the model is resampled to the model's rate as it
    streams (reported through ``log``); ``config.sample_rate_hz``, if given, must match the
    model.
    """
    model = load_model(model_path) if model is None else model
    rate, blocks = stereo_blocks(path)
    resampler = None
    if rate != model.sample_rate_hz:
        if log is not None:
            log(f'{path}: resampling {rate} Hz -> {model.sample_rate_hz} Hz (the model rate)')
        resampler = StreamingResampler(from_rate_hz=rate, to_rate_hz=model.sample_rate_hz)
    if config is None:
        config = LocalizerConfig(sample_rate_hz=model.sample_rate_hz)
    localizer = Localizer(model, config=config)
    clipped = 0
    for block in blocks:
        clipped += is_clipped(block)
        yield from localizer.process(block if resampler is None else resampler.process(block))
    yield from localizer.flush()
    if clipped and log is not None:
        log(f'{path}: the audio clips (at full scale in {clipped} block(s) of '
            f'{BLOCK_FRAMES / rate:.1f} s): estimates there may be wrong')
