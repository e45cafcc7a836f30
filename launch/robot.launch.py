"""
ros2 launch: the real-robot set, ssl_node, head_controller_node and asr_bridge_node.

The nodes, parameter files, parameters and remaps are those of ``launch_scripts/robot.py``, and
its options are the launch arguments (``binaural_ssl.nodes.launch_description``). Example:
``ros2 launch binaural_ssl robot.launch.py param:='head_controller_node:mode:=listen'``
"""

from binaural_ssl.nodes.launch_description import launch_description


def generate_launch_description():
    """Return the set of ``launch_scripts/robot.py`` for ros2 launch."""
    return launch_description(__file__)
