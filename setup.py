"""Packaging for binaural_ssl (ament_python: builds with pip and with colcon)."""

import ast
from glob import glob
from pathlib import Path

from setuptools import find_namespace_packages, setup

PACKAGE = 'binaural_ssl'


def requirements(table: str) -> list[str]:
    """
    Return the requirement strings of a table in ``binaural_ssl/dependencies.py``.

    The tables are read as literals, so building needs none of the package's dependencies.
    torch stays a range: install the CPU build first (``.ci/setup``, ``docs/install.md``).
    """
    source = (Path(__file__).resolve().parent / PACKAGE / 'dependencies.py').read_text()
    for node in ast.parse(source).body:
        if isinstance(node, ast.Assign) and [t.id for t in node.targets] == [table]:
            return [f'{name}{spec}' for name, spec in ast.literal_eval(node.value).items()]
    raise RuntimeError(f'{PACKAGE}/dependencies.py has no table {table}')


# Console script -> module: the robot's nodes, then the lab's virtual room.
NODES = {
    'ssl_node': 'binaural_ssl.nodes.ssl_node',
    'head_controller_node': 'binaural_ssl.nodes.head_controller_node',
    'asr_bridge_node': 'binaural_ssl.nodes.asr_bridge_node',
    'mock_neck_node': 'binaural_ssl.nodes.mock_neck_node',
    'audio_capture_node': 'binaural_ssl.nodes.audio_capture_node',
    # Optional: needs an audio_common_msgs built in the workspace (docs/interfaces.md).
    'binaural_ssl_audio_common_relay': 'binaural_ssl.nodes.audio_common_relay',
    'virtual_room_node': 'binaural_ssl.lab.virtual_room_node',
}

setup(
    name=PACKAGE,
    version='0.1.0',
    # Namespace packages, so that the data folders (models, utterances, checksums) are
    # installed as parts of the package, not as 'data' setuptools warns about.
    packages=find_namespace_packages(include=[PACKAGE, PACKAGE + '.*'],
                                     exclude=['*.__pycache__']),
    package_data={PACKAGE: ['data/**/*']},
    include_package_data=True,
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/launch_scripts', glob('launch_scripts/*.py')),
        # ros2 launch files of the same sets (they run launch_scripts/, installed beside them)
        ('share/' + PACKAGE + '/launch', glob('launch/*.launch.py')),
        ('share/' + PACKAGE + '/config', glob('config/*.*')),
        ('share/' + PACKAGE + '/config/scenes', glob('config/scenes/*.*')),
    ],
    python_requires='>=3.10',
    install_requires=requirements('REQUIRED'),
    # The lab (simulator, training on simulated scenes, benchmarks, experiments, demo):
    # pip install '.[lab]'. .ci/setup installs both extras.
    extras_require={'lab': requirements('LAB'), 'test': requirements('TEST')},
    zip_safe=False,
    maintainer='binaural_ssl maintainers',
    maintainer_email='binaural-ssl@example.org',
    description='Biomimetic binaural sound source localization and ear-selected, '
                'domain-constrained speech recognition for a robot head (ROS 2 Jazzy).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            f'{name}={module}:main' for name, module in NODES.items()
        ] + [
            'binaural_ssl_teleop=binaural_ssl.nodes.teleop:main',
            'binaural_ssl_bag_player=binaural_ssl.nodes.bag_player:main',
            # The old generic names, for one release (they say so on stderr).
            'teleop=binaural_ssl.nodes.teleop:main_by_old_name',
            'bag_player=binaural_ssl.nodes.bag_player:main_by_old_name',
            'binaural-ssl=binaural_ssl.cli:main',
        ],
    },
)
