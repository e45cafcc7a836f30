"""
``binaural-ssl train``: build a training set and fit the IC weights and the MLP.

Without ``--manifest`` the simulator renders the training set (the default recipe reproduces
the shipped KEMAR model from its seed); with ``--manifest`` a folder of the lab's own stereo
recordings at known azimuths is used (CSV ``file,azimuth_deg`` or a JSON list). The model is
written as NAME.json + NAME.npz.
"""

import argparse
import json
import sys
import time


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Declare the command's options."""
    parser.add_argument('--out', default='out/ssl_model.json',
                        help='model file to write (.json; the .npz goes beside it)')
    parser.add_argument('--manifest', default=None,
                        help='train on recordings: manifest (CSV or JSON) of file, azimuth_deg')
    parser.add_argument('--sample-rate', type=int, default=16000, help='model sample rate (Hz)')
    parser.add_argument('--head', default='kemar', help='simulator head: kemar or a path')
    parser.add_argument('--interaural-distance-m', type=float, default=0.18,
                        help='with --manifest: the distance between the ears (m)')
    parser.add_argument('--full-circle', action='store_true',
                        help='train angles over 360 deg (tells front from back)')
    parser.add_argument('--seed', type=int, default=2018, help='seed of every random choice')
    parser.add_argument('--epochs', type=int, default=None, help='MLP epochs')
    parser.add_argument('--quick', action='store_true',
                        help='a small recipe (a few minutes): for trying things out')
    parser.add_argument('--device', default='cpu', help="'cpu' (default) or 'cuda'")
    parser.add_argument('--evaluate-model', default=None, metavar='MODEL',
                        help='only evaluate an existing model on held-out speech and print '
                             'the figures as JSON (no training)')
    parser.add_argument('--eval-utterances', type=int, default=2,
                        help='held-out utterances per angle and condition for evaluation')
    parser.add_argument('--eval-angles', default=None,
                        help='comma-separated azimuths (deg) to evaluate at; default: the '
                             "model's trained angles")
    parser.add_argument('--eval-tracking', action='store_true',
                        help='evaluate with the Bayesian tracking filter on')
    parser.add_argument('--evaluate', action='store_true',
                        help='afterwards, measure the model on held-out speech (eval voices '
                             'and sentences) at its angles and store the figures')


def _progress(text: str) -> None:
    print(f'[train] {text}', file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    """Train and write the model."""
    from dataclasses import replace

    from binaural_ssl.errors import ParameterError
    from binaural_ssl.localization import load_model, LocalizerConfig
    from binaural_ssl.localization.mlp import resolve_device
    from binaural_ssl.localization.training import (
        fit_model, manifest_dataset, quick_evaluation, simulated_dataset, TrainingRecipe)

    resolve_device(args.device)
    angles = None
    if args.eval_angles:
        try:
            angles = [float(a) for a in args.eval_angles.split(',')]
        except ValueError:
            raise ParameterError(f'--eval-angles must be comma-separated numbers, got '
                                 f'{args.eval_angles!r}') from None
    if args.evaluate_model:
        model = load_model(args.evaluate_model)
        config = LocalizerConfig(sample_rate_hz=model.sample_rate_hz,
                                 tracking=args.eval_tracking)
        figures = quick_evaluation(model, utterances_per_angle=args.eval_utterances,
                                   angles_deg=angles, config=config, progress=_progress)
        print(json.dumps(figures, indent=1))
        return 0
    started = time.monotonic()
    recipe = TrainingRecipe(sample_rate_hz=args.sample_rate, head=args.head,
                            full_circle=args.full_circle, seed=args.seed)
    if args.quick:
        recipe = replace(recipe, bursts_per_angle=1, utterances_per_angle=1,
                         off_grid_per_condition=10, epochs=40)
    if args.epochs is not None:
        recipe = replace(recipe, epochs=args.epochs)
    if args.manifest:
        data = manifest_dataset(args.manifest, sample_rate_hz=args.sample_rate,
                                interaural_distance_m=args.interaural_distance_m,
                                window_s=recipe.window_s, hop_s=recipe.hop_s,
                                progress=_progress)
        meta = {'source': 'recordings', 'seed': args.seed}
    else:
        data = simulated_dataset(recipe, progress=_progress)
        meta = {'source': 'simulator', 'recipe': recipe.to_dict(), 'seed': args.seed}
    _progress(f'data set: {len(data.targets)} windows in {time.monotonic() - started:.0f} s')
    model = fit_model(data, epochs=recipe.epochs, seed=args.seed, device=args.device,
                      metadata=meta, progress=_progress)
    elapsed = time.monotonic() - started
    model.metadata['training_time_s'] = round(elapsed, 1)
    if args.evaluate:
        model.metadata['evaluation'] = quick_evaluation(
            model, utterances_per_angle=args.eval_utterances, angles_deg=angles,
            progress=_progress)
    json_path, npz_path = model.save(args.out)
    _progress(f'wrote {json_path} and {npz_path.name} (trained in {elapsed:.0f} s)')
    return 0
