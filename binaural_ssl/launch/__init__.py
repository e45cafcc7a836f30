"""
The package's own launcher: each node its own process, prefixed logs, Ctrl-C forwarded.

``Launcher`` starts processes (``add_node`` builds ``<node> --ros-args --params-file
config/<node>.yaml ...``), prefixes every output line with the process name, forwards SIGINT
and escalates to SIGTERM and SIGKILL after timeouts. ``launch_scripts/`` use it.
"""

from binaural_ssl.launch.launcher import (
    clean_fastdds_shm, cli_command, config_dir, Launcher, ManagedProcess, node_command,
    ros_value)

__all__ = ['Launcher', 'ManagedProcess', 'clean_fastdds_shm', 'cli_command', 'config_dir',
           'node_command', 'ros_value']
