"""
The robot split across two machines: ``binaural-ssl benchmark two-machines [--quick]``.

A lab that moves the recognizer to a bigger computer runs the demo's five nodes
(:func:`binaural_ssl.lab.demo.run.collect_demo`) on two hosts. Here the hosts are two Linux
network namespaces joined by a veth pair (``10.77.0.1/24`` and ``.2``): the *robot* runs the
virtual room, the mock neck, the SSL node and the head controller, the *recognizer* runs the
ASR bridge, so the audio crosses the link. DDS is UDPv4 only (``FASTDDS_BUILTIN_TRANSPORTS``,
honoured by Fast DDS 2.14: no shared memory, which would carry the data across namespaces of
one kernel), discovery by multicast on the subnet (``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``,
a multicast route on each end). Every node's ``/proc/PID/maps`` is read to show that none
mapped a Fast DDS shared-memory segment. This process watches from the robot's namespace.

While utterance ``--cut-at`` plays (``--cut-after-s`` into it) the robot's end of the link goes
down for ``--cut-s`` seconds, then up again (its multicast route put back, as a network does).
Printed: the split, each utterance (talker, SSL, what was heard, before / during / after the
cut), the sentences right, the loss counters of the SSL node and the ASR bridge (from their
summaries, and the frame-counter losses split into before, at and after the cut), and what
happened during the cut (SSL estimates and head moves on the robot, results from the
recognizer, the first result after the link came back).

The namespaces are removed at the end, on Ctrl-C and SIGTERM; a run killed outright leaves
them until the next run removes those of dead processes. Needs root (``CAP_NET_ADMIN``) and
iproute2's ``ip``.
"""

import argparse
import contextlib
import ctypes
from dataclasses import asdict, dataclass
import json
import os
from pathlib import Path
import re
import shutil
import signal
import subprocess
import sys
import time

from binaural_ssl.errors import AuditionError, ParameterError
from binaural_ssl.lab.benchmarks import one_line_errors
from binaural_ssl.lab.benchmarks.soak import LOG_LINE, parse_log

RECOGNIZER_NODES = ('asr_bridge_node',)
# UDP only, discovery by multicast on the veth's subnet.
SPLIT_ENV = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET', 'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4'}
PREFIX = 'bssl2m'
ADDRESSES = {'robot': '10.77.0.1/24', 'recognizer': '10.77.0.2/24'}
MULTICAST = '224.0.0.0/4'
CLONE_NEWNET = 0x40000000
# A Fast DDS shared-memory segment (transport or data sharing) in /proc/PID/maps.
SHM_SEGMENT = re.compile(r'/dev/shm/(fastrtps_|fast_datasharing)')
LOST = re.compile(r'lost before this chunk by its frame counter \(\d+ chunks, (\d+) frames lost '
                  r'so far\)')
# After the link comes back, losses counted this long after are the cut's (the first chunk
# through tells what is missing).
CUT_GRACE_S = 3.0


class NamespacesUnavailable(AuditionError):
    """The kernel (or the user's rights) refuse network namespaces or veth pairs."""


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    """Run ``ip ARGS``; raise ``NamespacesUnavailable`` with its first error line."""
    done = subprocess.run(['ip', *args], capture_output=True, text=True, timeout=20)
    if check and done.returncode != 0:
        first = (done.stderr.strip().splitlines() or [f'exit {done.returncode}'])[0]
        raise NamespacesUnavailable(f'ip {" ".join(args)}: {first}')
    return done


def _setns(fd: int) -> None:
    """Move the calling thread into the network namespace open as ``fd``."""
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.setns(fd, CLONE_NEWNET) != 0:
        errno = ctypes.get_errno()
        raise NamespacesUnavailable(f'setns: {os.strerror(errno)}')


def remove_stale() -> list[str]:
    """Remove the namespaces of earlier runs whose process is gone; return their names."""
    removed = []
    listing = _ip('netns', 'list', check=False).stdout.split()
    for name in listing:
        found = re.fullmatch(rf'{PREFIX}-(\d+)-(robot|recognizer)', name)
        if found and not Path(f'/proc/{found.group(1)}').exists():
            _ip('netns', 'del', name, check=False)
            removed.append(name)
    return removed


class TwoMachines:
    """
    Two network namespaces joined by a veth pair, removed on exit (a context manager).

    ``place(launcher)`` prefixes each node's command with ``ip netns exec`` for its side;
    ``robot()`` runs a block with the calling thread in the robot's namespace; ``cut()`` and
    ``restore()`` take the robot's end of the link down and up.
    """

    def __init__(self, tag: int | None = None):
        tag = os.getpid() if tag is None else tag
        self.names = {side: f'{PREFIX}-{tag}-{side}' for side in ADDRESSES}
        # Interface names hold at most 15 characters.
        self.links = {side: f'b2m{tag % 10**7}{side[:3]}' for side in ADDRESSES}
        self.built = []

    def __enter__(self) -> 'TwoMachines':
        """Build the namespaces and the link; on any refusal remove what was built."""
        if shutil.which('ip') is None:
            raise NamespacesUnavailable('the ip command (iproute2) is missing')
        if os.geteuid() != 0:
            raise NamespacesUnavailable('network namespaces need root (CAP_NET_ADMIN)')
        try:
            remove_stale()
            for side, name in self.names.items():
                _ip('netns', 'add', name)
                self.built.append(name)
            robot, recognizer = self.links['robot'], self.links['recognizer']
            _ip('link', 'add', robot, 'type', 'veth', 'peer', 'name', recognizer)
            for side, name in self.names.items():
                link = self.links[side]
                _ip('link', 'set', link, 'netns', name)
                _ip('-n', name, 'addr', 'add', ADDRESSES[side], 'dev', link)
                _ip('-n', name, 'link', 'set', 'lo', 'up')
                self._up(side)
        except BaseException:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc) -> None:
        """Remove the namespaces (their ends of the link go with them)."""
        for name in self.built:
            _ip('netns', 'del', name, check=False)
        self.built = []
        # A veth pair still in this namespace when building stopped half way.
        _ip('link', 'del', self.links['robot'], check=False)

    def _up(self, side: str) -> None:
        """Bring one end up with its multicast route (a link going down drops its routes)."""
        name, link = self.names[side], self.links[side]
        _ip('-n', name, 'link', 'set', link, 'up')
        _ip('-n', name, 'route', 'replace', MULTICAST, 'dev', link)

    def cut(self) -> None:
        """Take the robot's end of the link down."""
        _ip('-n', self.names['robot'], 'link', 'set', self.links['robot'], 'down')

    def restore(self) -> None:
        """Bring the robot's end of the link up again."""
        self._up('robot')

    def side_of(self, node: str) -> str:
        """Return the side a node runs on."""
        return 'recognizer' if node in RECOGNIZER_NODES else 'robot'

    def place(self, launcher) -> None:
        """Run each node of ``launcher`` in its side's namespace."""
        for proc in launcher.processes:
            proc.cmd = ['ip', 'netns', 'exec', self.names[self.side_of(proc.name)], *proc.cmd]

    @contextlib.contextmanager
    def robot(self):
        """Run the block with the calling thread (and threads it starts) on the robot."""
        home = os.open('/proc/thread-self/ns/net', os.O_RDONLY)
        target = os.open(f'/run/netns/{self.names["robot"]}', os.O_RDONLY)
        try:
            _setns(target)
            yield
        finally:
            _setns(home)
            os.close(home)
            os.close(target)


def unavailable() -> str | None:
    """Return why two namespaces joined by a veth pair cannot be built here, or None."""
    try:
        with TwoMachines(tag=os.getpid() % 10**7):
            return None
    except NamespacesUnavailable as exc:
        return str(exc)


def shm_segments(pid: int) -> int | None:
    """Return how many Fast DDS shared-memory segments ``pid`` maps (None if it is gone)."""
    try:
        return sum(1 for line in Path(f'/proc/{pid}/maps').read_text().splitlines()
                   if SHM_SEGMENT.search(line))
    except OSError:
        return None


@dataclass
class CutRecord:
    """When the link went down and up, in the demo's times (s since its start)."""

    at_utterance: int
    down_s: float | None = None
    up_s: float | None = None


class Cut:
    """The demo's watch: cut the link during one utterance, restore it; check shared memory."""

    def __init__(self, net: TwoMachines, *, at_utterance: int, after_s: float, length_s: float):
        self.net = net
        self.after_s = after_s
        self.length_s = length_s
        self.record = CutRecord(at_utterance=at_utterance)
        self.launcher = None
        self.shm: dict[str, int | None] = {}

    def place(self, launcher) -> None:
        """Put the nodes in their namespaces; keep the launcher for the shared-memory check."""
        self.net.place(launcher)
        self.launcher = launcher

    def __call__(self, monitor) -> None:
        """Run every 0.1 s while the demo runs."""
        with monitor.lock:
            starts = [t for t, _ in monitor.timeline.utterances]
        now_s = monitor.now_s()
        if starts and not self.shm:
            # Discovery and the first audio are done: every transport is open by now.
            self.shm = {p.name: shm_segments(p.pid) for p in self.launcher.processes}
            self.shm['monitor (this process)'] = shm_segments(os.getpid())
        record = self.record
        if record.down_s is None and len(starts) >= record.at_utterance and \
                now_s - starts[record.at_utterance - 1] >= self.after_s:
            self.net.cut()
            record.down_s = now_s
        elif record.down_s is not None and record.up_s is None and \
                now_s - record.down_s >= self.length_s:
            record.up_s = now_s
            self.net.restore()


def phase_of(t_s: float, cut: CutRecord, *, grace_s: float = 0.0) -> str:
    """Return 'before', 'cut' or 'after': where ``t_s`` falls against the cut."""
    if cut.down_s is None or t_s < cut.down_s:
        return 'before'
    if cut.up_s is None or t_s <= cut.up_s + grace_s:
        return 'cut'
    return 'after'


def losses_by_phase(lines, cut: CutRecord, *, t0_s: float, totals: dict) -> dict:
    """
    Return ``{node: {phase: frames}}``: the frame-counter losses before, at and after the cut.

    From the running total in each node's loss warnings (throttled to one per 2 s, so a loss
    just before the cut may count at it) and ``totals`` (``{node: lost_frames}`` of the
    summaries): the last total before the cut, the growth until ``CUT_GRACE_S`` after it, the
    rest after.
    """
    seen = {}
    for raw in lines:
        match = LOG_LINE.match(raw.rstrip('\n'))
        if match is None or match.group('level') != 'WARN':
            continue
        lost = LOST.search(match.group('message'))
        if lost:
            phase = phase_of(float(match.group('stamp')) - t0_s, cut, grace_s=CUT_GRACE_S)
            marks = seen.setdefault(match.group('proc'), {'before': 0, 'cut': 0})
            if phase in marks:
                marks[phase] = max(marks[phase], int(lost.group(1)))
    out = {}
    for node, total in totals.items():
        marks = seen.get(node, {'before': 0, 'cut': 0})
        at_cut = max(marks['cut'], marks['before'])
        out[node] = {'before': marks['before'], 'cut': at_cut - marks['before'],
                     'after': max(0, total - at_cut)}
    return out


def utterance_rows(summaries, timeline, cut: CutRecord) -> list[dict]:
    """
    Return one row per utterance: its summary, where it fell and how it was answered.

    The demo gives each result to the one utterance it overlaps most; an utterance left
    without one that a ``dropped`` result (a lost span) overlaps is dropped for its reason.
    """
    drops = [r for _, r in timeline.asr if r.get('status') == 'dropped']
    rows = []
    for s in summaries:
        if cut.down_s is not None and s.start_s < (cut.up_s or s.end_s) and \
                s.end_s > cut.down_s:
            when = 'cut'
        else:
            when = phase_of(s.start_s, cut)
        row = {**asdict(s), 'when': when, 'correct': s.correct, 'reason': None}
        for result in drops:
            if row['status'] in ('none', 'dropped') and \
                    result['start_s'] < s.end_s and result['end_s'] > s.start_s:
                row.update(status='dropped', reason=result['reason'])
        rows.append(row)
    return rows


def during_cut(timeline, cut: CutRecord) -> dict:
    """Return what the robot did, and what came from the recognizer, while the link was down."""
    if cut.down_s is None:
        return {}
    up_s = cut.up_s if cut.up_s is not None else float('inf')
    yaws = [y for t, y in timeline.yaw if cut.down_s <= t <= up_s]
    results = [(t, r) for t, r in timeline.asr if cut.down_s <= t <= up_s]
    after = [(t, r) for t, r in timeline.asr if t > up_s]
    # Recognized while the link was down (the monitor's times), delivered once it was back.
    held = [t - up_s for t, r in after
            if isinstance(r.get('recognition_finished_at'), float)
            and cut.down_s <= r['recognition_finished_at'] <= up_s]
    return {'down_s': cut.down_s, 'up_s': cut.up_s,
            'ssl_estimates': sum(cut.down_s <= t <= up_s for t, _, _ in timeline.ssl),
            'head_moved_deg': max(yaws) - min(yaws) if yaws else None,
            'results_received': len(results), 'results_held': len(held),
            'held_delivered_s': max(held) if held else None,
            'first_result_after_s': after[0][0] - up_s if after else None,
            'first_result_after': after[0][1].get('reason') or after[0][1].get('sentence')
            if after else None}


def format_report(run: dict) -> str:
    """Return the printed figures of a run (see the module docstring)."""
    lines = ['split: ' + '; '.join(
        f'{side} {run["namespaces"][side]} ({ADDRESSES[side]}): {", ".join(nodes)}'
        for side, nodes in run['sides'].items()),
        'DDS: UDPv4 only (FASTDDS_BUILTIN_TRANSPORTS=UDPv4), discovery SUBNET; Fast DDS '
        'shared-memory segments mapped: ' + ', '.join(
            f'{name} {"-" if n is None else n}' for name, n in run['shm'].items())
        + ('' if run['shm'] else 'not read (no utterance started)')]
    cut = run['cut']
    for i, row in enumerate(run['utterances'], 1):
        heard = f'"{row["recognized"]}"' if row['recognized'] else \
            f'({row["reason"] or row["status"]})'
        mark = 'OK ' if row['correct'] else ('-- ' if row['recognized'] is None else 'ERR')
        talker, ssl = row['true_azimuth_deg'], row['estimated_azimuth_deg']
        lines.append(
            f'{i:2d}. t={row["start_s"]:5.1f}s {row["when"]:6s} talker '
            f'{"-" if talker is None else f"{talker:+.0f}"} deg, SSL '
            f'{"-" if ssl is None else f"{ssl:+.1f}"} deg, lock '
            f'{"-" if row["iterations_to_lock"] is None else row["iterations_to_lock"]} | '
            f'{mark} {heard} (said "{row["true_sentence"]}")')
    by_when = {}
    for row in run['utterances']:
        right, total = by_when.get(row['when'], (0, 0))
        by_when[row['when']] = (right + row['correct'], total + 1)
    lines.append('sentences right: ' + ', '.join(
        f'{right}/{total} {when}' for when, (right, total) in by_when.items()))
    statuses = {'accepted': 0, 'confirm': 0, 'rejected': 0, 'dropped': 0, 'none': 0}
    for row in run['utterances']:
        statuses[row['status']] = statuses.get(row['status'], 0) + 1
    lines.append(f'{len(run["utterances"])} utterances: ' + ', '.join(
        f'{n} {status}' for status, n in statuses.items())
        + f' (none: no result, no reason); {len(run["results"])} /asr/result received')
    log = run['log']
    ssl, asr, room = log['ssl'], log['asr'], log['room']
    lines.append('loss counters: ' + '; '.join([
        'virtual room ' + (f'{room["skipped"]} chunks skipped (behind real time)'
                           if room else 'no summary'),
        'ssl_node ' + (f'{ssl["lost_chunks"]} chunks ({ssl["lost_frames"]} frames) lost, '
                       f'{ssl.get("estimated", 0)} frames estimated lost, {ssl["gaps"]} gaps'
                       if ssl else 'no summary'),
        'asr_bridge_node ' + (f'{asr["lost_chunks"]} chunks ({asr["lost_frames"]} frames) '
                              f'lost, {asr["estimated_lost_frames"]} frames estimated lost, '
                              f'{asr["dropped_malformed"]} malformed' if asr else 'no summary')]))
    lines.append('frames lost by the frame counter (before / at the cut / after): ' + (
        '; '.join(f'{node} {p["before"]} / {p["cut"]} / {p["after"]}'
                  for node, p in run['losses'].items()) or 'none'))
    seen = run['during_cut']
    if seen:
        first = seen['first_result_after_s']
        lines.append(
            f'the cut: link down at t={seen["down_s"]:.1f}s for '
            f'{seen["up_s"] - seen["down_s"]:.1f} s (during utterance {cut["at_utterance"]}); '
            f'meanwhile the robot published {seen["ssl_estimates"]} SSL estimates, its head '
            f'moved {seen["head_moved_deg"] or 0:.0f} deg, {seen["results_received"]} results '
            f'came from the recognizer ({seen["results_held"]} recognized meanwhile arrived '
            'when it was back' + ('' if seen['held_delivered_s'] is None else
                                  f', the last {seen["held_delivered_s"]:.1f} s after')
            + '); first result after the link came back: '
            + ('none' if first is None else
               f'{first:.1f} s later ({seen["first_result_after"]})'))
    else:
        lines.append('the cut: not made (the run ended before utterance '
                     f'{cut["at_utterance"]})')
    lines.append(f'node warnings: {dict(log["warnings"])}, errors: {dict(log["errors"])}, '
                 f'tracebacks: {dict(log["tracebacks"])}')
    return '\n'.join(lines)


def run_two_machines(options, *, cut_at: int, cut_after_s: float, cut_s: float) -> dict:
    """Run the demo split over two namespaces with one cut; return the figures."""
    from binaural_ssl.lab.demo.run import collect_demo

    out_dir = Path(options.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t0_s = time.time()
    with TwoMachines() as net:
        cut = Cut(net, at_utterance=cut_at, after_s=cut_after_s, length_s=cut_s)
        with open(out_dir / 'demo.txt', 'w', buffering=1) as demo_log, net.robot():
            result = collect_demo(options, stream=demo_log, show_status=False, t0_s=t0_s,
                                  ros_env=SPLIT_ENV, place=cut.place, watch=cut)
        namespaces = dict(net.names)
    lines = (out_dir / 'nodes.log').read_text(errors='replace').splitlines()
    log = parse_log(lines)
    return {
        'namespaces': namespaces,
        'sides': {side: [p.name for p in cut.launcher.processes if net.side_of(p.name) == side]
                  for side in ADDRESSES},
        'shm': cut.shm, 'cut': asdict(cut.record), 'failure': result.failure,
        'utterances': utterance_rows(result.summaries, result.timeline, cut.record),
        'results': [r for _, r in result.timeline.asr],
        'losses': losses_by_phase(lines, cut.record, t0_s=t0_s, totals={
            name: log[key]['lost_frames'] for name, key in (('ssl_node', 'ssl'),
                                                            ('asr_bridge_node', 'asr'))
            if 'lost_frames' in log[key]}),
        'during_cut': during_cut(result.timeline, cut.record),
        'log': {**log, 'warning_texts': {p: dict(c) for p, c in log['warning_texts'].items()}},
        'wall_s': time.time() - t0_s}


def _interrupt(signum, frame):
    raise KeyboardInterrupt


@one_line_errors('benchmark two-machines')
def main(argv: list[str] | None = None) -> int:
    """Run the split loop with one cut, print the figures; 1 when it stopped early."""
    from binaural_ssl.lab.demo.run import DemoOptions, private_domain_id

    parser = argparse.ArgumentParser(prog='binaural-ssl benchmark two-machines',
                                     description=__doc__.split('\n\n')[0])
    parser.add_argument('--quick', action='store_true',
                        help='6 utterances from 3 loudspeakers, the cut during the third')
    parser.add_argument('--cut-at', type=int, default=None,
                        help='cut the link during this utterance (1-based; default: the '
                             'middle one)')
    parser.add_argument('--cut-after-s', type=float, default=1.0,
                        help='into the utterance when the link goes down (s)')
    parser.add_argument('--cut-s', type=float, default=5.0, help='how long the link is down')
    parser.add_argument('--engine', default=None,
                        help="the ASR bridge's recognizer (default: the demo's)")
    parser.add_argument('--out-dir', default='out/benchmarks/two-machines',
                        help='where nodes.log, demo.txt and the plot go')
    parser.add_argument('--json', default=None, help='also write the figures to this file')
    args = parser.parse_args(argv)
    exported = os.environ.get('ROS_DOMAIN_ID') or str(private_domain_id())
    if not exported.isdigit():
        raise ParameterError(f'ROS_DOMAIN_ID must be a number, got {exported!r}')
    options = DemoOptions(out_dir=args.out_dir, quick=args.quick,
                          utterances_per_speaker=2 if args.quick else 3, domain_id=int(exported),
                          **({} if args.engine is None else {'engine': args.engine}))
    total = len(options.sequence) * options.per_speaker
    cut_at = args.cut_at if args.cut_at is not None else total // 2
    if not 1 <= cut_at <= total or args.cut_s <= 0 or args.cut_after_s < 0:
        parser.error(f'--cut-at must be between 1 and {total}, --cut-s > 0 and '
                     '--cut-after-s >= 0')
    print(f'benchmark two-machines: {total} utterances, the link cut {args.cut_s:g} s during '
          f'utterance {cut_at}; ROS_DOMAIN_ID={options.domain_id}; node logs in '
          f'{Path(args.out_dir) / "nodes.log"}', flush=True)
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        run = run_two_machines(options, cut_at=cut_at, cut_after_s=args.cut_after_s,
                               cut_s=args.cut_s)
    finally:
        signal.signal(signal.SIGTERM, previous)
    print(format_report(run), flush=True)
    print(f'wall time {run["wall_s"]:.0f} s; 1-min load {os.getloadavg()[0]:.1f} on '
          f'{os.cpu_count()} cores', flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(run, indent=1, default=str))
    if run['failure']:
        print(f'benchmark two-machines: stopped early: {run["failure"]}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
