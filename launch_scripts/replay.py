#!/usr/bin/env python3
"""
Launch the replay set: the robot's nodes, the mock neck and the bag player, on sim time.

The bag player publishes the bag's topics and ``/clock``; every node runs with
``use_sim_time``. With ``--neck bag`` (default) the nodes see the recorded ``/joint_states``
(the yaw the audio was rendered for) and the mock neck, still taking the head controller's
commands, publishes its own on ``/mock_neck/joint_states``; with ``--neck mock`` the bag's
``/joint_states`` are left out and the mock neck's are used (the audio then does not follow
the head). The player starts once ssl_node and asr_bridge_node subscribe to the audio and
say they are ready (their latched ``~/ready``), so no audio is sent before they read it. The
audio's rate comes from the bag's metadata, ``--sample-rate-hz`` or, failing both, is measured
from the frames against the bag clock; a given rate that disagrees with the measured one by more
than a few percent is refused (``binaural_ssl.bag.rate``). With ``--exit-with-bag`` the ASR
bridge answers every utterance still pending (for at most ``--drain-timeout-s``) before it stops.
A bag of audio_common messages: ``--audio-common TYPE`` adds ``audio_common_relay`` (the player
then waits for it, and it for the two nodes), at the same rate, which the messages' own
declaration (ros-drivers' ``AudioInfo``, mgonzs13's ``AudioStamped`` info) must agree with too.

Example: ``python launch_scripts/replay.py --bag out/bags/turning_head --rate 1``
"""

import sys

from binaural_ssl.bag import AUDIO_TOPIC, JOINT_STATES_TOPIC, open_bag
from binaural_ssl.bag.rate import bag_audio_rate_hz
from binaural_ssl.errors import ParameterError
from binaural_ssl.launch.sets import (add_audio_common_option, AUDIO_COMMON_TOPICS,
                                      common_parser, main_guard, NodeSet, ROBOT_NODES)

DRAIN_TIMEOUT_S = 30.0


def build(argv=None) -> int:
    """Parse the options, add nodes + mock neck + player, run them; return the exit code."""
    parser = common_parser(__doc__.strip().splitlines()[0])
    parser.add_argument('--bag', required=True, help='bag directory to replay')
    parser.add_argument('--rate', type=float, default=1.0, help='playback speed (1.0)')
    parser.add_argument('--loop', action='store_true', help='replay the bag forever')
    parser.add_argument('--neck', choices=('bag', 'mock'), default='bag',
                        help="whose /joint_states the nodes see (default: the bag's)")
    parser.add_argument('--exit-with-bag', action='store_true',
                        help='stop every node when the bag has been played')
    add_audio_common_option(parser)
    parser.add_argument('--drain-timeout-s', type=float, default=DRAIN_TIMEOUT_S,
                        help='with --exit-with-bag: wait at most this long for the results '
                             f'still pending (default {DRAIN_TIMEOUT_S:g})')
    parser.add_argument('--topics', nargs='+', metavar='TOPIC',
                        help='replay only these topics (default: all; topics whose type is '
                             'not installed are skipped)')
    parser.add_argument('--sample-rate-hz', type=int, default=None,
                        help="the audio's rate (default: the bag's metadata, else measured)")
    args = parser.parse_args(argv)
    if not 0.01 <= args.rate <= 100.0:
        raise ParameterError(f'--rate must be between 0.01 and 100, got {args.rate:g}')
    if not 0.0 <= args.drain_timeout_s <= 300.0:
        raise ParameterError(
            f'--drain-timeout-s must be between 0 and 300 s, got {args.drain_timeout_s:g}')
    with open_bag(args.bag) as reader:
        present = {c.topic for c in reader.connections}
    missing = sorted(set(args.topics or ()) - present)
    if missing:
        raise ParameterError(f'topic(s) {", ".join(missing)} not in bag {args.bag} (it has '
                             f'{", ".join(sorted(present))})')
    topics = sorted(args.topics or present)
    # the chunks' topic, then ros-drivers' /audio_info (optional: without it, the rate is measured)
    audio_topics = AUDIO_COMMON_TOPICS[args.audio_common] if args.audio_common else [AUDIO_TOPIC]
    if audio_topics[0] not in topics:
        raise ParameterError(f'bag {args.bag} has no {audio_topics[0]} to replay')
    audio_topics = [t for t in audio_topics if t in topics]
    rate_hz = bag_audio_rate_hz(args.bag, given_hz=args.sample_rate_hz, topic=audio_topics[0],
                                info_topic=next(iter(audio_topics[1:]), None))
    if args.exit_with_bag:     # SIGINT must leave the bridge the time to drain
        args.sigint_timeout_s = max(args.sigint_timeout_s, args.drain_timeout_s + 5.0)
    nodes = NodeSet(args)
    sim_time = {'use_sim_time': True}
    audio_rate = {'sample_rate_hz': rate_hz}
    drain = {'shutdown_timeout_s': args.drain_timeout_s} if args.exit_with_bag else {}
    for name in ROBOT_NODES:
        extra = {} if name == 'head_controller_node' else audio_rate
        nodes.add(name, params={**sim_time, **extra,
                                **(drain if name == 'asr_bridge_node' else {})}, required=True)
    neck_remap = {JOINT_STATES_TOPIC: '/mock_neck/joint_states'} if args.neck == 'bag' else {}
    nodes.add('mock_neck_node', params=sim_time, remaps=neck_remap, required=True)
    if args.audio_common:
        nodes.add_audio_common_relay(args.audio_common, min_subscribers=2)
    played = topics if args.neck == 'bag' else [t for t in topics if t != JOINT_STATES_TOPIC]
    nodes.add('bag_player',
              required=args.exit_with_bag and not args.loop, params={
                  'bag': str(args.bag), 'rate': args.rate, 'loop': args.loop,
                  'topics': played, 'wait_for_subscribers': 1 if args.audio_common else 2,
                  'wait_topics': audio_topics})
    return nodes.run()


if __name__ == '__main__':
    sys.exit(main_guard(build))
