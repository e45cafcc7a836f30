"""
``binaural-ssl calibrate MANIFEST``: rejection thresholds for a domain of your own.

The manifest (CSV with a ``file,text`` header, or a JSON list of ``{"file", "text"}``) lists
stereo recordings and what was said in each; sentences outside ``--domain`` count as out of
domain. Prints the calibrated thresholds, the rates on the recordings and the lines for
``asr_bridge_node``'s parameter file (``binaural_ssl.speech.recalibrate``).
"""

import argparse
import math
import sys

from binaural_ssl.errors import ParameterError

NEVER = -1e6
"""A min_gap or min_margin no utterance falls below (NaN would mean the shipped default)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Declare the options of ``binaural-ssl calibrate``."""
    from binaural_ssl.speech.engines import DEFAULT_ENGINE, ENGINES

    parser.add_argument('manifest', help='CSV or JSON of recordings: file, text (what was said; '
                        'a sentence outside the domain = out of domain; never empty)')
    parser.add_argument('--domain', default=None,
                        help='domain sentence file (default: the package domain)')
    parser.add_argument('--engine', choices=sorted(ENGINES), default=DEFAULT_ENGINE)
    parser.add_argument('--whisper-model', default='', metavar='DIR',
                        help='--engine whisper: another CTranslate2 Whisper model folder (the '
                             "bridge's whisper_model_path; default: the shipped tiny.en)")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument('--pure-docks', action='store_true', help='calibrate pure DOCKS')
    mode.add_argument('--grammar-hypothesis', action='store_true',
                      help='calibrate the grammar-hypothesis mode')
    parser.add_argument('--eval', metavar='OTHER.csv', default=None,
                        help='other recordings (same format) to measure the thresholds on')
    parser.add_argument('--max-frr', type=float, default=5.0,
                        help='largest share of right choices rejected, %% (default 5)')


def run(args: argparse.Namespace) -> int:
    """Calibrate and print the thresholds."""
    from binaural_ssl.domain import load_domain
    from binaural_ssl.speech.recalibrate import (held_out_rates, recalibrate,
                                                 recording_evidence)

    if not 0.0 <= args.max_frr <= 50.0:
        raise ParameterError(f'--max-frr must be between 0 and 50 %, got {args.max_frr:g}')
    if args.whisper_model and args.engine != 'whisper':
        raise ParameterError(f'--whisper-model needs --engine whisper, got {args.engine}')
    domain = load_domain(args.domain)
    options = {'domain': domain, 'engine': args.engine, 'whisper_model_path': args.whisper_model,
               'grammar_hypothesis': (False if args.pure_docks else True
                                      if args.grammar_hypothesis else None),
               'progress': lambda text: print(f'binaural-ssl calibrate: {text}',
                                              file=sys.stderr)}
    evidence, margins, row, mode = recording_evidence(args.manifest, **options)
    found = recalibrate(evidence, margins, row, max_frr=args.max_frr)
    t = found.thresholds
    print(f'{len(evidence)} recordings: {found.in_domain} in domain ({found.correct} chosen '
          f'right), {found.out_of_domain} out of domain; {args.engine}, '
          f'{"grammar-hypothesis mode" if mode else "pure DOCKS"}')
    print(f'lowest FAR at FRR(ok) <= {args.max_frr:g} %: on these recordings FAR '
          f'{found.far:.1f} %, FRR {found.frr:.1f} %, FRR(ok) {found.frr_ok:.1f} % (rates on '
          'the calibration set itself: measure them on other recordings)')
    if args.eval is not None:
        other, other_margins, _, _ = recording_evidence(args.eval, **options)
        n_in = sum(1 for e in other if e[0])
        print(f'on {args.eval} ({n_in} in domain, {len(other) - n_in} out of domain):')
        for label, thresholds in (('these thresholds', t), ('the shipped ones', row)):
            far, frr, frr_ok = held_out_rates(other, other_margins, row, thresholds)
            print(f'  {label}: FAR {far:.1f} %, FRR {frr:.1f} %, FRR(ok) {frr_ok:.1f} %')
    print('asr_bridge_node parameters (config/asr_bridge_node.yaml):')
    for name, value in (('reject_threshold', t.reject_threshold), ('min_gap', t.min_gap),
                        ('min_margin', t.min_margin)):
        if getattr(row, name) is None:      # NaN: the mode's default, which has no such test
            shown = '.nan   # this mode has no such test'
        elif value is None or not math.isfinite(value):
            shown = f'{NEVER:.1f}   # not needed on these recordings: a value that never rejects'
        else:
            shown = f'{value:.4f}'
        print(f'    {name}: {shown}')
    return 0
