"""
The SSL activity gate's threshold: ``binaural-ssl benchmark gate [--thresholds ...]``.

A window of the stream reaches ``/ssl/azimuth`` only when its band power rises
``activity_db`` over the noise floor (``binaural_ssl.localization.gate``). Too low a threshold
publishes windows of fan noise, and the head turns toward nothing; too high a threshold
publishes few speech windows, and the head needs more utterances to converge.

Each condition is one continuous stream as ``ssl_node`` hears it: every shipped utterance
(``binaural_ssl/data/utterances``) rendered with the KEMAR head in the condition's room at a
random frontal azimuth, separated by pauses of fan noise only (the first ``LEAD_S`` seconds
too, so that the floor is learnt; those windows are not scored). The localizer runs once with
the gate open (``activity_db=0``); the gate's floor does not depend on its own decisions, so
every threshold is then applied to the same windows' excess. Windows are labelled by the dry
source: speech (at least half of the window inside an utterance) or pause (nothing of an
utterance or its reverberant tail in the window). Printed per condition and threshold: speech
windows published (%), their accuracy (|error| <= 15 deg, one bin) and pause windows
published (%), each with a 95 % bootstrap interval over utterances or pauses.
"""

import argparse
import math
import sys

from binaural_ssl.angles import angular_difference_deg
from binaural_ssl.lab.benchmarks import one_line_errors
from binaural_ssl.lab.experiments.common import Condition, CONDITIONS, Progress
import numpy as np

DEMO = Condition('demo', "the demo's room (fan 45 dB SPL, speech 60 dB SPL, RT60 0.3 s)",
                 0.3, 60.0, 45.0)
"""The closed-loop demo's condition, beside the paper's."""
GATE_CONDITIONS = {'demo': DEMO, **CONDITIONS}
THRESHOLDS_DB = (2.0, 3.0, 3.5, 4.0, 5.0, 6.0, 8.0)
LEAD_S = 4.0
PAUSE_S = (1.5, 3.0)
TAIL_S = 0.5
"""Reverberant tail after an utterance that a pause window must not touch."""
CORRECT_DEG = 15.0
BOOTSTRAP = 1000


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='binaural-ssl benchmark gate',
                                     description=__doc__.split('\n\n')[0])
    parser.add_argument('--thresholds', type=float, nargs='+', default=list(THRESHOLDS_DB),
                        help='activity_db values to compare (dB)')
    parser.add_argument('--conditions', nargs='+', choices=list(GATE_CONDITIONS),
                        default=list(GATE_CONDITIONS))
    parser.add_argument('--seed', type=int, default=2018)
    return parser


def render_stream(condition: Condition, rng: np.random.Generator):
    """
    Return ``(audio (n, 2), utterances)`` of one condition's stream at 16 kHz.

    ``utterances`` holds ``(start_s, end_s, azimuth_deg)`` of each shipped utterance's dry
    source in the stream.
    """
    from binaural_ssl.audio import resample
    from binaural_ssl.lab.sim import tts
    from binaural_ssl.lab.sim.noise import fan_noise
    from binaural_ssl.lab.sim.render import render_source

    rate = 16000
    pieces, utterances, t = [np.zeros((int(LEAD_S * rate), 2), np.float32)], [], LEAD_S
    for utterance in tts.shipped_utterances():
        mono, source_rate = tts.load_utterance(utterance)
        mono = resample(np.asarray(mono, np.float32), from_rate_hz=source_rate,
                        to_rate_hz=rate)
        azimuth = float(rng.uniform(-80.0, 80.0))
        ear = render_source(mono, source_rate_hz=rate, azimuth_deg=azimuth,
                            room=condition.room(), speech_db_spl=condition.speech_db_spl,
                            rng=rng)
        pause = np.zeros((int(rng.uniform(*PAUSE_S) * rate), 2), np.float32)
        utterances.append((t, t + mono.size / rate, azimuth))
        pieces += [ear, pause]      # the pause starts after the room's tail
        t += (ear.shape[0] + pause.shape[0]) / rate
    audio = np.concatenate(pieces)
    if condition.ego_noise_db_spl is not None:
        audio += fan_noise(audio.shape[0], sample_rate_hz=rate,
                           level_db_spl=condition.ego_noise_db_spl, rng=rng)
    return audio, utterances


def label_windows(estimates, utterances, window_s: float):
    """
    Return ``(speech, pause)`` window lists of one stream.

    ``speech``: ``(utterance index, excess_db, |error| deg)``; ``pause``: ``(pause index,
    excess_db)``; windows ending before ``LEAD_S`` and windows of neither kind are left out.
    """
    speech, pause = [], []
    for e in estimates:
        end = e.t_end_s
        start = end - window_s
        if end < LEAD_S:
            continue
        for k, (u_start, u_end, azimuth) in enumerate(utterances):
            inside = max(0.0, min(end, u_end) - max(start, u_start))
            if inside >= 0.5 * window_s:
                error = (abs(angular_difference_deg(e.azimuth_deg, azimuth))
                         if math.isfinite(e.azimuth_deg) else 180.0)
                speech.append((k, e.excess_db, error))
                break
        else:
            touching = [k for k, (u_start, u_end, _) in enumerate(utterances)
                        if start < u_end + TAIL_S and end > u_start]
            if not touching:
                previous = sum(1 for u_start, _, _ in utterances if u_start < start)
                pause.append((previous, e.excess_db))
    return speech, pause


def _rate(groups: dict, rng: np.random.Generator) -> tuple[float, float, float]:
    """Return the pooled rate (%) of ``{group: (hits, n)}`` and its 95 % bootstrap interval."""
    hits = np.array([h for h, _ in groups.values()], np.float64)
    counts = np.array([n for _, n in groups.values()], np.float64)
    if counts.sum() == 0:
        return math.nan, math.nan, math.nan
    picks = rng.integers(0, len(counts), size=(BOOTSTRAP, len(counts)))
    rates = hits[picks].sum(axis=1) / np.maximum(counts[picks].sum(axis=1), 1)
    low, high = np.percentile(100.0 * rates, [2.5, 97.5])
    return 100.0 * hits.sum() / counts.sum(), float(low), float(high)


def gate_figures(speech, pause, threshold_db: float, rng: np.random.Generator) -> dict:
    """Return published-speech, accuracy and published-pause rates (%) at one threshold."""
    published, correct, noise = {}, {}, {}
    for k, excess, error in speech:
        on = excess >= threshold_db
        hits, n = published.get(k, (0, 0))
        published[k] = (hits + on, n + 1)
        if on:
            hits, n = correct.get(k, (0, 0))
            correct[k] = (hits + (error <= CORRECT_DEG), n + 1)
    for k, excess in pause:
        hits, n = noise.get(k, (0, 0))
        noise[k] = (hits + (excess >= threshold_db), n + 1)
    return {'speech': _rate(published, rng), 'correct': _rate(correct, rng),
            'pause': _rate(noise, rng)}


@one_line_errors('benchmark gate')
def main(argv: list[str] | None = None) -> int:
    """Print the gate table; return 0 (1 on a user error)."""
    args = _parser().parse_args(argv)
    from binaural_ssl.localization.localizer import localize_array, LocalizerConfig
    from binaural_ssl.localization.model import load_model

    model = load_model()
    config = LocalizerConfig(activity_db=0.0)
    progress = Progress(len(args.conditions), 'conditions')
    print(f'# binaural-ssl benchmark gate: every shipped utterance per condition, KEMAR, '
          f'random frontal azimuths, pauses {PAUSE_S[0]:g}-{PAUSE_S[1]:g} s of fan noise; '
          f'window {config.window_s} s, hop {config.hop_s} s; 95 % bootstrap intervals')
    for name in args.conditions:
        condition = GATE_CONDITIONS[name]
        rng = np.random.default_rng(args.seed)
        audio, utterances = render_stream(condition, rng)
        estimates = localize_array(audio, sample_rate_hz=16000, model=model, config=config)
        speech, pause = label_windows(estimates, utterances, config.window_s)
        progress.step(name)
        print(f'\n{condition.label}: {len(speech)} speech windows of {len(utterances)} '
              f'utterances, {len(pause)} pause windows')
        print('| activity_db | speech windows published | of them within 15 deg | '
              'pause windows published |')
        print('|---|---|---|---|')
        for threshold in args.thresholds:
            figures = gate_figures(speech, pause, threshold, np.random.default_rng(args.seed))
            cells = [f'{v:.1f} [{lo:.1f}, {hi:.1f}]' for v, lo, hi in figures.values()]
            print(f'| {threshold:g} | ' + ' | '.join(cells) + ' |', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
