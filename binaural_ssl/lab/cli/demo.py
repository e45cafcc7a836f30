"""
``binaural-ssl demo``: the closed loop in the virtual room, with a summary and a plot.

Starts virtual_room_node, mock_neck_node, ssl_node, head_controller_node (listen mode) and
asr_bridge_node as processes on a private ROS_DOMAIN_ID; a talker speaks from several
loudspeakers in turn. Shows a live status line, then a summary per utterance; writes
``summary.txt``, ``summary.json``, ``timeline.png`` and ``nodes.log`` to ``--out``.
"""

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Declare the demo's options."""
    from binaural_ssl.speech.engines import DEFAULT_ENGINE, ENGINES

    parser.add_argument('--quick', action='store_true',
                        help='nine utterances from three loudspeakers (under a minute)')
    parser.add_argument('--out', default='out/demo', metavar='DIR',
                        help='where the summary, plot and node logs go (default: out/demo)')
    parser.add_argument('--mode', choices=('listen', 'track'), default='listen',
                        help='head controller mode (default: listen)')
    parser.add_argument('--speakers', type=int, nargs='+', metavar='INDEX',
                        help='loudspeaker indices 0..12 (0 = -90 deg, 6 = front, 12 = +90) '
                             'the talker uses in turn')
    parser.add_argument('--per-speaker', type=int, metavar='N',
                        help='utterances from each loudspeaker (default 4, --quick 3)')
    parser.add_argument('--listening-offset-deg', type=float, default=50.0,
                        help='listen mode: talker azimuth relative to the nose (default 50)')
    parser.add_argument('--model', default='', metavar='PATH',
                        help='SSL model file (default: the shipped KEMAR model)')
    parser.add_argument('--engine', choices=sorted(ENGINES), default=DEFAULT_ENGINE,
                        help=f'recognizer of the ASR bridge (default {DEFAULT_ENGINE})')
    parser.add_argument('--whisper-model', default='', metavar='DIR',
                        help="whisper: the bridge's whisper_model_path, a CTranslate2 Whisper "
                             "model folder on tiny.en's thresholds (default: the shipped tiny.en)")
    parser.add_argument('--seed', type=int, default=0, help='seed of sentences and noise')
    parser.add_argument('--domain-id', type=int,
                        help='ROS_DOMAIN_ID to use (default: a private one from the pid)')


def run(args: argparse.Namespace) -> int:
    """Run the demo (first checking the lab packages its room and its plot need)."""
    from binaural_ssl.lab import require
    from binaural_ssl.lab.demo.run import DemoOptions, run_demo

    require('slab', 'pyroomacoustics', 'matplotlib')

    options = DemoOptions(
        out_dir=args.out, quick=args.quick, mode=args.mode,
        speaker_sequence=tuple(args.speakers) if args.speakers else None,
        utterances_per_speaker=args.per_speaker, seed=args.seed, domain_id=args.domain_id,
        listening_offset_deg=args.listening_offset_deg, model_path=args.model,
        engine=args.engine, bridge_params=(('whisper_model_path', args.whisper_model),))
    return run_demo(options)
