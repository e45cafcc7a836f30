#!/usr/bin/env python3
"""
Launch the replay set: the robot's nodes, the mock neck and the bag player, on sim time.

The bag player publishes the bag's topics and ``/clock``; every node runs with
``use_sim_time``. With ``--neck bag`` (default) the nodes see the recorded ``/joint_states``
(the yaw the audio was rendered for) and the mock neck, still taking the head controller's
commands, publishes its own on ``/mock_neck/joint_states``; with ``--neck mock`` the bag's
``/joint_states`` are left out and the mock neck's are used (the audio then does not follow
the head). The player starts once ssl_node and asr_bridge_node subscribe to the audio. A bag
of audio_common messages: ``--audio-common TYPE`` adds ``audio_common_relay`` (the player then
waits for it, and it for the two nodes).

Example: ``python launch_scripts/replay.py --bag out/bags/turning_head --rate 1``
"""

import sys

from binaural_ssl.bag import AUDIO_TOPIC, bag_info, JOINT_STATES_TOPIC, open_bag
from binaural_ssl.errors import ParameterError
from binaural_ssl.launch.sets import (add_audio_common_option, AUDIO_COMMON_TOPICS,
                                      common_parser, main_guard, NodeSet, ROBOT_NODES)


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
    args = parser.parse_args(argv)
    if not 0.01 <= args.rate <= 100.0:
        raise ParameterError(f'--rate must be between 0.01 and 100, got {args.rate:g}')
    with open_bag(args.bag) as reader:
        topics = sorted({c.topic for c in reader.connections})
    audio_topics = AUDIO_COMMON_TOPICS[args.audio_common] if args.audio_common else [AUDIO_TOPIC]
    missing = [t for t in audio_topics if t not in topics]
    if missing:
        raise ParameterError(f'bag {args.bag} has no {", ".join(missing)} to replay')
    # A bag recorded by `binaural-ssl bag record` says its audio rate.
    rate_hz = bag_info(args.bag, verify=False)['custom_data'].get('binaural_ssl.sample_rate_hz')
    nodes = NodeSet(args)
    sim_time = {'use_sim_time': True}
    audio_rate = {'sample_rate_hz': int(rate_hz)} if rate_hz else {}
    for name in ROBOT_NODES:
        nodes.add(name, params={**sim_time, **(audio_rate if name != 'head_controller_node'
                                               else {})}, required=True)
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
