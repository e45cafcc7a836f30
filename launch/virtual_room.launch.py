"""
ros2 launch: the virtual-room set: the robot's nodes, mock neck, virtual_room_node.

The nodes, parameter files, parameters and remaps are those of
``launch_scripts/virtual_room.py``, and its options are the launch arguments
(``binaural_ssl.nodes.launch_description``). Example:
``ros2 launch binaural_ssl virtual_room.launch.py``
"""

from binaural_ssl.nodes.launch_description import launch_description


def generate_launch_description():
    """Return the set of ``launch_scripts/virtual_room.py`` for ros2 launch."""
    return launch_description(__file__)
