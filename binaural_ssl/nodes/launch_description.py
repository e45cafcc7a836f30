"""
``ros2 launch`` descriptions of the launch scripts' node sets, for ``launch/*.launch.py``.

``launch/<set>.launch.py`` returns ``launch_description(__file__)``, which runs
``launch_scripts/<set>.py`` (beside ``launch/``, in the source tree and in a colcon install's
``share/binaural_ssl/``) through ``binaural_ssl.launch.sets``: its launch arguments are the
script's options, read from its parser (``--use-sim-time`` -> ``use_sim_time:=true``,
``--bag B`` -> ``bag:=B``; a repeatable option takes its values separated by ``;``:
``param:='ssl_node:hop_s:=0.3;head_controller_node:mode:=listen'``), and its nodes those the
script adds for them, each a ``launch_ros`` ``Node`` with the launcher's executable, parameter
file, parameters and remaps. A node the script requires ends the launch when it exits
(``Shutdown``), and ``sigint_timeout_s`` is each node's ``sigterm_timeout`` (SIGINT, then
SIGTERM after that long). ``launch`` and ``launch_ros`` are imported only when a launch file
asks: they are not on the package index.
"""

import argparse
from pathlib import Path

from binaural_ssl.launch.sets import script_nodes, script_parser

PACKAGE = 'binaural_ssl'
SEPARATOR = ';'
NOT_ARGUMENTS = ('help', 'dry_run')     # ros2 launch has its own --print and --show-args


def _options(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    return [a for a in parser._actions if a.option_strings and a.dest not in NOT_ARGUMENTS]


def _flag(action: argparse.Action) -> bool:
    return isinstance(action, argparse._StoreTrueAction)


def _repeated(action: argparse.Action) -> bool:
    return isinstance(action, argparse._AppendAction)


def launch_arguments(parser: argparse.ArgumentParser) -> list[tuple[str, str | None, str]]:
    """Return ``(name, default, description)`` per option; a required one has no default."""
    out = []
    for action in _options(parser):
        if _flag(action):
            default = 'false'
        elif _repeated(action):
            default = ''
        elif action.required:
            default = None
        else:
            default = '' if action.default is None else str(action.default)
        text = (action.help or '') + (f' (values separated by {SEPARATOR!r})'
                                      if _repeated(action) else '')
        out.append((action.dest, default, text))
    return out


def script_argv(parser: argparse.ArgumentParser, values: dict[str, str]) -> list[str]:
    """Return the script's command line for the launch arguments' ``values``."""
    argv = []
    for action in _options(parser):
        value = values.get(action.dest, '')
        flag = action.option_strings[-1]
        if _flag(action):
            argv += [flag] if value.strip().lower() in ('true', '1', 'yes', 'on') else []
        elif _repeated(action):
            for item in (v.strip() for v in value.split(SEPARATOR)):
                argv += [flag, item] if item else []
        elif value != '':
            argv += [flag, value]
    return argv


def launch_description(launch_file: str):
    """Return the ``LaunchDescription`` of ``launch/<set>.launch.py`` (its ``__file__``)."""
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction, Shutdown
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node

    path = Path(launch_file).resolve()
    script = path.parent.parent / 'launch_scripts' / path.name.replace('.launch.py', '.py')
    parser = script_parser(script)
    arguments = launch_arguments(parser)

    def nodes(context):
        values = {name: LaunchConfiguration(name).perform(context) for name, _, _ in arguments}
        try:
            args, specs = script_nodes(script, script_argv(parser, values))
        except SystemExit:      # argparse printed the usage and the error
            raise RuntimeError(f'invalid launch arguments for {script.name}') from None
        return [Node(package=PACKAGE, executable=spec.executable, output='screen',
                     parameters=([str(spec.params_file)] if spec.params_file else [])
                     + ([spec.params] if spec.params else []),
                     remappings=list(spec.remaps.items()),
                     sigterm_timeout=str(args.sigint_timeout_s),
                     on_exit=Shutdown() if spec.required else None)
                for spec in specs]
    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=text)
         for name, default, text in arguments] + [OpaqueFunction(function=nodes)])
