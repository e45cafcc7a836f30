"""
``binaural-ssl train``: build a training set and fit the IC weights and the MLP.

Without ``--manifest`` the simulator renders the training set (the default recipe reproduces
the shipped KEMAR model from its seed); with ``--manifest`` a folder of the lab's own stereo
recordings at known azimuths is used (CSV ``file,azimuth_deg`` or a JSON list): recordings
between the trained angles give the model its regression head, as the simulated set's do.
The model is written as NAME.json + NAME.npz. The recordings path needs none of the lab's
packages: the simulator is imported only to render or to evaluate.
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
    parser.add_argument('--angle-step-deg', type=float, default=None, metavar='DEG',
                        help='spacing of the trained angles (default 15, as in the paper); with '
                             '--manifest the recorded azimuths on its multiples are trained '
                             'angles and recordings between them train the regression head')
    parser.add_argument('--regression-span-deg', type=float, default=None, metavar='DEG',
                        help='train the regression head on sources within DEG of the nose, '
                             '10..90 (default 60); 0: no head')
    parser.add_argument('--full-circle', action='store_true',
                        help='train angles over 360 deg (tells front from back)')
    parser.add_argument('--seed', type=int, default=2018, help='seed of every random choice')
    parser.add_argument('--epochs', type=int, default=None, help='MLP epochs')
    poses = parser.add_argument_group(
        'head poses in training rooms',
        'each room condition is also rendered with the head turned and moved in the room '
        '(defaults: the shipped recipe)')
    poses.add_argument('--room-poses-per-angle', type=int, default=None, metavar='N',
                       help='renders (poses) per trained angle in a room, 1..20 (default 4)')
    poses.add_argument('--room-yaw-range-deg', type=float, default=None, metavar='DEG',
                       help='random head yaw uniform in +-DEG, 0..180 (default 90; 0: none)')
    poses.add_argument('--room-position-jitter-m', type=float, default=None, metavar='M',
                       help='random head position within +-M of the default, 0..3 '
                            '(default 0.5)')
    poses.add_argument('--room-default-pose-fraction', type=float, default=None,
                       metavar='P', help='probability 0..1 that a posed render keeps the '
                                         'default pose (default 0)')
    poses.add_argument('--room-size-jitter', type=float, default=None, metavar='F',
                       help='posed renders also scale the room length and width by 1 +- F, '
                            '0..0.5 (default 0: the default box only)')
    poses.add_argument('--room-keep-default-pose', action=argparse.BooleanOptionalAction,
                       default=None, help='also render each room entirely at the default '
                                          'pose (default: yes)')
    parser.add_argument('--quick', action='store_true',
                        help='a small recipe (a few minutes): for trying things out')
    parser.add_argument('--device', default='cpu', help="'cpu' (default) or 'cuda'")
    parser.add_argument('--evaluate-model', default=None, metavar='MODEL',
                        help='only evaluate an existing model on held-out speech and print '
                             'the figures as JSON (no training)')
    parser.add_argument('--eval-manifest', default=None, metavar='HELD_OUT.csv',
                        help='evaluate on recordings at known azimuths (file, azimuth_deg) '
                             'instead of simulated speech (with --evaluate-model or --evaluate)')
    parser.add_argument('--eval-utterances', type=int, default=2,
                        help='held-out utterances per angle and condition for evaluation')
    parser.add_argument('--eval-angles', default=None,
                        help='comma-separated azimuths (deg) to evaluate at; default: the '
                             "model's trained angles")
    parser.add_argument('--eval-tracking', action='store_true',
                        help='evaluate with the Bayesian tracking filter on')
    parser.add_argument('--eval-regression', action=argparse.BooleanOptionalAction,
                        default=True, help="evaluate with the model's regression head, if it "
                                           'has one (default: yes; --no-eval-regression: '
                                           'posterior interpolation, to compare)')
    parser.add_argument('--lab-variety', action='store_true',
                        help='posed room renders draw room boxes (3.5-10 m, aspect <= 1.6), '
                             'RT60 0.2-0.9 s, talker distance 0.5-3 m, any head yaw and '
                             'position and the fan level +-6 dB (LAB_VARIETY)')
    parser.add_argument('--one-box', action='store_true',
                        help='one room box, no variety pass, weight decay 3e-3 (ONE_BOX; the '
                             'recipe of kemar_16k_full)')
    parser.add_argument('--variety-passes', type=int, default=None, metavar='N',
                        help='posed passes per room condition in drawn rooms added to the '
                             'one-box renders, 0..10 (default 1; 0: the drawn rooms replace '
                             'the posed renders)')
    parser.add_argument('--wall-talker-fraction', type=float, default=None, metavar='P',
                        help='probability 0..1 that a posed render puts the talker 0.3-1 m '
                             'from a wall')
    parser.add_argument('--evaluate', action='store_true',
                        help='afterwards, measure the model on held-out speech (eval voices '
                             'and sentences) at its angles and store the figures')


POSE_FLAGS = ('room_poses_per_angle', 'room_yaw_range_deg', 'room_position_jitter_m',
              'room_default_pose_fraction', 'room_size_jitter', 'room_keep_default_pose')
"""``TrainingRecipe`` fields set by the ``--room-*`` options of the same name."""


def _pose_settings(args: argparse.Namespace) -> dict:
    """Return the recipe fields given on the command line (None: not given)."""
    return {name: getattr(args, name) for name in POSE_FLAGS if getattr(args, name) is not None}


def _recipe(args: argparse.Namespace):
    """Build the training recipe from the options; a bad value names its option."""
    from dataclasses import replace

    from binaural_ssl.errors import ParameterError
    from binaural_ssl.lab.recipe import LAB_VARIETY, ONE_BOX, TrainingRecipe

    presets = [flag for flag, given in (('--lab-variety', getattr(args, 'lab_variety', False)),
                                        ('--one-box', getattr(args, 'one_box', False)),
                                        ('--variety-passes', getattr(args, 'variety_passes', None)
                                         is not None)) if given]
    if len(presets) > 1:
        raise ParameterError(f'{" and ".join(presets)} are alternatives; give one')
    settings = dict(LAB_VARIETY) if getattr(args, 'lab_variety', False) else {}
    if getattr(args, 'one_box', False):
        settings.update(ONE_BOX)
    if getattr(args, 'variety_passes', None) is not None:
        settings['room_variety_passes'] = args.variety_passes
    settings.update(_pose_settings(args))
    if getattr(args, 'wall_talker_fraction', None) is not None:
        settings['wall_talker_fraction'] = args.wall_talker_fraction
    if args.epochs is not None:
        settings['epochs'] = args.epochs
    for name in ('angle_step_deg', 'regression_span_deg'):
        if getattr(args, name) is not None:
            settings[name] = getattr(args, name)
    try:
        recipe = TrainingRecipe(sample_rate_hz=args.sample_rate, head=args.head,
                                full_circle=args.full_circle, seed=args.seed)
        if args.quick:
            recipe = replace(recipe, bursts_per_angle=1, utterances_per_angle=1,
                             off_grid_per_condition=10,
                             off_grid_frontal_per_condition=10, epochs=40)
        return replace(recipe, **settings)
    except ParameterError as exc:
        text = str(exc)
        for name in POSE_FLAGS + ('epochs', 'angle_step_deg', 'regression_span_deg',
                                  'wall_talker_fraction', 'room_variety_passes'):
            if text.startswith(name + ' '):
                flag = 'variety_passes' if name == 'room_variety_passes' else name
                text = '--' + flag.replace('_', '-') + text[len(name):]
        raise ParameterError(text) from None


def _progress(text: str) -> None:
    print(f'[train] {text}', file=sys.stderr, flush=True)


def _evaluation(model, args: argparse.Namespace, angles, config) -> dict:
    """Evaluate on the lab's recordings (--eval-manifest), else on simulated held-out speech."""
    if args.eval_manifest:
        from binaural_ssl.localization.training import manifest_evaluation

        return manifest_evaluation(model, args.eval_manifest, config=config)
    from binaural_ssl.lab.training import quick_evaluation

    return quick_evaluation(model, utterances_per_angle=args.eval_utterances,
                            angles_deg=angles, config=config, progress=_progress)


def _eval_config(model, args: argparse.Namespace):
    """Return the localizer configuration of an evaluation (the --eval-* switches)."""
    from binaural_ssl.localization import LocalizerConfig

    return LocalizerConfig(sample_rate_hz=model.sample_rate_hz, tracking=args.eval_tracking,
                           use_regression=args.eval_regression)


def run(args: argparse.Namespace) -> int:
    """Train and write the model."""
    from binaural_ssl.errors import ParameterError
    from binaural_ssl.localization import load_model
    from binaural_ssl.localization.mlp import resolve_device
    from binaural_ssl.localization.training import fit_model, manifest_dataset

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
        print(json.dumps(_evaluation(model, args, angles, _eval_config(model, args)), indent=1))
        return 0
    recipe = _recipe(args)
    if args.manifest and (_pose_settings(args) or args.lab_variety or args.one_box
                          or args.variety_passes is not None
                          or args.wall_talker_fraction is not None):
        raise ParameterError('--room-* options shape the simulated training set; they do not '
                             'apply to --manifest recordings')
    started = time.monotonic()
    if args.manifest:
        data = manifest_dataset(args.manifest, sample_rate_hz=args.sample_rate,
                                interaural_distance_m=args.interaural_distance_m,
                                window_s=recipe.window_s, hop_s=recipe.hop_s,
                                angle_step_deg=recipe.angle_step_deg, progress=_progress)
        meta = {'source': 'recordings', 'seed': args.seed}
    else:
        from binaural_ssl.lab.training import simulated_dataset

        data = simulated_dataset(recipe, progress=_progress)
        meta = {'source': 'simulator', 'recipe': recipe.to_dict(), 'seed': args.seed}
    _progress(f'data set: {len(data.targets)} windows in {time.monotonic() - started:.0f} s')
    model = fit_model(data, epochs=recipe.epochs, seed=args.seed, device=args.device,
                      mlp_weight_decay=recipe.mlp_weight_decay,
                      regression_span_deg=recipe.regression_span_deg,
                      regression_epochs=recipe.regression_epochs,
                      regression_heads=recipe.regression_heads,
                      metadata=meta, progress=_progress)
    elapsed = time.monotonic() - started
    model.metadata['training_time_s'] = round(elapsed, 1)
    if args.evaluate:
        model.metadata['evaluation'] = _evaluation(model, args, angles,
                                                   _eval_config(model, args))
    json_path, npz_path = model.save(args.out)
    _progress(f'wrote {json_path} and {npz_path.name} (trained in {elapsed:.0f} s)')
    return 0
