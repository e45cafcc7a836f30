"""
The physical bound of hearing better by turning: each ear's speech-band SNR against head yaw.

A talker stands at a fixed place in a room, 1.6 m from the head centre at world azimuth ``T``;
the head turns (yaw ``Y`` from -90 to +90 deg), so the talker sits ``T - Y`` off the nose (the
*offset*; REP 103, positive = left). Shipped utterances (several sentences and voices) are
rendered through the head in the room at every yaw (``sim.render.render_source``, the room
on) and heard against noise fields of one fixed level each (``--snr-db`` below the speech's
60 dB SPL):

- ``fan``: the head's cooling fan (``sim.noise.fan_noise``). It is made at the ears and turns
  with the head, so it is the same at every yaw and only the speech changes;
- ``external D``: a steady speech-shaped noise (an air conditioner, a TV) 2 m away at a fixed
  place in the room, D = 45, 90 or 135 deg to the talker's right (world azimuth ``T - D``);
- ``babble``: 8 talkers (other shipped utterances, looped) 2 m away every 45 deg around the
  room.

The speech and the noise are rendered apart, so each ear's SNR is measured, not estimated: per
one-third-octave band of 200-5000 Hz, the speech's mean power over the utterance's duration
(direct sound and room: reverberant speech counts as speech) over the noise's, clipped to
[-15, +15] dB as the SII does, weighted by the SII's band importance (``BAND_IMPORTANCE``) to
one figure per ear. The better ear is the ear with
the higher weighted SNR; the per-band better ear takes the higher ear in every band (an upper
bound for choosing the ear per band).

Printed per head and field: a table over the offset (talker at the first ``--talkers``
azimuth, 0 by default) and a summary: the best offset and what it buys over facing the talker,
and over the head still at yaw 0 with the talker at the other ``--talkers`` azimuths (the best
yaw -90..+90 for each), with 95 % bootstrap intervals over utterances (the best yaw picked
again in every resample); then the per-band gains. The simulator has one measured HRTF, the
MIT KEMAR: the three heads are the KEMAR in the rooms of their conditions (``HEADS``); a
folder of HRIRs or a ``.sofa`` file (``sim.head.load_head``) is a head of its own.
``--rt60 0`` puts every head in the free field, to see how much of the gain the room takes.
"""

import argparse
from dataclasses import dataclass, replace
import json
import math
from pathlib import Path
import time

from binaural_ssl.angles import wrap_deg
from binaural_ssl.errors import ParameterError
from binaural_ssl.lab import stats
from binaural_ssl.lab.benchmarks import one_line_errors
from binaural_ssl.lab.experiments.common import CONDITIONS
from binaural_ssl.lab.sim.room import RoomConfig
import numpy as np
import numpy.typing as npt
import scipy.signal

THIRD_OCTAVE_HZ = (160, 200, 250, 315, 400, 500, 630, 800, 1000, 1250, 1600, 2000, 2500, 3150,
                   4000, 5000, 6300, 8000)
SII_IMPORTANCE = (0.0083, 0.0095, 0.0150, 0.0289, 0.0440, 0.0578, 0.0653, 0.0711, 0.0818,
                  0.0844, 0.0882, 0.0898, 0.0868, 0.0844, 0.0771, 0.0527, 0.0364, 0.0185)
"""ANSI S3.5-1997 (R2007), Methods for Calculation of the Speech Intelligibility Index, Table 3:
the one-third-octave band-importance function of average speech (sums to 1)."""
SPEECH_BANDS = slice(1, 16)
BAND_CENTRES_HZ = np.array(THIRD_OCTAVE_HZ[SPEECH_BANDS], dtype=np.float64)
"""The bands used: centres 200-5000 Hz, edges a sixth of an octave either side."""
BAND_IMPORTANCE = np.array(SII_IMPORTANCE[SPEECH_BANDS]) / sum(SII_IMPORTANCE[SPEECH_BANDS])
"""The SII's importance of those 15 bands, scaled to sum to 1."""
SNR_CLIP_DB = 15.0
"""Band SNRs are clipped to +/- this (the SII's 30 dB range of speech)."""
RATE_HZ = 16000
SPEECH_DB_SPL = 60.0
TALKER_DISTANCE_M = 1.6
NOISE_DISTANCE_M = 2.0
EXTERNAL_DEG = (45.0, 90.0, 135.0)
BABBLE_AZIMUTHS_DEG = tuple(22.5 + 45.0 * k for k in range(8))
FIELDS = ('fan',) + tuple(f'external {d:g}' for d in EXTERNAL_DEG) + ('babble',)
FIELD_LABELS = {'fan': "the head's fan (at the ears)",
                'babble': f'babble, {len(BABBLE_AZIMUTHS_DEG)} talkers around the room'}
NOISE_LEAD_S = 0.5
"""Noise rendered before the measured stretch, so that the room's reverberation is built up."""
WELCH_FRAMES = 2048


@dataclass(frozen=True)
class HeadSpec:
    """A head to measure: a label, the HRTF (``sim.head.load_head``) and its room's RT60."""

    label: str
    hrtf: str
    rt60_s: float


HEADS = {
    'kemar': HeadSpec('KEMAR', 'kemar', 0.3),     # the virtual room's and the demo's room
    'icub': HeadSpec('iCub-like', 'kemar', CONDITIONS['icub'].rt60_s),
    'soundman': HeadSpec('Soundman-like', 'kemar', CONDITIONS['soundman'].rt60_s),
}


def head_spec(name: str, rt60_s: float | None = None) -> HeadSpec:
    """
    Return a named head of ``HEADS``, or a measured head (folder or .sofa) in RT60 0.3 s.

    ``rt60_s`` replaces its room's reverberation time (0 = the free field).
    """
    spec = HEADS.get(name) or HeadSpec(Path(name).stem, name, HEADS['kemar'].rt60_s)
    return spec if rt60_s is None else replace(spec, rt60_s=float(rt60_s))


def _room(spec: HeadSpec) -> str:
    return 'anechoic' if spec.rt60_s <= 0 else f'RT60 {spec.rt60_s:g} s'


@dataclass(frozen=True)
class Plan:
    """What a run measures: heads, yaws, talker places, utterances, noise length and level."""

    heads: tuple[str, ...] = tuple(HEADS)
    yaws_deg: tuple[float, ...] = tuple(np.arange(-90.0, 91.0, 15.0))
    talkers_deg: tuple[float, ...] = (0.0, 30.0, 60.0, 90.0)
    utterances: int = 12
    noise_s: float = 4.0
    snr_db: float = 0.0
    seed: int = 29
    rt60_s: float | None = None

    @property
    def noise_db_spl(self) -> float:
        """Return every noise field's level (dB SPL)."""
        return SPEECH_DB_SPL - self.snr_db


def band_powers(audio: npt.ArrayLike, *, sample_rate_hz: int = RATE_HZ
                ) -> npt.NDArray[np.float64]:
    """Return the mean power of ``(frames, 2)`` audio in every band, ``(2, bands)``."""
    audio = np.asarray(audio, dtype=np.float64)
    freqs, psd = scipy.signal.welch(audio, fs=sample_rate_hz, axis=0,
                                    nperseg=min(WELCH_FRAMES, audio.shape[0]))
    low, high = BAND_CENTRES_HZ * 2 ** (-1 / 6), BAND_CENTRES_HZ * 2 ** (1 / 6)
    inside = (freqs >= low[:, None]) & (freqs < high[:, None])        # (bands, bins)
    return (inside @ psd).T * (freqs[1] - freqs[0])


def band_snr_db(speech: npt.ArrayLike, noise: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Return the band SNRs (dB) of band powers, clipped to +/- ``SNR_CLIP_DB``."""
    ratio = np.asarray(speech, np.float64) / np.maximum(np.asarray(noise, np.float64), 1e-30)
    return np.clip(10.0 * np.log10(np.maximum(ratio, 1e-30)), -SNR_CLIP_DB, SNR_CLIP_DB)


def ear_figures(band_snr: npt.ArrayLike) -> dict[str, npt.NDArray[np.float64]]:
    """
    Return the weighted SNRs of clipped band SNRs ``(..., 2, bands)`` (ear 0 = left).

    Keys ``left``, ``right``, ``better`` (the ear with the higher weighted SNR) and
    ``band_better`` (the higher ear in every band), each of shape ``(...)``.
    """
    band_snr = np.asarray(band_snr, np.float64)
    weighted = band_snr @ BAND_IMPORTANCE
    return {'left': weighted[..., 0], 'right': weighted[..., 1],
            'better': weighted.max(axis=-1), 'band_better': band_snr.max(axis=-2)
            @ BAND_IMPORTANCE}


@dataclass(frozen=True)
class Material:
    """The talker's utterances, the babble's tracks and the external speech-shaped noise."""

    speech: tuple[npt.NDArray[np.float32], ...]
    voices: tuple[str, ...]
    babble: tuple[npt.NDArray[np.float32], ...]
    steady: npt.NDArray[np.float32]


def load_material(plan: Plan) -> Material:
    """Pick ``plan.utterances`` shipped utterances, voices in turn; the rest make the babble."""
    from binaural_ssl.lab.sim import tts
    from binaural_ssl.lab.sim.noise import speech_shaped_noise

    shipped = tts.shipped_utterances()
    if not 1 <= plan.utterances <= len(shipped):
        raise ParameterError(f'--utterances must be between 1 and {len(shipped)}, got '
                             f'{plan.utterances}')
    rank = [sum(u.voice == v.voice for u in shipped[:i]) for i, v in enumerate(shipped)]
    order = sorted(range(len(shipped)), key=lambda i: (rank[i], i))     # voices in turn
    audio = []
    for i in order:
        mono, rate = tts.load_utterance(shipped[i])
        if rate != RATE_HZ:
            raise ParameterError(f'{shipped[i].path}: shipped at {rate} Hz, not {RATE_HZ}')
        audio.append(np.asarray(mono, np.float32))
    talker, rest = audio[:plan.utterances], audio[plan.utterances:] or audio
    n = int(round((plan.noise_s + NOISE_LEAD_S) * RATE_HZ))
    k = len(BABBLE_AZIMUTHS_DEG)
    babble = tuple(np.resize(np.concatenate(rest[j::k] or [rest[j % len(rest)]]), n)
                   for j in range(k))
    steady = speech_shaped_noise(n, reference=np.concatenate(audio), sample_rate_hz=RATE_HZ,
                                 rng=np.random.default_rng(plan.seed))
    return Material(tuple(talker), tuple(shipped[i].voice for i in order[:plan.utterances]),
                    babble, steady)


def render_at(mono, *, head, room, world_deg: float, yaw_deg: float, distance_m: float,
              db_spl: float, seed: int) -> npt.NDArray[np.float32]:
    """Render a source standing at ``world_deg`` in the room for the head turned to a yaw."""
    from binaural_ssl.lab.sim.render import render_source

    return render_source(mono, source_rate_hz=RATE_HZ, azimuth_deg=float(wrap_deg(
        world_deg - yaw_deg)), head_yaw_deg=yaw_deg, head=head, room=room,
        distance_m=distance_m, speech_db_spl=db_spl, rng=np.random.default_rng(seed))


def noise_at_ears(field: str, *, head, room, talker_deg: float, yaw_deg: float,
                  material: Material, db_spl: float, seed: int) -> npt.NDArray[np.float64]:
    """Return a noise field at the ears, ``(frames, 2)``, after its lead-in."""
    from binaural_ssl.lab.sim.noise import fan_noise

    n = material.steady.size
    place = {'head': head, 'room': room, 'yaw_deg': yaw_deg, 'distance_m': NOISE_DISTANCE_M}
    if field == 'fan':
        ears = fan_noise(n, sample_rate_hz=RATE_HZ, level_db_spl=db_spl,
                         rng=np.random.default_rng(seed))
    elif field == 'babble':
        each = db_spl - 10.0 * math.log10(len(material.babble))
        ears = sum(render_at(track, world_deg=world, db_spl=each, seed=seed + k, **place)[:n]
                   for k, (track, world) in enumerate(zip(material.babble,
                                                          BABBLE_AZIMUTHS_DEG)))
    else:
        ears = render_at(material.steady, world_deg=talker_deg - float(field.split()[1]),
                         db_spl=db_spl, seed=seed, **place)
    return np.asarray(ears[int(NOISE_LEAD_S * RATE_HZ):n], np.float64)


def measure(plan: Plan, material: Material) -> dict:
    """
    Render every head, talker place, yaw, utterance and field; return the band figures.

    Returns ``{(head, field): {'band_snr': (talkers, yaws, utterances, 2, bands),
    'noise_db': (talkers, yaws, 2)}}``: clipped band SNRs (dB) and the noise's level at each
    ear over the bands (dB SPL). Every source keeps its seed (room tail, noise) at every yaw.
    """
    from binaural_ssl.lab.sim.head import load_head
    from binaural_ssl.lab.sim.levels import SPL_REFERENCE_DB

    shape = (len(plan.talkers_deg), len(plan.yaws_deg))
    results = {}
    for name in plan.heads:
        spec = head_spec(name, plan.rt60_s)
        head = load_head(spec.hrtf)
        room = RoomConfig(rt60_s=spec.rt60_s) if spec.rt60_s > 0 else None
        for field in FIELDS:
            results[name, field] = {
                'band_snr': np.zeros(shape + (len(material.speech), 2, BAND_CENTRES_HZ.size)),
                'noise_db': np.zeros(shape + (2,))}
        noise_cache = {}
        for t, talker in enumerate(plan.talkers_deg):
            for y, yaw in enumerate(plan.yaws_deg):
                speech = np.stack([band_powers(render_at(
                    mono, head=head, room=room, world_deg=talker, yaw_deg=yaw,
                    distance_m=TALKER_DISTANCE_M, db_spl=SPEECH_DB_SPL,
                    seed=plan.seed + 100 * t + u)[:mono.size])
                    for u, mono in enumerate(material.speech)])
                for f, field in enumerate(FIELDS):
                    key = (field, yaw, talker if field.startswith('external') else None)
                    if key not in noise_cache:
                        noise_cache[key] = band_powers(noise_at_ears(
                            field, head=head, room=room, talker_deg=talker, yaw_deg=yaw,
                            material=material, db_spl=plan.noise_db_spl,
                            seed=plan.seed + 1000 * (f + 1) + 100 * t))
                    noise = noise_cache[key]
                    cell = results[name, field]
                    cell['band_snr'][t, y] = band_snr_db(speech, noise[None])
                    cell['noise_db'][t, y] = SPL_REFERENCE_DB + 10 * np.log10(noise.sum(-1))
    return results


def _gain(better: npt.NDArray[np.float64], reference: int, picks: npt.NDArray[np.int64]
          ) -> tuple[float, int, npt.NDArray[np.float64]]:
    """
    Return the best yaw's gain over yaw ``reference``, the best yaw and bootstrap samples.

    ``better`` is ``(yaws, utterances)``; every resample of utterances picks its best yaw again.
    """
    mean = better.mean(axis=1)
    best = int(np.argmax(mean))
    resampled = better[:, picks].mean(axis=2)                  # (yaws, resamples)
    return float(mean[best] - mean[reference]), best, resampled.max(0) - resampled[reference]


def summarize(results: dict, plan: Plan) -> tuple[list[dict], list[dict]]:
    """
    Return ``(table, summary)``: the rows of the offset tables and the summary lines.

    ``table``: one row per head, field and yaw, the talker at the first azimuth; ``summary``:
    one per head and field (best offset, gains over facing and over yaw 0, band gains).
    """
    rng = np.random.default_rng(plan.seed)
    table, summary = [], []
    yaws = list(plan.yaws_deg)
    for (name, field), cell in results.items():
        figures = ear_figures(cell['band_snr'])                 # each (talkers, yaws, utts)
        better = figures['better']
        picks = rng.integers(0, better.shape[2], size=(stats.BOOTSTRAP, better.shape[2]))
        talker = plan.talkers_deg[0]
        for y, yaw in enumerate(yaws):
            low, high = stats.interval(better[0, y, picks].mean(axis=1))
            table.append({
                'head': name, 'field': field, 'talker_deg': talker, 'yaw_deg': yaw,
                'offset_deg': float(wrap_deg(talker - yaw)),
                'noise_left_db_spl': cell['noise_db'][0, y, 0],
                'noise_right_db_spl': cell['noise_db'][0, y, 1],
                **{f'{k}_db': float(v[0, y].mean()) for k, v in figures.items()},
                'better_ci_db': (low, high),
                'bands_better_db': cell['band_snr'][0, y].max(axis=-2).mean(axis=0).tolist()})
        facing = yaws.index(talker) if talker in yaws else int(np.argmin(np.abs(
            np.array(yaws) - talker)))
        gain, best, samples = _gain(better[0], facing, picks)
        band = cell['band_snr'][0].max(axis=-2).mean(axis=1)    # (yaws, bands)
        spec = head_spec(name, plan.rt60_s)
        row = {'head': name, 'label': spec.label, 'hrtf': spec.hrtf, 'room': _room(spec),
               'field': field, 'talker_deg': talker,
               'best_offset_deg': float(wrap_deg(talker - yaws[best])),
               'better_facing_db': float(better[0, facing].mean()),
               'better_best_db': float(better[0, best].mean()),
               'gain_over_facing_db': (gain, *stats.interval(samples)),
               'band_gain_db': (band[best] - band[facing]).tolist(), 'still': []}
        if 0.0 in yaws and len(plan.talkers_deg) > 1:
            gains = [_gain(better[t], yaws.index(0.0), picks)
                     for t in range(1, len(plan.talkers_deg))]
            row['still'] = [{'talker_deg': plan.talkers_deg[t + 1], 'best_yaw_deg': yaws[b],
                             'gain_db': g} for t, (g, b, _) in enumerate(gains)]
            pooled = np.mean([s for _, _, s in gains], axis=0)
            row['gain_over_still_db'] = (float(np.mean([g for g, _, _ in gains])),
                                         *stats.interval(pooled))
        summary.append(row)
    return table, summary


def _label(field: str) -> str:
    if field in FIELD_LABELS:
        return FIELD_LABELS[field]
    return f'steady speech-shaped noise {field.split()[1]} deg right of the talker, 2 m'


def _db(value: float) -> str:
    return f'{value:+5.1f}'


def print_report(table: list[dict], summary: list[dict]) -> None:
    """Print the offset tables, the summary lines and the per-band gains."""
    for row in summary:
        print(f'\n## {row["label"]} ({row["hrtf"]} HRTF, {row["room"]}), '
              f'{_label(row["field"])}; talker at {row["talker_deg"]:g} deg (offset = talker '
              '- yaw)')
        print(' offset   yaw  noise L  noise R   SNR L  SNR R  better ear [95 %]     '
              'band-better')
        for r in table:
            if (r['head'], r['field']) == (row['head'], row['field']):
                low, high = r['better_ci_db']
                print(f'{r["offset_deg"]:+7.0f} {r["yaw_deg"]:+5.0f} {r["noise_left_db_spl"]:8.1f}'
                      f' {r["noise_right_db_spl"]:8.1f}   {_db(r["left_db"])}  '
                      f'{_db(r["right_db"])}  {_db(r["better_db"])} [{_db(low)} {_db(high)}]'
                      f'   {_db(r["band_better_db"])}')
    print('\n## Summary: what the best yaw buys (better-ear weighted SNR, dB; [95 % bootstrap '
          'over utterances, best yaw re-picked])')
    for row in summary:
        gain, low, high = row['gain_over_facing_db']
        line = (f'{row["label"]:<13} {row["field"]:<13} best offset '
                f'{row["best_offset_deg"]:+4.0f}: {_db(row["better_best_db"])} vs '
                f'{_db(row["better_facing_db"])} facing, '
                f'{_db(gain)} [{_db(low)} {_db(high)}]')
        if row['still']:
            gain, low, high = row['gain_over_still_db']
            each = ', '.join(f'{s["talker_deg"]:+.0f}: yaw {s["best_yaw_deg"]:+.0f} '
                             f'{_db(s["gain_db"])}' for s in row['still'])
            line += f'; over still at yaw 0 {_db(gain)} [{_db(low)} {_db(high)}] ({each})'
        print(line)
    print('\n## Per band: better-ear band SNR at the best offset minus facing (dB, clipped)')
    print(f'{"":<27}' + ''.join(f'{c:>6g}' for c in BAND_CENTRES_HZ))
    for row in summary:
        print(f'{row["label"]:<13} {row["field"]:<13}'
              + ''.join(f'{g:+6.1f}' for g in row['band_gain_db']))


def parse_args(argv) -> tuple[Plan, argparse.Namespace]:
    """Parse the options into a ``Plan``."""
    parser = argparse.ArgumentParser(prog='binaural-ssl benchmark ear-snr', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--quick', action='store_true',
                        help='6 utterances, yaw every 30 deg, talkers at 0 and 60 deg, 2 s of '
                             'noise (default: 12 utterances, every 15 deg, 0/30/60/90, 4 s)')
    parser.add_argument('--heads', nargs='+', default=list(HEADS),
                        help=f'{", ".join(HEADS)} or a folder of HRIRs / a .sofa file')
    parser.add_argument('--yaw-step', type=float, default=None, help='yaw step (deg)')
    parser.add_argument('--talkers', type=float, nargs='+', default=None,
                        help='talker world azimuths (deg); the first makes the offset table')
    parser.add_argument('--utterances', type=int, default=None)
    parser.add_argument('--noise-s', type=float, default=None, help='noise measured (s)')
    parser.add_argument('--snr-db', type=float, default=0.0,
                        help='speech (60 dB SPL) over every noise field, at the head (dB)')
    parser.add_argument('--rt60', type=float, default=None,
                        help="every head's room RT60 (s) instead of its own; 0 = anechoic")
    parser.add_argument('--seed', type=int, default=29)
    parser.add_argument('--json', type=Path, default=None, help='write the figures here')
    args = parser.parse_args(argv)
    step = args.yaw_step or (30.0 if args.quick else 15.0)
    if not (0 < step <= 90 and math.isclose(90.0 / step, round(90.0 / step))):
        raise ParameterError(f'--yaw-step must divide 90 deg, got {step:g}')
    talkers = tuple(args.talkers or ((0.0, 60.0) if args.quick else Plan.talkers_deg))
    if any(abs(t) > 90 for t in talkers):
        raise ParameterError(f'--talkers must be within +/-90 deg, got {talkers}')
    noise_s = args.noise_s or (2.0 if args.quick else Plan.noise_s)
    if not 0.2 <= noise_s <= 60:
        raise ParameterError(f'--noise-s must be between 0.2 and 60 s, got {noise_s:g}')
    if not -30 <= args.snr_db <= 30:
        raise ParameterError(f'--snr-db must be between -30 and 30 dB, got {args.snr_db:g}')
    plan = Plan(tuple(args.heads), tuple(float(y) for y in np.arange(-90.0, 90.0 + 1e-6, step)),
                talkers, args.utterances or (6 if args.quick else Plan.utterances), noise_s,
                float(args.snr_db), args.seed, args.rt60)
    if plan.rt60_s:
        RoomConfig(rt60_s=plan.rt60_s)          # its own range check
    return plan, args


@one_line_errors('binaural-ssl benchmark ear-snr')
def main(argv: list[str] | None = None) -> int:
    """Measure, print the tables and the summary, write ``--json``; return 0."""
    from binaural_ssl.lab.sim.head import load_head

    plan, args = parse_args(argv)
    started = time.monotonic()
    for name in plan.heads:
        load_head(head_spec(name).hrtf)         # a head that cannot load fails first
    material = load_material(plan)
    print(f'# benchmark ear-snr: {len(material.speech)} shipped utterances '
          f'({len(set(material.voices))} voices), speech {SPEECH_DB_SPL:g} dB SPL at '
          f'{TALKER_DISTANCE_M:g} m; every noise field {plan.noise_db_spl:g} dB SPL (the fan at '
          f'the ears, the others at the head centre, head absent); yaw '
          f'{plan.yaws_deg[0]:+g}..{plan.yaws_deg[-1]:+g} every '
          f'{plan.yaws_deg[1] - plan.yaws_deg[0]:g} deg, talkers at '
          f'{", ".join(f"{t:g}" for t in plan.talkers_deg)} deg; {plan.noise_s:g} s of noise; '
          'SII bands 200-5000 Hz, band SNR clipped to +/-15 dB', flush=True)
    size = ' x '.join(f'{v:g}' for v in RoomConfig().size_m)
    specs = {name: head_spec(name, plan.rt60_s) for name in plan.heads}
    print('# heads: ' + '; '.join(f'{name} = {s.label}: the {s.hrtf} HRTF, {_room(s)}'
                                  for name, s in specs.items())
          + (f' (room {size} m)' if any(s.rt60_s > 0 for s in specs.values()) else ''))
    results = measure(plan, material)
    table, summary = summarize(results, plan)
    print_report(table, summary)
    wall = time.monotonic() - started
    print(f'\nwall time {wall:.0f} s')
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({
            'plan': {**plan.__dict__, 'noise_db_spl': plan.noise_db_spl},
            'bands_hz': BAND_CENTRES_HZ.tolist(), 'band_importance': BAND_IMPORTANCE.tolist(),
            'voices': material.voices, 'table': table, 'summary': summary, 'wall_s': wall},
            indent=1), encoding='utf-8')
        print(f'wrote {args.json}')
    return 0
