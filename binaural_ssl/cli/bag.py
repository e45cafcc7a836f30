"""
``binaural-ssl bag``: record a simulated scene as a rosbag2, play a bag over DDS, summarise it.

- ``bag record SCENE.yaml -o BAG [--storage mcap|sqlite3] [--chunk-frames 1024]``
- ``bag play BAG [--rate R] [--loop] [--topics T ...] [--start-paused]
  [--wait-for-subscribers N]``
- ``bag info BAG [--json] [--no-verify]``
"""

import argparse
import json


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``record``, ``play`` and ``info`` sub-commands."""
    sub = parser.add_subparsers(dest='bag_command', metavar='{record,play,info}', required=True)
    rec = sub.add_parser('record', help='render a scene YAML and write it as a rosbag2')
    rec.add_argument('scene', help='scene description (YAML, see binaural-ssl simulate)')
    rec.add_argument('-o', '--output', required=True, help='bag directory to create')
    rec.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap',
                     help='storage plugin (default mcap)')
    rec.add_argument('--chunk-frames', type=int, default=1024,
                     help='audio frames per /audio/stereo message (default 1024)')
    rec.add_argument('--joint-state-rate-hz', type=float, default=50.0,
                     help='/joint_states rate (default 50 Hz)')

    play = sub.add_parser('play', help='replay a bag with its timing, publishing /clock')
    play.add_argument('bag', help='bag directory')
    play.add_argument('--rate', type=float, default=1.0, help='speed factor (1.0)')
    play.add_argument('--loop', action='store_true', help='start again at the end')
    play.add_argument('--topics', nargs='+', metavar='TOPIC', help='play only these topics')
    play.add_argument('--start-paused', action='store_true',
                      help='wait until parameter paused of /bag_player is set to false')
    play.add_argument('--wait-for-subscribers', type=int, default=0, metavar='N',
                      help='before playing, wait until every played topic has N subscribers '
                           'and each of their nodes says it is ready (its latched ~/ready)')
    play.add_argument('--wait-topics', nargs='+', metavar='TOPIC',
                      help='topics --wait-for-subscribers applies to (default: all played)')
    play.add_argument('--wait-timeout-s', type=float, default=0.0,
                      help='give up waiting for subscribers after this long (0: never)')
    play.add_argument('--clock-rate-hz', type=float, default=100.0,
                      help='/clock rate between messages (default 100; 0: only at messages)')
    play.add_argument('--no-clock', action='store_true', help='do not publish /clock')
    play.add_argument('--qos', choices=('reliable', 'recorded'), default='reliable',
                      help='offer RELIABLE on every topic (default) or the recorded QoS')
    play.add_argument('--publish-mode', choices=('raw', 'convert'), default='raw',
                      help='publish recorded bytes (default) or deserialize and convert')

    info = sub.add_parser('info', help='summarise a bag (duration, topics, counts, storage)')
    info.add_argument('bag', help='bag directory')
    info.add_argument('--json', action='store_true', help='print the summary as JSON')
    info.add_argument('--no-verify', action='store_true',
                      help='trust the metadata; do not read every message')


def _play(args) -> int:
    """Run the rclpy player in this process."""
    from binaural_ssl.nodes.bag_player import check_playable, RANGES, run
    for name in ('rate', 'wait_for_subscribers', 'clock_rate_hz', 'wait_timeout_s'):
        RANGES[name].check('--' + name.replace('_', '-'), getattr(args, name))
    check_playable(args.bag, args.topics)  # a bad bag fails here, before rclpy starts
    params = {
        'bag': str(args.bag),
        'rate': float(args.rate),
        'loop': bool(args.loop),
        'paused': bool(args.start_paused),
        'publish_clock': not args.no_clock,
        'clock_rate_hz': float(args.clock_rate_hz),
        'wait_for_subscribers': int(args.wait_for_subscribers),
        'wait_timeout_s': float(args.wait_timeout_s),
        'qos': args.qos,
        'publish_mode': args.publish_mode,
    }
    if args.topics:
        params['topics'] = list(args.topics)
    if args.wait_topics:
        params['wait_topics'] = list(args.wait_topics)
    return run(ros_args=['binaural-ssl'], parameters=params)


def _info(args) -> int:
    """Print the summary."""
    from binaural_ssl.bag import bag_info, format_info
    info = bag_info(args.bag, verify=not args.no_verify)
    print(json.dumps(info, indent=1) if args.json else format_info(info))
    return 0


def run(args) -> int:
    """Dispatch to the chosen ``bag`` sub-command."""
    if args.bag_command == 'record':    # renders with the simulator: the lab's
        from binaural_ssl.cli import BAG_RECORD, command_module

        return command_module(BAG_RECORD).record(args)
    return {'play': _play, 'info': _info}[args.bag_command](args)
