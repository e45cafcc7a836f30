"""
``binaural-ssl bag record``: render a scene YAML with the simulator and write it as a rosbag2.

The ``bag`` command is the runtime's (``binaural_ssl.cli.bag``); this sub-command needs the
simulator, so it lives in the lab and is loaded by name when asked for.
"""

from pathlib import Path

from binaural_ssl.bag import bag_info, format_info
from binaural_ssl.errors import DataFormatError, ParameterError
from binaural_ssl.lab.bag_record import record_scene, RecordConfig


def record(args) -> int:
    """Render the scene and write the bag."""
    scene_path = Path(args.scene)
    if not scene_path.is_file():
        raise DataFormatError(f'scene file {scene_path} does not exist')
    RecordConfig(storage=args.storage, chunk_frames=args.chunk_frames,
                 joint_state_rate_hz=args.joint_state_rate_hz)
    if Path(args.output).exists():
        raise ParameterError(f'{args.output} exists already; not overwriting a bag')
    out = record_scene(scene_path, args.output, storage=args.storage,
                       chunk_frames=args.chunk_frames,
                       joint_state_rate_hz=args.joint_state_rate_hz)
    print(format_info(bag_info(out)))
    return 0
