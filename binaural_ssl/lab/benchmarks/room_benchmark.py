"""
The unseen-room benchmark: the Localizer in rooms drawn from a region no training recipe renders.

Usage: ``binaural-ssl benchmark rooms [--quick | --full] [--rooms N] [--model PATH]``;
``--compare BEFORE AFTER`` prints after minus before of two runs on the same rooms.

``N`` rooms are drawn with ``--seed`` from ``UNSEEN_REGION``: long, narrow shoeboxes (length
over width at least ``UNSEEN_MIN_ASPECT``). Every training recipe renders rooms no longer than
``binaural_ssl.lab.recipe.TRAINING_MAX_ASPECT`` times their width (the default
recipe one 6 x 5 x 3 m box, the lab-variety options boxes of aspect at most 1.6), so the two
regions are disjoint by room shape; RT60, head position, talker distance and fan level are
drawn within each room as well (continuous draws the default recipe never renders: it uses
four RT60s, one talker distance and one fan level). In every room the same held-out talkers
(voices and sentences the model was not trained on) are rendered at the 13 paper angles and
at off-grid frontal angles, once Soundman-like (no ego noise, speech 60 dB SPL) and once
iCub-like (the room's fan level, speech 80 dB SPL), and scored as ``benchmark ssl`` scores
them (``ssl_benchmark.score_rows``: bin accuracy on the 13 angles, MAE within 40 deg), with the
Localizer's default configuration without tracking ("bio (MLP)"). Intervals: 95 % bootstrap,
every utterance's windows resampled together; pooled over the rooms it is two-stage (rooms
drawn with replacement, then utterances within each drawn room: ``stats.cluster_picks``), so
it covers the draw of the rooms, which a second seed's rooms showed to dominate.
"""

import argparse
import csv
from dataclasses import dataclass, replace
import math
from pathlib import Path
import sys

from binaural_ssl.angles import PAPER_AZIMUTHS_DEG
from binaural_ssl.errors import DataFormatError, ParameterError
from binaural_ssl.lab.benchmarks.ssl_benchmark import (
    _localizer_runner, evaluation_material, LEAD_S, OFF_GRID_FULL_DEG, OFF_GRID_QUICK_DEG,
    score_rows, speech_windows)
from binaural_ssl.lab.experiments.common import (
    is_true, model_training_material, OUT_DIR, Progress, write_csv, write_json)
from binaural_ssl.lab.stats import cluster_picks, interval
import numpy as np

UNSEEN_MIN_ASPECT = 1.8
"""Held-out rooms are at least this many times longer than wide (training: at most 1.6)."""
UNSEEN_REGION = {
    'length_m': (7.0, 10.0), 'height_m': (2.6, 3.6), 'rt60_s': (0.3, 0.8),
    'distance_m': (0.7, 2.2), 'fan_db_spl': (56.0, 64.0)}
"""Ranges the unseen rooms are drawn from (uniform); the width follows from the aspect."""
TARGETS = {'icub': {'acc_grid': 0.95, 'mae_40': 2.0}, 'soundman': {'acc_grid': 0.98}}
"""The issue's targets in unseen rooms (bin accuracy fraction, MAE within 40 deg)."""
HEADS = {'soundman': ('Soundman-like', 60.0), 'icub': ('iCub-like', 80.0)}
"""Condition name: (label, speech dB SPL); iCub-like adds the room's fan."""


@dataclass(frozen=True)
class UnseenRoom:
    """One drawn room: its box, reverberation, head pose, talker distance and fan level."""

    size_m: tuple[float, float, float]
    rt60_s: float
    head_position_m: tuple[float, float, float]
    distance_m: float
    fan_db_spl: float

    def room(self):
        """Return the simulator's ``RoomConfig``."""
        from binaural_ssl.lab.sim.room import RoomConfig

        return RoomConfig(rt60_s=self.rt60_s, size_m=self.size_m,
                          head_position_m=self.head_position_m)


def draw_rooms(n: int, *, seed: int) -> list[UnseenRoom]:
    """
    Draw ``n`` rooms from ``UNSEEN_REGION`` (aspect ``UNSEEN_MIN_ASPECT``..2.6).

    The head faces the long axis (yaw 0); it is placed uniformly where every frontal talker
    (-90..90 deg at the room's distance) stays 0.3 m from the walls.
    """
    if not 1 <= n <= 100:
        raise ParameterError(f'the number of rooms must be between 1 and 100, got {n}')
    region = UNSEEN_REGION
    rng = np.random.default_rng(seed)
    rooms = []
    for _ in range(n):
        length = float(rng.uniform(*region['length_m']))
        width = length / float(rng.uniform(UNSEEN_MIN_ASPECT, 2.6))
        height = float(rng.uniform(*region['height_m']))
        distance = float(rng.uniform(region['distance_m'][0],
                                     min(region['distance_m'][1], width / 2.0 - 0.3)))
        x = float(rng.uniform(0.5, length - distance - 0.3))
        y = float(rng.uniform(distance + 0.3, width - distance - 0.3))
        rooms.append(UnseenRoom(
            size_m=(round(length, 2), round(width, 2), round(height, 2)),
            rt60_s=round(float(rng.uniform(*region['rt60_s'])), 2),
            head_position_m=(round(x, 2), round(y, 2), round(min(1.2, height - 0.3), 2)),
            distance_m=round(distance, 2),
            fan_db_spl=round(float(rng.uniform(*region['fan_db_spl'])), 1)))
    return rooms


def _unit_sums(rows: list[dict]) -> tuple[list[tuple], np.ndarray]:
    """
    Return the units ``(room, trial)`` and, per unit, the sums the pooled figures divide.

    Columns: windows in their bin and windows at the 13 angles (bin accuracy), summed error
    and windows with an estimate within 40 deg (MAE); ``score_rows`` scores each unit.
    """
    by_unit: dict[tuple, list[dict]] = {}
    for r in rows:
        by_unit.setdefault((r['room'], r['trial']), []).append(r)
    units = sorted(by_unit)
    sums = np.zeros((len(units), 4))
    for i, unit in enumerate(units):
        scores = score_rows(by_unit[unit])
        n_grid = sum(r['kind'] == 'grid' for r in by_unit[unit])
        n_40 = sum(r['kind'] != 'rear' and abs(r['truth_deg']) <= 40.0
                   and math.isfinite(r['estimate_deg']) for r in by_unit[unit])
        sums[i] = (scores['acc_grid'] * n_grid if n_grid else 0.0, n_grid,
                   scores['mae_40'] * n_40 if n_40 else 0.0, n_40)
    return units, sums


def _resampled(sums: np.ndarray, picks: list) -> np.ndarray:
    """Return ``(resamples, 2)``: bin accuracy and MAE within 40 deg of each pick of units."""
    totals = np.array([sums[pick].sum(axis=0) for pick in picks])
    with np.errstate(invalid='ignore', divide='ignore'):
        return np.stack([totals[:, 0] / totals[:, 1], totals[:, 2] / totals[:, 3]], axis=1)


def _figures(rows: list[dict], rng: np.random.Generator) -> dict:
    """Return bin accuracy and MAE within 40 deg, 95 % intervals over rooms and utterances."""
    point = score_rows(rows)
    units, sums = _unit_sums(rows)
    samples = _resampled(sums, cluster_picks([u[0] for u in units], rng))
    return {'acc_grid': point['acc_grid'], 'acc_ci': interval(samples[:, 0]),
            'mae_40': point['mae_40'], 'mae_ci': interval(samples[:, 1]),
            'n_grid': sum(r['kind'] == 'grid' for r in rows)}


def compare(before: list[dict], after: list[dict], rng: np.random.Generator) -> dict:
    """
    Return, per condition, after minus before with paired two-stage 95 % intervals.

    Both runs must have heard the same rooms and utterances (the same ``--seed`` and mode):
    each resample picks the same rooms and utterances from both.
    """
    out = {}
    for name in HEADS:
        a = [r for r in before if r['condition'] == name]
        b = [r for r in after if r['condition'] == name]
        heard = {(r['room'], r['trial'], r['truth_deg'], r['voice']) for r in a}
        if not a or heard != {(r['room'], r['trial'], r['truth_deg'], r['voice']) for r in b}:
            raise DataFormatError(f'{HEADS[name][0]}: the two runs did not hear the same rooms '
                                  'and utterances (run both with the same --seed and mode)')
        units, sums_a = _unit_sums(a)
        _, sums_b = _unit_sums(b)
        picks = cluster_picks([u[0] for u in units], rng)
        diff = _resampled(sums_b, picks) - _resampled(sums_a, picks)
        point_a, point_b = score_rows(a), score_rows(b)
        out[name] = {'acc_grid': point_b['acc_grid'] - point_a['acc_grid'],
                     'acc_ci': interval(diff[:, 0]),
                     'mae_40': point_b['mae_40'] - point_a['mae_40'],
                     'mae_ci': interval(diff[:, 1])}
    return out


def read_windows(folder: Path) -> list[dict]:
    """Read the ``windows.csv`` a run wrote into ``folder``; a bad file is a one-line error."""
    path = Path(folder) / 'windows.csv'
    try:
        with path.open(newline='') as handle:
            rows = list(csv.DictReader(handle))
        for r in rows:
            r['room'], r['trial'] = int(r['room']), int(r['trial'])
            r['truth_deg'] = float(r['truth_deg'])
            r['estimate_deg'] = float(r['estimate_deg'] or 'nan')
            r['flagged'] = is_true(r['flagged'])
    except (OSError, KeyError, ValueError) as exc:
        raise DataFormatError(f'{path}: not the windows.csv of a rooms benchmark ({exc})') \
            from None
    return rows


def format_comparison(result: dict) -> str:
    """Render after minus before per condition, with whether the interval excludes 0."""
    lines = []
    for name, d in result.items():
        acc = (f"{100 * d['acc_grid']:+.1f} points [{100 * d['acc_ci'][0]:+.1f}, "
               f"{100 * d['acc_ci'][1]:+.1f}]")
        mae = f"{d['mae_40']:+.2f} deg [{d['mae_ci'][0]:+.2f}, {d['mae_ci'][1]:+.2f}]"
        verdicts = ['beyond the interval' if not ci[0] <= 0.0 <= ci[1] else 'within noise'
                    for ci in (d['acc_ci'], d['mae_ci'])]
        lines.append(f'- {HEADS[name][0]}: bin accuracy {acc} ({verdicts[0]}), '
                     f'MAE <= 40 deg {mae} ({verdicts[1]})')
    return '\n'.join(lines)


def run_benchmark(*, rooms: list[UnseenRoom], model_path: str | None, utterances: int,
                  off_grid_deg: tuple, seed: int, out_dir: Path) -> dict:
    """Render every room in both conditions, localize, score; return and write the result."""
    import torch

    from binaural_ssl.lab.sim.head import load_head
    from binaural_ssl.lab.sim.render import render_source
    from binaural_ssl.localization import Localizer

    torch.set_num_threads(1)
    notes: list[str] = []
    base = Localizer.from_file(model_path)
    localizer = Localizer.from_file(model_path, config=replace(base.config, tracking=False))
    run = _localizer_runner(localizer)
    meta = getattr(base.model, 'metadata', None)
    exclude_voices, exclude_sentences = model_training_material(meta)
    head = load_head(str(meta.get('head') or 'kemar') if isinstance(meta, dict) else 'kemar')
    rate = localizer.sample_rate_hz
    window_frames = int(round(localizer.config.window_s * rate))
    hop_frames = int(round(localizer.config.hop_s * rate))
    angles = ([('grid', float(a)) for a in PAPER_AZIMUTHS_DEG]
              + [('offgrid', float(a)) for a in off_grid_deg])
    material = evaluation_material(
        len(angles) * utterances, exclude_voices=exclude_voices,
        exclude_sentences=exclude_sentences, rng=np.random.default_rng(seed), notes=notes)
    progress = Progress(len(rooms) * len(HEADS) * len(angles) * utterances, 'benchmark rooms')
    rows: dict[str, list[dict]] = {name: [] for name in HEADS}
    for r_index, spec in enumerate(rooms):
        room = spec.room()
        for name, (_, speech_db) in HEADS.items():
            fan = spec.fan_db_spl if name == 'icub' else None
            for t_index, (kind, azimuth) in enumerate(
                    (k, a) for k, a in angles for _ in range(utterances)):
                _, voice, mono, src_rate = material[t_index % len(material)]
                mono = np.concatenate([np.zeros(int(LEAD_S * src_rate), np.float32),
                                       np.asarray(mono, np.float32)])
                audio = render_source(
                    mono, source_rate_hz=src_rate, azimuth_deg=azimuth, sample_rate_hz=rate,
                    head=head, room=room, distance_m=spec.distance_m, speech_db_spl=speech_db,
                    ego_noise_db_spl=fan,
                    rng=np.random.default_rng([seed, r_index, t_index]))
                estimates = run(audio)
                marks = speech_windows(mono, source_rate_hz=src_rate, sample_rate_hz=rate,
                                       n_frames=audio.shape[0], window_frames=window_frames,
                                       hop_frames=hop_frames)
                for end, is_speech in marks.items():
                    if is_speech:
                        az, active, flagged = estimates.get(end, (math.nan, False, False))
                        rows[name].append({
                            'condition': name, 'room': r_index, 'trial': t_index,
                            'kind': kind, 'truth_deg': azimuth, 'voice': voice,
                            'estimate_deg': az if active else math.nan, 'flagged': flagged})
                progress.step(f'room {r_index + 1} {name} {azimuth:+.0f} deg')
    rng = np.random.default_rng(seed)
    per_room, pooled = [], {}
    for name in HEADS:
        pooled[name] = _figures(rows[name], rng)
        for r_index, spec in enumerate(rooms):
            figures = _figures([r for r in rows[name] if r['room'] == r_index], rng)
            per_room.append({'room': r_index + 1, 'condition': name, **spec.__dict__,
                             **figures})
    out_dir.mkdir(parents=True, exist_ok=True)
    write_csv(out_dir / 'windows.csv', [r for name in HEADS for r in rows[name]])
    result = {'rooms': [spec.__dict__ for spec in rooms], 'per_room': per_room,
              'pooled': pooled, 'utterances_per_angle': utterances,
              'off_grid_deg': list(off_grid_deg), 'notes': notes}
    write_json(out_dir / 'summary.json', result)
    return result


def format_table(result: dict) -> str:
    """Render the per-room table and the pooled figures against the targets (Markdown)."""
    def pct(x, ci):
        return f'{100 * x:.1f} [{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]'

    def deg(x, ci):
        return f'{x:.2f} [{ci[0]:.2f}, {ci[1]:.2f}]' if math.isfinite(x) else '-'

    lines = ['| room | size m | RT60 s | head at m | distance m | fan dB SPL | condition | '
             'bin acc 13 angles % [95 %] | MAE <= 40 deg [95 %] |',
             '|---|---|---|---|---|---|---|---|---|']
    for s in result['per_room']:
        size = ' x '.join(f'{v:g}' for v in s['size_m'])
        head = ', '.join(f'{v:g}' for v in s['head_position_m'])
        fan = f"{s['fan_db_spl']:g}" if s['condition'] == 'icub' else '-'
        lines.append(f"| {s['room']} | {size} | {s['rt60_s']:g} | {head} | "
                     f"{s['distance_m']:g} | {fan} | {HEADS[s['condition']][0]} | "
                     f"{pct(s['acc_grid'], s['acc_ci'])} | {deg(s['mae_40'], s['mae_ci'])} |")
    lines += ['', 'Pooled over the rooms, against the targets:']
    for name, figures in result['pooled'].items():
        parts = [f"bin accuracy {pct(figures['acc_grid'], figures['acc_ci'])} % "
                 f"({figures['n_grid']} windows)",
                 f"MAE <= 40 deg {deg(figures['mae_40'], figures['mae_ci'])} deg"]
        verdicts = []
        for key, target in TARGETS[name].items():
            if key == 'acc_grid':
                met, text = figures[key] >= target, f'>= {100 * target:g} %'
            else:
                met, text = figures[key] <= target, f'MAE <= {target:g} deg'
            verdicts.append(f'{text}: ' + ('met' if met else 'MISSED'))
        lines.append(f"- {HEADS[name][0]}: {', '.join(parts)}; target {'; '.join(verdicts)}")
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    """Parse the arguments, run the benchmark and print the tables."""
    parser = argparse.ArgumentParser(
        prog='binaural-ssl benchmark rooms',
        description='The Localizer in rooms drawn from a region no training recipe renders.')
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument('--quick', action='store_true', default=True,
                      help='4 rooms, 13 + 7 off-grid angles, 1 utterance each (default)')
    mode.add_argument('--full', action='store_true',
                      help='16 rooms, 13 + 13 off-grid angles, 2 utterances each')
    parser.add_argument('--rooms', type=int, default=None, help='number of rooms drawn')
    parser.add_argument('--utterances', type=int, default=None, help='utterances per angle')
    parser.add_argument('--model', default=None, help='SSL model file (default: shipped)')
    parser.add_argument('--seed', type=int, default=2018,
                        help='seed of the room draw, the material and every rendering')
    parser.add_argument('--out', type=Path, default=None,
                        help='output folder (default out/benchmarks/rooms/<mode>)')
    parser.add_argument('--compare', type=Path, nargs=2, metavar=('BEFORE', 'AFTER'),
                        help='no run: after minus before from two output folders of the same '
                             'rooms (e.g. two --model runs), paired intervals')
    args = parser.parse_args(argv)
    if args.compare:
        print(format_comparison(compare(read_windows(args.compare[0]),
                                        read_windows(args.compare[1]),
                                        np.random.default_rng(args.seed))))
        return 0
    quick = not args.full
    n_rooms = args.rooms or (4 if quick else 16)
    utterances = args.utterances or (1 if quick else 2)
    if not 1 <= utterances <= 20:
        raise ParameterError(f'--utterances must be between 1 and 20, got {utterances}')
    rooms = draw_rooms(n_rooms, seed=args.seed)
    out_dir = args.out or OUT_DIR / 'benchmarks' / 'rooms' / ('quick' if quick else 'full')
    result = run_benchmark(rooms=rooms, model_path=args.model, utterances=utterances,
                           off_grid_deg=OFF_GRID_QUICK_DEG if quick else OFF_GRID_FULL_DEG,
                           seed=args.seed, out_dir=out_dir)
    print(f'Unseen-room benchmark ({"quick" if quick else "full"} mode): {n_rooms} rooms '
          f'(seed {args.seed}), {utterances} utterance(s) per angle')
    print(format_table(result))
    for note in result['notes']:
        print(f'note: {note}')
    print(f'wrote {out_dir}/windows.csv, summary.json')
    return 0


if __name__ == '__main__':
    sys.exit(main())
