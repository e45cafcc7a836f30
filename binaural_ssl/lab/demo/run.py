"""
The closed-loop demo: virtual room + mock neck + SSL + head controller (listen) + ASR bridge.

Each node runs as its own process (``binaural_ssl.launch.Launcher``) on a private
``ROS_DOMAIN_ID`` with discovery limited to this machine; their logs go to
``<out_dir>/nodes.log``. A talker speaks from several loudspeakers in turn; this process
watches the topics (:class:`DemoMonitor`), shows a live one-line status, and at the end
prints a summary per utterance and writes ``summary.txt``, ``summary.json`` and
``timeline.png`` to ``out_dir``. Times are seconds since the ``binaural-ssl demo`` command
started (:func:`run_demo`).

Start-up: the nodes are launched first, and this process sets up rclpy and its monitor while
they load. The room starts the talker once ``/audio/stereo`` has its two subscribers: the SSL
node subscribes after its model loaded; the ASR bridge once it can read the audio (its
detector built), and it queues what it hears until its recognizer is built. The first sentence
follows a short lead-in of fan noise.
"""

from dataclasses import asdict, dataclass
import json
import os
from pathlib import Path
import sys
import threading
import time

from binaural_ssl.control.config import LISTENING_POLICIES, MODES
from binaural_ssl.errors import AuditionError, ParameterError
from binaural_ssl.lab.demo.timeline import (format_summary, plot_timeline, status_line, summarize,
                                            Timeline)
from binaural_ssl.speech import POLICIES
from binaural_ssl.speech.engines import DEFAULT_ENGINE

FULL_SEQUENCE = (6, 2, 10, 4, 8)        # loudspeakers at 0, -60, +60, -30, +30 deg
QUICK_SEQUENCE = (8, 2, 10)             # +30, -60, +60 deg
# The lab's node: run as a module, so that it starts wherever its console script is not.
VIRTUAL_ROOM_MODULE = 'binaural_ssl.lab.virtual_room_node'
# No utterance lasts this long: a playlist that stops being announced has ended or hung.
ANNOUNCE_TIMEOUT_S = 60.0
# After the last utterance, the nodes run on while results keep coming (each within 20 s of the
# one before), up to this long: a recognizer with a backlog answers it all.
DRAIN_LIMIT_S = 900.0
# The demo's DDS: discovery on this machine only (a private ROS_DOMAIN_ID beside it).
LOCAL_DISCOVERY = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
NODES = ('mock_neck_node', 'virtual_room_node', 'ssl_node', 'head_controller_node',
         'asr_bridge_node')


@dataclass(frozen=True)
class DemoOptions:
    """What the demo runs; see ``binaural-ssl demo --help``."""

    out_dir: str = 'out/demo'
    quick: bool = False
    mode: str = 'listen'
    speaker_sequence: tuple[int, ...] | None = None
    utterances_per_speaker: int | None = None
    seed: int = 0
    domain_id: int | None = None
    startup_timeout_s: float = 60.0
    listening_offset_deg: float = 50.0
    listening_policy: str = 'offset'  # listen mode: the offset or the predicted-SNR yaw
    model_path: str = ''
    rt60_s: float | None = None       # None: the virtual room's configured reverberation
    controller_params: tuple = ()     # extra (name, value) parameters of the head controller
    engine: str = DEFAULT_ENGINE      # the ASR bridge's recognizer (speech.engines.ENGINES)
    channel: str = 'louder'           # the ASR bridge's ear policy (speech.channels.POLICIES)
    room_params: tuple = ()           # extra (name, value) parameters of the virtual room
    ssl_params: tuple = ()            # extra (name, value) parameters of the SSL node
    bridge_params: tuple = ()         # extra (name, value) parameters of the ASR bridge

    def __post_init__(self) -> None:
        """Validate the choices."""
        if self.mode not in MODES:
            raise ParameterError(f'mode must be one of {", ".join(MODES)}, got {self.mode!r}')
        if self.listening_policy not in LISTENING_POLICIES:
            raise ParameterError(f'listening policy must be one of '
                                 f'{", ".join(LISTENING_POLICIES)}, got {self.listening_policy!r}')
        if self.channel not in POLICIES:
            raise ParameterError(f'channel must be one of {", ".join(POLICIES)}, '
                                 f'got {self.channel!r}')
        if self.domain_id is not None and not 0 <= self.domain_id <= 232:
            raise ParameterError(f'domain id must be between 0 and 232, got {self.domain_id}')
        if self.utterances_per_speaker is not None and self.utterances_per_speaker < 1:
            raise ParameterError('utterances per speaker must be at least 1, got '
                                 f'{self.utterances_per_speaker}')
        whisper_model = dict(self.bridge_params).get('whisper_model_path')
        if whisper_model:     # checked before five nodes start, not by the bridge after them
            from binaural_ssl.model_files import whisper_model_folder

            whisper_model_folder(whisper_model)

    @property
    def sequence(self) -> tuple[int, ...]:
        """Return the loudspeaker indices the talker uses, in turn."""
        if self.speaker_sequence is not None:
            return tuple(self.speaker_sequence)
        return QUICK_SEQUENCE if self.quick else FULL_SEQUENCE

    @property
    def per_speaker(self) -> int:
        """Return the utterances spoken from each loudspeaker."""
        if self.utterances_per_speaker is not None:
            return self.utterances_per_speaker
        return 3 if self.quick else 4


def private_domain_id() -> int:
    """Return a ROS_DOMAIN_ID in 150..229 that no other run on this machine holds."""
    from binaural_ssl.launch.domains import reserve_domain_id

    return reserve_domain_id(150, 229)


def build_launcher(options: DemoOptions, *, env: dict, log):
    """Return a Launcher holding the five nodes of the demo."""
    from binaural_ssl.launch import Launcher

    launcher = Launcher(env=env, out=log)
    launcher.add_node('mock_neck_node', required=True)
    launcher.add_node('virtual_room_node', module=VIRTUAL_ROOM_MODULE, required=True, params={
        'speaker_sequence': list(options.sequence),
        'utterances_per_speaker': options.per_speaker,
        'gap_s': 0.6,
        # Fan noise before the first sentence: the detector's and the SSL gate's noise floors
        # settle on it, and chunks a just-matched subscriber misses are noise, not speech.
        'start_delay_s': 1.0,
        # The SSL node (subscribes once its model is loaded) and the ASR bridge.
        'min_subscribers': 2,
        'seed': options.seed,
        **({} if options.rt60_s is None else {'rt60_s': float(options.rt60_s)}),
        **dict(options.room_params),
    })
    # min_confidence 0.6: the onset and tail windows of each utterance (mostly fan noise)
    # give erratic estimates, many with a confidence below 0.6; they must not steer the head.
    launcher.add_node('ssl_node', required=True, params={'model_path': options.model_path,
                                                         'min_confidence': 0.6,
                                                         **dict(options.ssl_params)})
    launcher.add_node('head_controller_node', required=True, params={
        'mode': options.mode, 'listening_offset_deg': options.listening_offset_deg,
        'listening_policy': options.listening_policy, **dict(options.controller_params)})
    # The deepest queue: on a busy machine decoding lags (a backlog of 40 utterances was
    # seen), and an evaluation wants every sentence recognized, late or not.
    launcher.add_node('asr_bridge_node', required=True,
                      params={'queue_size': 100, 'engine': options.engine,
                              'channel': options.channel, **dict(options.bridge_params)})
    return launcher


class _Status:
    """Print a live status line: rewritten in place on a terminal, every 5 s otherwise."""

    def __init__(self, stream):
        self.stream = stream
        self.tty = stream.isatty()
        self._last = 0.0

    def show(self, text: str) -> None:
        if self.tty:
            self.stream.write('\r' + text.ljust(150)[:150])
            self.stream.flush()
        elif time.monotonic() - self._last > 5.0:
            self._last = time.monotonic()
            print(text, file=self.stream, flush=True)

    def done(self) -> None:
        if self.tty:
            self.stream.write('\n')
            self.stream.flush()


@dataclass
class DemoResult:
    """What a demo run produced: the timeline, its summary and CPU use per node."""

    timeline: object
    summaries: list
    cpu: dict            # process -> {'cpu_s', 'wall_s', 'percent'} from the first utterance
    failure: str | None


def read_cpu_s(pid: int) -> float | None:
    """Return the user + system CPU time (s) of a process from /proc, None if gone."""
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def recognizer_children(pid: int) -> list[int]:
    """Return the recognizer processes of ASR bridge ``pid`` (``ps --ppid``, not the tracker)."""
    found = []
    for stat in Path('/proc').glob('[0-9]*/stat'):
        try:
            ppid = int(stat.read_text().rsplit(')', 1)[1].split()[1])
            command = (stat.parent / 'cmdline').read_bytes()
        except (OSError, ValueError, IndexError):
            continue
        if ppid == pid and b'spawn_main' in command:
            found.append(int(stat.parent.name))
    return found


RECOGNIZER = 'asr_bridge_node (recognizer)'


class CpuMeter:
    """
    CPU use of the node processes over an interval: from ``begin`` to ``percent``.

    The ASR bridge's recognizer process (a child, invisible in the node's own figures)
    counts as ``RECOGNIZER``.
    """

    def __init__(self, launcher) -> None:
        self.launcher = launcher
        self.started: tuple[dict, float] | None = None

    def _sample(self) -> dict:
        used = {p.name: read_cpu_s(p.pid) for p in self.launcher.processes}
        for proc in self.launcher.processes:
            if proc.name == 'asr_bridge_node':
                children = [read_cpu_s(pid) for pid in recognizer_children(proc.pid)]
                if children and None not in children:
                    used[RECOGNIZER] = sum(children)
        return used

    def begin(self) -> None:
        """Start the interval (once)."""
        if self.started is None:
            self.started = (self._sample(), time.monotonic())

    def percent(self) -> dict:
        """Return ``{process: {'cpu_s', 'wall_s', 'percent'}}`` since ``begin``."""
        if self.started is None:
            return {}
        start, start_wall = self.started
        wall = time.monotonic() - start_wall
        out = {}
        for name, used in self._sample().items():
            if used is not None and start.get(name) is not None and wall > 0:
                out[name] = {'cpu_s': used - start[name], 'wall_s': wall,
                             'percent': 100.0 * (used - start[name]) / wall}
        return out


def run_demo(options: DemoOptions, *, stream=None) -> int:
    """Run the demo (times from this process's start); return 0 when all was summarized."""
    from binaural_ssl.nodes.startup import process_start_time_s

    result = collect_demo(options, stream=stream, t0_s=process_start_time_s())
    if result.failure:
        raise AuditionError(f'the demo stopped early: {result.failure} '
                            f'(see {Path(options.out_dir) / "nodes.log"})')
    return 0


def _start_monitor(domain_id: int, t0_s: float):
    """Start the demo's monitor node on its own context and thread; return all three."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from binaural_ssl.lab.demo.monitor import DemoMonitor

    context = Context()
    # Ctrl-C must reach this process's main thread (KeyboardInterrupt), not only shut down
    # the monitor's context while the wait loop goes on.
    rclpy.init(context=context, domain_id=domain_id,
               signal_handler_options=SignalHandlerOptions.NO)
    executor = SingleThreadedExecutor(context=context)
    monitor = DemoMonitor(t0_s=t0_s, context=context)
    executor.add_node(monitor)

    def spin() -> None:
        try:
            executor.spin()
        except Exception as exc:   # noqa: B902 - reported by the wait loop, not lost
            monitor.failure = f'the demo monitor stopped: {type(exc).__name__}: {exc}'

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    return monitor, executor, spinner


def _stop_monitor(monitor, executor, spinner) -> None:
    import rclpy

    executor.shutdown(timeout_sec=2.0)
    spinner.join(timeout=5.0)
    monitor.destroy_node()
    rclpy.try_shutdown(context=monitor.context)


def collect_demo(options: DemoOptions, *, stream=None, show_status: bool = True,
                 t0_s: float | None = None, ros_env: dict | None = None, place=None,
                 watch=None) -> DemoResult:
    """
    Run the demo, print and write its summary and plot; return what was measured.

    Times in the timeline are seconds since ``t0_s`` (wall clock; default: now).
    ``ros_env`` is the DDS environment of the nodes and of this process's monitor (default
    ``LOCAL_DISCOVERY``); ``place(launcher)`` may change the nodes' commands before they start
    and ``watch(monitor)`` runs every 0.1 s while the demo runs (the two-machines benchmark
    puts the nodes in network namespaces and cuts the link between them).
    """
    t0_s = time.time() if t0_s is None else t0_s
    stream = stream or sys.stdout
    out_dir = Path(options.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    domain_id = options.domain_id if options.domain_id is not None else private_domain_id()
    ros_env = LOCAL_DISCOVERY if ros_env is None else ros_env
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), **ros_env)
    env.pop('ROS_LOCALHOST_ONLY', None)
    os.environ.update(ros_env)
    n_utterances = len(options.sequence) * options.per_speaker
    print(f'binaural-ssl demo: {n_utterances} utterances from loudspeakers '
          f'{list(options.sequence)}, head in {options.mode} mode, recognizer '
          f'{options.engine}, ROS_DOMAIN_ID={domain_id}; '
          f'node logs in {out_dir / "nodes.log"}', file=stream, flush=True)

    log = open(out_dir / 'nodes.log', 'w', buffering=1)
    launcher = build_launcher(options, env=env, log=log)
    if place is not None:
        place(launcher)
    status = _Status(stream if show_status else open(os.devnull, 'w'))
    failure = None
    cpu = {}
    running = None
    try:
        launcher.start()
        meter = CpuMeter(launcher)
        running = _start_monitor(domain_id, t0_s)
        failure = _wait_until_done(options, launcher, running[0], status, n_utterances,
                                   on_first_utterance=meter.begin, on_tick=watch)
        cpu = meter.percent()
    except KeyboardInterrupt:
        failure = 'interrupted'
    finally:
        status.done()
        launcher.stop()
        if running is not None:
            _stop_monitor(*running)
        log.close()

    end_s = time.time() - t0_s
    timeline = Timeline()
    if running is not None:
        with running[0].lock:
            timeline = running[0].timeline
    summaries = summarize(timeline, end_s=end_s, mode=options.mode,
                          listening_offset_deg=options.listening_offset_deg)
    text = format_summary(summaries) if summaries else 'no utterance was played'
    print(text, file=stream, flush=True)
    (out_dir / 'summary.txt').write_text(text + '\n')
    (out_dir / 'summary.json').write_text(json.dumps(
        {'options': asdict(options), 'cpu': cpu,
         'utterances': [asdict(s) for s in summaries]}, indent=1))
    (out_dir / 'timeline.json').write_text(json.dumps(asdict(timeline)))
    plot_timeline(timeline, summaries, out_dir / 'timeline.png')
    print(f'plot: {out_dir / "timeline.png"}; summary: {out_dir / "summary.txt"}',
          file=stream, flush=True)
    return DemoResult(timeline=timeline, summaries=summaries, cpu=cpu, failure=failure)


def playlist_answered(timeline, now_s: float) -> bool:
    """
    Tell whether the demo may end after its last utterance started.

    Done when every utterance overlaps a result (one result may answer two the detector
    merged, or a lost span); or when no result came for 20 s (counted from the last utterance
    while none came at all); or after ``DRAIN_LIMIT_S``. Recognition lags on a busy machine
    (a backlog of minutes was seen): while results keep coming, the nodes are not stopped.
    """
    last_start = timeline.utterances[-1][0]
    since = now_s - last_start
    spans = []
    for _, result in timeline.asr:
        try:
            spans.append((float(result['start_s']), float(result['end_s'])))
        except (KeyError, TypeError, ValueError):
            continue
    starts = [t for t, _ in timeline.utterances]
    ends = starts[1:] + [float('inf')]
    answered = all(any(r_start < end and r_end > start for r_start, r_end in spans)
                   for start, end in zip(starts, ends))
    last_result = max([timeline.asr[-1][0], last_start] if timeline.asr else [last_start])
    return (answered and since > 3.0) or since > DRAIN_LIMIT_S or \
        (since > 8.0 and now_s - last_result > 20.0)


def _wait_until_done(options, launcher, monitor, status, n_utterances, *,
                     on_first_utterance=None, on_tick=None) -> str | None:
    """Show the status until every utterance was played and heard; return a failure or None."""
    started = time.monotonic()
    while True:
        time.sleep(0.1)
        if on_tick is not None:
            on_tick(monitor)
        dead = [p.name for p in launcher.processes if not p.running()]
        if dead:
            return f'{", ".join(dead)} exited'
        if monitor.failure is not None:
            return monitor.failure
        with monitor.lock:
            timeline = monitor.timeline
            now_s = monitor.now_s()
            status.show(status_line(timeline, now_s, total_utterances=n_utterances))
            played = len(timeline.utterances)
            last_start = timeline.utterances[-1][0] if played else None
            done = played >= n_utterances and playlist_answered(timeline, now_s)
        if played == 0 and time.monotonic() - started > options.startup_timeout_s:
            return f'no utterance started within {options.startup_timeout_s:.0f} s'
        if played and on_first_utterance is not None:
            on_first_utterance()
        if played and played < n_utterances and now_s - last_start > ANNOUNCE_TIMEOUT_S:
            return (f'{played} of {n_utterances} utterances were announced on '
                    f'/scene/utterance, none for {ANNOUNCE_TIMEOUT_S:.0f} s')
        if done:
            return None
