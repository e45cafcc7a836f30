"""
``binaural-ssl recognize FILE.wav [--domain SENTENCES.txt] [--channel ...] [--engine ...]``.

``--channel ssl`` picks the ear facing the talker: at ``--azimuth-deg`` when given, else at
each utterance's azimuth from the SSL core (``--model``, default the shipped model).

One line per detected utterance; with ``--json`` one JSON object per line (keys start_s,
end_s, sentence (null unless accepted), channel, hypotheses, distance, plus status (accepted,
confirm or rejected), candidate, confidence, reason).
"""

import argparse
import json
import sys

from binaural_ssl.errors import AudioFormatError, ParameterError
from binaural_ssl.speech import POLICIES


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Declare the options of ``binaural-ssl recognize``."""
    from binaural_ssl.speech.engines import DEFAULT_ENGINE, ENGINES

    parser.add_argument('file', metavar='FILE.wav', help='2-channel (left, right) audio file')
    parser.add_argument('--domain', metavar='SENTENCES.txt', default=None,
                        help='domain sentences, one per line (default: the package domain)')
    parser.add_argument('--channel', choices=POLICIES, default='louder',
                        help='ear policy: louder (default), left, right, mix (average), '
                             'ssl (the ear on the side of the talker)')
    parser.add_argument('--azimuth-deg', type=float, default=None,
                        help='--channel ssl: head-relative talker azimuth, deg (REP 103, '
                             '>0 = left); default: localize each utterance')
    parser.add_argument('--model', metavar='PATH', default=None,
                        help='--channel ssl: SSL model file (default: the shipped model)')
    parser.add_argument('--engine', choices=sorted(ENGINES), default=DEFAULT_ENGINE,
                        help='domain-independent recognizer: whisper (Whisper tiny.en, '
                             'default; pure DOCKS) or pocketsphinx (its general en-US LM; '
                             'the grammar sentence joins its N-best); the decision mode and '
                             'the rejection defaults are calibrated for each')
    parser.add_argument('--nbest', type=int, default=10, help='N-best hypotheses (default 10)')
    parser.add_argument('--reject-threshold', type=float, default=None,
                        help='largest accepted normalised phoneme distance (default: '
                             'the calibrated one of the decision mode)')
    parser.add_argument('--min-gap', type=float, default=None,
                        help="smallest accepted verification score of the grammar path's worst "
                             "word (default mode: its gap minus the median of the utterance's "
                             'other words, x sqrt(frames); --pure-docks: gap per frame; '
                             'default: the calibrated one of the decision mode)')
    parser.add_argument('--min-margin', type=float, default=None,
                        help="smallest accepted N-best margin: the chosen sentence's fit "
                             'to the audio minus that of the best reading outside the domain '
                             "(pocketsphinx: the grammar path's acoustic score per sqrt(frame); "
                             'whisper: its log probability per token) (default: the calibrated '
                             'one; none for pocketsphinx with --pure-docks and for whisper '
                             'with --grammar-hypothesis)')
    parser.add_argument('--span-min-margin', type=float, default=None,
                        help='act on a sentence that is not what whisper read only when its '
                             "differing words fit the audio at least this well against whisper's "
                             'own words (nat); below, the outcome is confirm (default: the '
                             'calibrated one: off for whisper today)')
    parser.add_argument('--no-verify', action='store_true',
                        help='reject by the phoneme distance only (no gap or margin test)')
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument('--pure-docks', action='store_true',
                      help="pure DOCKS: domain-independent hypotheses only (the engine's "
                           "N-best and the phone loop), without the grammar decode's sentence "
                           "(whisper's default)")
    mode.add_argument('--grammar-hypothesis', action='store_true',
                      help="the grammar decode's sentence joins the N-best as a DOCKS "
                           "hypothesis (pocketsphinx's default)")
    parser.add_argument('--no-phones', action='store_true',
                        help="DOCKS without the phone loop's phones as a second witness (with "
                             "--pure-docks: the paper's DOCKS exactly)")
    parser.add_argument('--json', action='store_true', help='one JSON object per line')


def run(args: argparse.Namespace) -> int:
    """Recognize the file and print one line per utterance."""
    from binaural_ssl.domain import load_domain
    from binaural_ssl.speech.calibration import CALIBRATED
    from binaural_ssl.speech.pipeline import iter_recognize_file, SpeechConfig

    if args.channel != 'ssl' and (args.azimuth_deg is not None or args.model is not None):
        raise ParameterError('--azimuth-deg and --model need --channel ssl')
    domain = load_domain(args.domain)

    def setting(value: float | None):
        return CALIBRATED if value is None else value  # the option not given

    config = SpeechConfig(
        channel=args.channel, nbest=args.nbest,
        reject_threshold=setting(args.reject_threshold),
        min_gap=None if args.no_verify else setting(args.min_gap),
        min_margin=None if args.no_verify else setting(args.min_margin),
        grammar_hypothesis=(False if args.pure_docks else True if args.grammar_hypothesis
                            else CALIBRATED),
        phone_hypothesis=not args.no_phones, span_min_margin=setting(args.span_min_margin))
    results = iter_recognize_file(args.file, domain=domain, config=config, engine=args.engine,
                                  azimuth_deg=args.azimuth_deg, ssl_model_path=args.model,
                                  log=lambda text: print(f'binaural-ssl recognize: {text}',
                                                         file=sys.stderr))
    heard = 0
    for result in results:     # printed as the file streams: memory does not grow with it
        heard += 1
        if args.json:
            print(json.dumps(result.to_dict()), flush=True)
        else:
            said = (result.sentence if result.accepted
                    else f'(confirm? {result.candidate!r}: {result.reason})'
                    if result.status == 'confirm' else f'(rejected: {result.reason})')
            best = result.hypotheses[0].text if result.hypotheses else ''
            print(f'{result.start_s:7.2f}-{result.end_s:7.2f} s  [{result.channel:5s}]  '
                  f'{said}  (heard: {best!r}, distance {result.distance}, '
                  f'confidence {result.confidence:.2f})', flush=True)
    if not heard:
        raise AudioFormatError(f'{args.file}: no utterance detected (only noise or silence)')
    sys.stdout.flush()
    return 0
