#!/usr/bin/env python3
"""
Launch the virtual-room set: the robot's nodes, the mock neck and virtual_room_node.

The virtual room renders its loudspeakers binaurally for the mock neck's current yaw and
publishes ``/audio/stereo`` with the ground truth; the closed loop turns the head.

Example: ``python launch_scripts/virtual_room.py --param head_controller_node:mode:=listen``
"""

import sys

from binaural_ssl.launch.sets import common_parser, main_guard, NodeSet, ROBOT_NODES


def build(argv=None) -> int:
    """Parse the options, add nodes + mock neck + virtual room, run; return the exit code."""
    parser = common_parser(__doc__.strip().splitlines()[0])
    args = parser.parse_args(argv)
    nodes = NodeSet(args)
    nodes.add('mock_neck_node', required=True)
    nodes.add('virtual_room_node', module='binaural_ssl.lab.virtual_room_node', required=True)
    for name in ROBOT_NODES:
        nodes.add(name, required=True)
    return nodes.run()


if __name__ == '__main__':
    sys.exit(main_guard(build))
