#!/usr/bin/env python3
"""
Launch the real-robot set: ssl_node, head_controller_node, asr_bridge_node.

Each node runs as its own process with ``--ros-args --params-file config/<node>.yaml``; the
robot's audio driver publishes ``/audio/stereo`` and its neck driver ``/joint_states`` and
takes ``/head_controller/joint_trajectory``. Ctrl-C stops all nodes cleanly. A driver of
audio_common messages: ``--audio-common AudioDataStamped`` (or ``AudioStamped``) adds
``audio_common_relay``; ``--sample-rate-hz R`` sets the audio's rate for ssl_node, asr_bridge_node
and the relay at once.

Example: ``python launch_scripts/robot.py --param head_controller_node:mode:=listen``
"""

import sys

from binaural_ssl.launch.sets import (add_audio_common_option, common_parser, main_guard,
                                      NodeSet, ROBOT_NODES)


def build(argv=None) -> int:
    """Parse the options, add the three nodes, run them; return the exit code."""
    parser = common_parser(__doc__.strip().splitlines()[0])
    parser.add_argument('--use-sim-time', action='store_true',
                        help='all nodes follow /clock (e.g. a bag player elsewhere)')
    add_audio_common_option(parser)
    parser.add_argument('--sample-rate-hz', type=int, default=None,
                        help="/audio/stereo's rate for ssl_node and asr_bridge_node, and the "
                             "relay's (default: their parameter files', 16000)")
    args = parser.parse_args(argv)
    nodes = NodeSet(args)
    extra = {'use_sim_time': True} if args.use_sim_time else {}
    rate = {} if args.sample_rate_hz is None else {'sample_rate_hz': args.sample_rate_hz}
    for name in ROBOT_NODES:
        nodes.add(name, params={**extra, **({} if name == 'head_controller_node' else rate)},
                  required=True)
    if args.audio_common:
        nodes.add_audio_common_relay(args.audio_common)
    return nodes.run()


if __name__ == '__main__':
    sys.exit(main_guard(build))
