"""
A steady directional noise source against the localizer: how often it captures the estimate.

Usage: ``binaural-ssl benchmark ssl-noise [--snr-db 10 5 0] [--noise-azimuths 90 -45]
[--utterances N] [--channel-snr-db 3 6] [--rt60 0.3]``.

Talkers at the 13 paper angles (-90..+90 deg, 1.6 m, 60 dB SPL) in a room (RT60 ``--rt60``,
the simulator's default box, head at yaw 0, no fan) with a steady speech-shaped noise
(``sim.noise.speech_shaped_noise``, the long-term spectrum of the material; an air
conditioner, a TV) 2 m away at each of ``--noise-azimuths``, ``--snr-db`` below the speech at
the head centre. The noise runs ``LEAD_S`` before the speech starts and on during it, so the
activity gate's noise floor has learnt it. Each mixture is streamed through ``Localizer``
(shipped model unless ``--model``) in 1024-frame chunks, as the node receives them.

Scored over the active windows that hold speech (dry-source energy within 10 dB of the
utterance's loudest window, as ``benchmark ssl``): 15-deg-bin accuracy, MAE, and the share of
active windows within 15 deg of the noise (over talkers more than 30 deg from it: a talker
next to the noise is not captured by it); coverage is the share of speech windows that are
active. Methods:

- ``baseline``: ``LocalizerConfig()``;
- ``mask D dB``: ``LocalizerConfig(channel_snr_db=D)``, per-channel SNR masking;
- ``spatial``: the baseline's posterior down-weighted near the noise's own posterior, learnt
  from the noise-floor windows (``noise_every=1``, mean of their posteriors q):
  ``p * (1 - SPATIAL_STRENGTH * q / max q)``, renormalized (a lab experiment, not an option);
- ``exclusion D deg``: the head controller's ``noise_exclusion_deg``
  (``control.listening.points_at_source``) on the baseline: windows whose lateral angle lies
  within D of the source's, measured from the noise-floor windows (their circular mean), are
  the source's and give no estimate (they count against coverage, not against accuracy).

``within 7.5 deg`` is the share of the scored windows within half a bin of the talker (issue
32's target for a source 15-20 dB below the speech).
"""

import argparse
import math
import sys
import time

from binaural_ssl.angles import angular_difference_deg, PAPER_AZIMUTHS_DEG
from binaural_ssl.errors import ParameterError
from binaural_ssl.lab.benchmarks.ssl_benchmark import (BIN_HALF_WIDTH_DEG, CHUNK_FRAMES,
                                                       evaluation_material, speech_windows)
from binaural_ssl.lab.experiments.common import model_training_material
import numpy as np

LEAD_S = 3.0
"""Noise alone before the speech (s): longer than the gate's 10th-percentile floor needs."""
NOISE_DISTANCE_M = 2.0
TALKER_DISTANCE_M = 1.6
SPEECH_DB_SPL = 60.0
NEAR_NOISE_DEG = 15.0
FAR_FROM_NOISE_DEG = 30.0
SPATIAL_STRENGTH = 0.9
"""How much of the posterior the spatial down-weighting removes at the noise's peak."""


def _stream(localizer, audio):
    """Feed ``audio`` in chunks and flush; return the estimates."""
    localizer.reset()
    out = []
    for start in range(0, audio.shape[0], CHUNK_FRAMES):
        out.extend(localizer.process(audio[start:start + CHUNK_FRAMES]))
    return out + localizer.flush()


def _spatial(estimates, localizer):
    """Return ``{end frame: azimuth}`` of the active windows, posterior down-weighted near q."""
    from binaural_ssl.localization.localizer import summarize_posterior

    rate = localizer.sample_rate_hz
    q_sum, q_n, out = None, 0, {}
    for est in estimates:
        end = int(round(est.t_end_s * rate))
        if est.noise:
            q_sum = est.posterior.copy() if q_sum is None else q_sum + est.posterior
            q_n += 1
            continue
        if not est.active:
            continue
        if q_sum is None:
            out[end] = est.azimuth_deg
            continue
        q = q_sum / q_n
        p = est.posterior * (1.0 - SPATIAL_STRENGTH * q / q.max())
        p = p / p.sum()
        if int(np.argmax(p)) == int(np.argmax(est.posterior)):
            out[end] = est.azimuth_deg          # keep the regression head's refinement
        else:
            out[end] = summarize_posterior(p, centres_deg=localizer.bin_centres_deg,
                                           full_circle=localizer.full_circle)[0]
    return out


def _excluding(estimates, *, exclusion_deg: float, rate: int):
    """Return ``{end frame: azimuth}`` of the active windows not pointing at the noise."""
    from binaural_ssl.control.listening import points_at_source

    noise = [math.radians(e.azimuth_deg) for e in estimates if e.noise]
    active = {int(round(e.t_end_s * rate)): e.azimuth_deg for e in estimates if e.active}
    if not noise:
        return active
    source = math.atan2(np.mean(np.sin(noise)), np.mean(np.cos(noise)))
    return {end: az for end, az in active.items()
            if not points_at_source(math.radians(az), source,
                                    exclusion_rad=math.radians(exclusion_deg))}


def _score(rows):
    """Accuracy, MAE, near-noise share and coverage of rows (truth, estimate or NaN, noise)."""
    active = [r for r in rows if math.isfinite(r[1])]
    err = np.array([abs(angular_difference_deg(e, t)) for t, e, _ in active])
    far = [r for r in active if abs(angular_difference_deg(r[0], r[2])) > FAR_FROM_NOISE_DEG]
    near = [abs(angular_difference_deg(e, n)) <= NEAR_NOISE_DEG for _, e, n in far]
    return {'acc': float(np.mean(err < BIN_HALF_WIDTH_DEG)) if err.size else float('nan'),
            'within_7_5': float(np.mean(err <= 7.5)) if err.size else float('nan'),
            'mae': float(np.mean(err)) if err.size else float('nan'),
            'near': float(np.mean(near)) if near else float('nan'),
            'coverage': len(active) / len(rows) if rows else float('nan'),
            'n': len(active)}


def run(*, snrs_db, noise_azimuths_deg, utterances, mask_db, rt60_s, model_path, seed,
        exclusion_deg=(15.0,)):
    """Render, localize and score; return ``(table rows, notes)``."""
    import torch

    from binaural_ssl.lab.sim.head import load_head
    from binaural_ssl.lab.sim.noise import speech_shaped_noise
    from binaural_ssl.lab.sim.render import render_source
    from binaural_ssl.lab.sim.room import RoomConfig
    from binaural_ssl.localization import Localizer, LocalizerConfig
    from binaural_ssl.localization.model import load_model

    torch.set_num_threads(1)
    model = load_model(model_path)
    rate = model.sample_rate_hz
    notes: list[str] = []
    exclude_voices, exclude_sentences = model_training_material(model.metadata)
    material = evaluation_material(utterances, exclude_voices=exclude_voices,
                                   exclude_sentences=exclude_sentences,
                                   rng=np.random.default_rng(seed), notes=notes)
    head = load_head('kemar')
    room = RoomConfig(rt60_s=rt60_s) if rt60_s > 0 else None
    methods = {'baseline': Localizer(model, config=LocalizerConfig(noise_every=1))}
    for d in mask_db:
        methods[f'mask {d:g} dB'] = Localizer(
            model, config=LocalizerConfig(noise_every=1, channel_snr_db=d))
    win = int(round(methods['baseline'].config.window_s * rate))
    hop = int(round(methods['baseline'].config.hop_s * rate))
    lead = int(round(LEAD_S * rate))
    talkers = []
    for a_index, azimuth in enumerate(PAPER_AZIMUTHS_DEG.tolist()):
        for u in range(utterances):
            text, voice, mono, src_rate = material[(a_index + u) % len(material)]
            mono = np.concatenate([np.zeros(int(LEAD_S * src_rate), np.float32),
                                   np.asarray(mono, np.float32)])
            audio = render_source(mono, source_rate_hz=src_rate, azimuth_deg=float(azimuth),
                                  sample_rate_hz=rate, head=head, room=room,
                                  distance_m=TALKER_DISTANCE_M, speech_db_spl=SPEECH_DB_SPL,
                                  rng=np.random.default_rng([seed, a_index, u]))
            marks = speech_windows(mono, source_rate_hz=src_rate, sample_rate_hz=rate,
                                   n_frames=audio.shape[0], window_frames=win, hop_frames=hop)
            talkers.append((float(azimuth), audio, marks))
    longest = max(a.shape[0] for _, a, _ in talkers)
    reference = np.concatenate([np.asarray(m[2], np.float64) for m in material])
    if material[0][3] != rate:
        from binaural_ssl.audio import resample
        reference = resample(reference[:, None], from_rate_hz=material[0][3],
                             to_rate_hz=rate)[:, 0]
    steady = speech_shaped_noise(longest, reference=reference, sample_rate_hz=rate,
                                 rng=np.random.default_rng(seed))
    rows = []
    started = time.perf_counter()
    for n_index, noise_deg in enumerate(noise_azimuths_deg):
        noise = render_source(steady, source_rate_hz=rate, azimuth_deg=float(noise_deg),
                              sample_rate_hz=rate, head=head, room=room,
                              distance_m=NOISE_DISTANCE_M, speech_db_spl=SPEECH_DB_SPL,
                              rng=np.random.default_rng([seed, 1000 + n_index]))
        for snr in snrs_db:
            gain = 10.0 ** (-snr / 20.0)
            excluding = [f'exclusion {d:g} deg' for d in exclusion_deg]
            scored: dict[str, list] = {name: [] for name in
                                       list(methods) + ['spatial'] + excluding}
            lead_active = dict.fromkeys(scored, 0)
            for truth, speech, marks in talkers:
                mix = speech + gain * noise[:speech.shape[0]]
                for name, localizer in methods.items():
                    estimates = _stream(localizer, mix)
                    per = {name: {int(round(e.t_end_s * rate)): e.azimuth_deg
                                  for e in estimates if e.active}}
                    if name == 'baseline':
                        per['spatial'] = _spatial(estimates, localizer)
                        for d, key in zip(exclusion_deg, excluding):
                            per[key] = _excluding(estimates, exclusion_deg=d, rate=rate)
                    for key, found in per.items():
                        lead_active[key] += sum(end <= lead for end in found)
                        for end, is_speech in marks.items():
                            if is_speech:
                                scored[key].append((truth, found.get(end, float('nan')),
                                                    float(noise_deg)))
            for name, sub in scored.items():
                rows.append({'noise_deg': noise_deg, 'snr_db': snr, 'method': name,
                             'lead_active': lead_active[name], **_score(sub)})
    notes.append(f'localizing took {time.perf_counter() - started:.0f} s wall')
    return rows, notes


def format_table(rows) -> str:
    """Markdown table of the rows."""
    def pct(x):
        return '-' if not math.isfinite(x) else f'{100 * x:.1f}'

    lines = ['| noise az deg | SNR dB | method | acc % | within 7.5 deg % | MAE deg | '
             'within 15 deg of noise % | coverage % | active windows | active in noise-only '
             'lead |',
             '|---|---|---|---|---|---|---|---|---|---|']
    for r in rows:
        mae = '-' if not math.isfinite(r['mae']) else f"{r['mae']:.1f}"
        lines.append(f"| {r['noise_deg']:+g} | {r['snr_db']:g} | {r['method']} | "
                     f"{pct(r['acc'])} | {pct(r['within_7_5'])} | {mae} | {pct(r['near'])} | "
                     f"{pct(r['coverage'])} | "
                     f"{r['n']} | {r['lead_active']} |")
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    """Parse the arguments, run and print the table."""
    parser = argparse.ArgumentParser(
        prog='binaural-ssl benchmark ssl-noise',
        description='Talkers at -90..+90 deg against a steady directional noise source.')
    parser.add_argument('--snr-db', type=float, nargs='+', default=[10.0, 5.0, 0.0])
    parser.add_argument('--noise-azimuths', type=float, nargs='+', default=[90.0, -45.0])
    parser.add_argument('--utterances', type=int, default=1, help='utterances per angle')
    parser.add_argument('--channel-snr-db', type=float, nargs='*', default=[3.0],
                        help='channel_snr_db values to compare with the baseline')
    parser.add_argument('--exclusion-deg', type=float, nargs='*', default=[15.0],
                        help="the head controller's noise_exclusion_deg values to compare")
    parser.add_argument('--rt60', type=float, default=0.3)
    parser.add_argument('--model', default=None)
    parser.add_argument('--seed', type=int, default=2018)
    args = parser.parse_args(argv)
    if not 1 <= args.utterances <= 20:
        raise ParameterError(f'--utterances must be between 1 and 20, got {args.utterances}')
    if any(abs(a) > 90.0 for a in args.noise_azimuths):
        raise ParameterError('--noise-azimuths must be within -90..+90 deg (frontal model)')
    started = time.perf_counter()
    rows, notes = run(snrs_db=args.snr_db, noise_azimuths_deg=args.noise_azimuths,
                      utterances=args.utterances, mask_db=args.channel_snr_db,
                      rt60_s=args.rt60, model_path=args.model, seed=args.seed,
                      exclusion_deg=args.exclusion_deg)
    print(f'SSL against a steady noise source: RT60 {args.rt60:g} s, talkers -90..+90 deg at '
          f'{TALKER_DISTANCE_M:g} m, noise at {NOISE_DISTANCE_M:g} m, {args.utterances} '
          f'utterance(s) per angle, seed {args.seed}')
    print(format_table(rows))
    for note in notes:
        print(f'note: {note}')
    print(f'wall time {time.perf_counter() - started:.0f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
