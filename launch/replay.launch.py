"""
ros2 launch: the replay set: the robot's nodes, mock neck and bag player on sim time.

The nodes, parameter files, parameters and remaps are those of ``launch_scripts/replay.py``, and
its options are the launch arguments (``binaural_ssl.nodes.launch_description``). Example:
``ros2 launch binaural_ssl replay.launch.py bag:=out/bags/turning_head exit_with_bag:=true``
"""

from binaural_ssl.nodes.launch_description import launch_description


def generate_launch_description():
    """Return the set of ``launch_scripts/replay.py`` for ros2 launch."""
    return launch_description(__file__)
