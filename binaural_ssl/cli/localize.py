"""
``binaural-ssl localize FILE.wav [--model PATH] [--json]``: one line per analysis window.

A file at another sample rate than the model is resampled to the model's rate (a note goes
to stderr). With ``--json`` each line is an object with keys ``t_s`` (end of the window),
``azimuth_deg`` (null when the window holds no sound), ``confidence`` and ``active``.
"""

import argparse
import json
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Declare the command's options."""
    parser.add_argument('file', help='stereo audio file (channel 0 = left ear)')
    parser.add_argument('--model', default=None,
                        help='model file (.json); default: the shipped KEMAR 16 kHz model')
    parser.add_argument('--json', action='store_true', help='one JSON object per line')
    parser.add_argument('--window-s', type=float, default=0.5, help='window length (s)')
    parser.add_argument('--hop-s', type=float, default=0.25, help='hop between windows (s)')
    parser.add_argument('--tracking', action='store_true',
                        help='integrate windows over time (Bayesian filter over the bins)')
    parser.add_argument('--no-mlp', action='store_true',
                        help='classify with the IC layer alone (no MLP)')


def run(args: argparse.Namespace) -> int:
    """Localize the file and print the estimates."""
    from binaural_ssl.localization import load_model, LocalizerConfig
    from binaural_ssl.localization.localizer import iter_localize_file

    model = load_model(args.model)
    config = LocalizerConfig(sample_rate_hz=model.sample_rate_hz, window_s=args.window_s,
                             hop_s=args.hop_s, tracking=args.tracking,
                             use_mlp=not args.no_mlp)
    estimates = iter_localize_file(args.file, model_path=args.model, config=config,
                                   log=lambda text: print(f'binaural-ssl localize: {text}',
                                                          file=sys.stderr))
    for est in estimates:    # printed as the file streams: memory does not grow with it
        if args.json:
            print(json.dumps(est.to_dict()))
        elif est.active:
            flag = '  (front/back ambiguous)' if est.front_back_ambiguous and \
                model.full_circle else ''
            print(f't={est.t_end_s:7.3f} s  azimuth={est.azimuth_deg:+7.1f} deg  '
                  f'confidence={est.confidence:.2f}  sd={est.variance_deg2 ** 0.5:5.1f} deg'
                  f'{flag}')
        else:
            print(f't={est.t_end_s:7.3f} s  no sound')
    return 0
