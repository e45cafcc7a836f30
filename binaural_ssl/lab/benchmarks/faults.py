"""
Hostile inputs and failures, one row each: ``binaural-ssl benchmark faults [--mutations]``.

Every case runs a real command (``binaural-ssl localize / recognize / bag info``, or a node
over DDS) in its own process with a time limit, on files this script makes in a temporary
folder, and holds only when the command ends in time, prints no traceback and answers exactly
as it should: the exit code, the one line it prints (its content, not only that there is
one) and the results (the talker's azimuth, the counts). The node cases: an ASR bridge fed
seven utterances whose recognizer is killed twice and which is then stopped by SIGINT (every
utterance gets one result: those sent while it was down are recognized by the restarted
recognizer, the one being decoded at SIGINT is drained, the rest are dropped with the
shutdown reason, all within 2 s, exit 0), and ``ssl_node`` fed chunks whose frame counter
skips three and then a burst that overflows its queue (its summary accounts for every chunk
sent). Printed: one row per case, then the totals of hangs, tracebacks and wrong outcomes
(all 0 when the package holds).

``--mutations`` proves that each case can fail: for each case, a small deliberate break of
the code it guards (``Case.mutations``: one function recompiled with a piece of its source
replaced, in the case's process only; no file is touched) is applied and the case must not
hold. Printed: case, mutation, whether the case failed. The node cases use the exported
``ROS_DOMAIN_ID`` when there is one, else one of their own.
"""

import argparse
from dataclasses import dataclass, field, replace
import json
import os
from pathlib import Path
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import Callable

from binaural_ssl.lab.benchmarks import one_line_errors
from binaural_ssl.lab.benchmarks.mutation import mutate, Mutation, python_command
from binaural_ssl.lab.demo.run import recognizer_children
import numpy as np

TIMEOUT_S = 120.0
FIFO_HANG_S = 30.0     # a mutant of a FIFO case reads the FIFO: blocked that long, it hangs
TALKER_DEG = 30.0
LOSS_CHUNK = 1024
LOSS_PACED = 20
LOSS_SKIPPED = (7, 12, 13)   # chunk slots whose counter values are never sent
LOSS_BURST = 300
MODELS = Path(__file__).resolve().parents[2] / 'data' / 'models'
SHUTTING_DOWN = 'dropped: the node is shutting down'


@dataclass(frozen=True)
class Case:
    """
    One row: a CLI command (``args``) or a node run (``run``), and what it must answer.

    A CLI case holds when it exits with ``code``, its last stderr line starts with ``line``
    (``''``: nothing on stderr; with ``code`` 1 that line is all it prints) and ``results``
    (given stdout: ``(held, what)``) holds. ``run(mutation, timeout_s)`` returns a row itself.
    ``mutations``: breaks of the code the case guards, each of which must make it fail;
    ``fifo``: its input is a FIFO, which a mutant blocks on (a hang after ``FIFO_HANG_S``).
    """

    name: str
    mutations: tuple[Mutation, ...]
    args: tuple[str, ...] = ()
    code: int = 1
    line: str = ''
    results: Callable[[str], tuple[bool, str]] | None = None
    run: Callable[..., dict] | None = field(default=None, compare=False)
    fifo: bool = False


def make_files(folder: Path) -> dict[str, Path]:
    """Write the hostile inputs (and the good ones) into ``folder``; return them by name."""
    import soundfile

    from binaural_ssl.audio import write_wav

    files = {}
    talker = talker_audio(0)
    files['good'] = folder / 'good.wav'
    write_wav(files['good'], talker, 16000)
    files['mono'] = folder / 'mono.wav'
    soundfile.write(str(files['mono']), talker[:, 0], 16000)
    files['nan'] = folder / 'nan.wav'
    bad = talker.copy()
    bad[100, 0] = np.nan
    soundfile.write(str(files['nan']), bad, 16000, subtype='FLOAT')
    files['empty'] = folder / 'empty.wav'
    soundfile.write(str(files['empty']), np.zeros((0, 2), np.float32), 16000)
    files['rate'] = folder / 'rate_4k.wav'
    soundfile.write(str(files['rate']), talker[::4], 4000)
    files['silence'] = folder / 'silence.wav'
    write_wav(files['silence'], np.zeros((32000, 2), np.float32), 16000)
    files['clipped'] = folder / 'clipped.wav'      # 10x too loud: many samples at full scale
    write_wav(files['clipped'], np.clip(10.0 * talker, -1.0, 1.0), 16000)
    files['text'] = folder / 'text.wav'
    files['text'].write_text('not audio\n', encoding='utf-8')
    files['fifo'] = folder / 'fifo.wav'
    os.mkfifo(files['fifo'])
    files['cjk'] = folder / 'cjk.txt'          # a good line first: only the CJK one is refused
    files['cjk'].write_text('pick up the red ball\n猫が好き\n', encoding='utf-8')
    files['latin1'] = folder / 'latin1.txt'
    files['latin1'].write_bytes('caf\xe9 au lait\n'.encode('latin-1'))
    files['jsgf'] = folder / 'grammar.txt'
    files['jsgf'].write_text('#JSGF V1.0;\ngrammar g;\npublic <s> = turn left;\n',
                             encoding='utf-8')
    # Model files: a NaN gain, arrays in another folder (the shipped ones: loadable if the
    # path were followed), deep nesting, a 5000-digit number, a huge declared array.
    source = json.loads((MODELS / 'kemar_16k.json').read_text(encoding='utf-8'))
    shutil.copy(MODELS / 'kemar_16k.npz', folder / 'kemar_16k.npz')
    for name, edit in (('nan_gain', {'softmax_gain': float('nan')}),
                       ('far_arrays', {'arrays': str(MODELS / 'kemar_16k.npz')}),
                       ('huge_npy', {'arrays': 'huge.npz'})):
        files[name] = folder / f'{name}.json'
        files[name].write_text(json.dumps(dict(source, **edit)), encoding='utf-8')
    _huge_npz(MODELS / 'kemar_16k.npz', folder / 'huge.npz')
    files['nested'] = folder / 'nested.json'
    files['nested'].write_text('[' * 100000 + ']' * 100000, encoding='utf-8')
    files['digits'] = folder / 'digits.json'
    files['digits'].write_text('{"format_version": ' + '9' * 5000 + '}', encoding='utf-8')
    files['laughs'] = _laughs_bag(folder / 'laughs_bag')
    files['fifo_bag'] = folder / 'stream.mcap'
    os.mkfifo(files['fifo_bag'])
    return files


def talker_audio(index: int, *, azimuth_deg: float = TALKER_DEG) -> np.ndarray:
    """Return shipped utterance ``index`` rendered at ``azimuth_deg`` (16 kHz, peak 0.3)."""
    from binaural_ssl.lab.sim.render import render_source
    from binaural_ssl.lab.sim.tts import load_utterance, shipped_utterances

    mono, rate = load_utterance(shipped_utterances()[index])
    ears = render_source(mono, source_rate_hz=rate, azimuth_deg=azimuth_deg,
                         rng=np.random.default_rng(index))
    return (0.3 / np.max(np.abs(ears)) * ears).astype(np.float32)


def _huge_npz(source: Path, target: Path) -> None:
    """Copy a model's npz with one member whose .npy header declares 10^12 floats."""
    import zipfile

    with zipfile.ZipFile(source) as src, zipfile.ZipFile(target, 'w') as out:
        for name in src.namelist():
            data = src.read(name)
            if name == 'e_mso.npy':
                header = "{'descr': '<f8', 'fortran_order': False, 'shape': (1000000000000,), }"
                header = header.ljust(118) + '\n'
                data = b'\x93NUMPY\x01\x00' + len(header).to_bytes(2, 'little') + \
                    header.encode('latin-1') + b'\x00' * 64
            out.writestr(name, data)


LAUGH_LEVELS = 6    # the last alias expands to 9^6 "lol" (about 4 MB printed)


def _laughs_bag(path: Path) -> Path:
    """Write a valid one-message mcap bag whose metadata's custom_data is an alias bomb."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from binaural_ssl.bag.topics import jazzy_typestore

    store = jazzy_typestore()
    string = store.types['std_msgs/msg/String']
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection('/scene/utterance', string.__msgtype__, typestore=store)
        writer.write(conn, 1, store.serialize_cdr(string(data='turn left'), string.__msgtype__))
    lines = ['a0: &a0 [' + ', '.join(['lol'] * 9) + ']']
    lines += [f'a{k}: &a{k} [' + ', '.join([f'*a{k - 1}'] * 9) + ']'
              for k in range(1, LAUGH_LEVELS)]
    meta = path / 'metadata.yaml'
    text = '\n'.join(line for line in meta.read_text(encoding='utf-8').splitlines()
                     if 'custom_data' not in line)
    meta.write_text(text.replace(
        'rosbag2_bagfile_information:', 'rosbag2_bagfile_information:\n  custom_data:\n'
        + ''.join(f'    {line}\n' for line in lines).rstrip('\n'), 1) + '\n', encoding='utf-8')
    return path


def _estimates(low_deg: float, high_deg: float) -> Callable[[str], tuple[bool, str]]:
    """Check ``localize`` output: at least 3 estimates, all within [low_deg, high_deg]."""
    def check(out: str) -> tuple[bool, str]:
        found = [float(a) for a in re.findall(r'azimuth=\s*([-+][\d.]+) deg', out)]
        held = len(found) >= 3 and all(low_deg <= a <= high_deg for a in found)
        span = f'{min(found):+.1f} .. {max(found):+.1f} deg' if found else '-'
        return held, f'{len(found)} estimates at {span} (talker at {TALKER_DEG:+.0f} deg)'
    return check


def _no_results(out: str) -> tuple[bool, str]:
    """Check that an error case printed no results on stdout."""
    return not out.strip(), f'stdout: {out.strip()[:60]!r}' if out.strip() else ''


def _m(target: str, old: str, new: str) -> tuple[Mutation]:
    return (Mutation(target, old, new),)


def cases(files: dict[str, Path]) -> list[Case]:
    """Return the CLI cases on ``make_files``' files."""
    f = {key: str(path) for key, path in files.items()}
    loc, rec, bag = ('binaural-ssl localize: error: ', 'binaural-ssl recognize: error: ',
                     'binaural-ssl bag: error: ')
    audio, model, domain = 'binaural_ssl.audio', 'binaural_ssl.localization.model', \
        'binaural_ssl.domain'
    regular = _m(f'{audio}:regular_file', 'if not path.is_file():', 'if False:')
    laughs = _m('binaural_ssl.bag.read:_NoAliasLoader.compose_node',
                'if self.check_event(yaml.AliasEvent):', 'if False:')
    rows = [
        Case('localize: a good file', _m('binaural_ssl.localization.localizer:'
                                         'iter_localize_file', 'process(block if',
                                         'process(block[:, ::-1] if'),
             ('localize', f['good']), 0, '', _estimates(TALKER_DEG - 5, TALKER_DEG + 5)),
        Case('localize: clipped audio', _m('binaural_ssl.localization.localizer:'
                                           'iter_localize_file', 'clipped += is_clipped(block)',
                                           'clipped += 0'),
             ('localize', f['clipped']), 0,
             f'binaural-ssl localize: {f["clipped"]}: the audio clips (at full scale in 1 '
             'block(s) of 4.1 s): estimates there may be wrong',
             _estimates(TALKER_DEG - 10, TALKER_DEG + 10)),
        Case('localize: a mono file', _m(f'{audio}:stereo_blocks', 'if handle.channels != 2:',
                                         'if False:'),
             ('localize', f['mono']), 1,
             f'{loc}{f["mono"]}: expected 2 channels (left, right ear), got 1'),
        Case('localize: a NaN sample', _m(f'{audio}:to_float32',
                                          'if not np.all(np.isfinite(out)):', 'if False:'),
             ('localize', f['nan']), 1, f'{loc}{f["nan"]} holds NaN or infinite samples'),
        Case('localize: no frames', _m(f'{audio}:stereo_blocks', 'if handle.frames == 0:',
                                       'if False:'),
             ('localize', f['empty']), 1,
             f'{loc}{f["empty"]}: the file holds no audio (0 frames)'),
        Case('localize: a 4 kHz rate', _m(f'{audio}:validate_sample_rate',
                                          "return SAMPLE_RATE.check('sample rate', "
                                          'int(sample_rate_hz))', 'return int(sample_rate_hz)'),
             ('localize', f['rate']), 1,
             f'{loc}sample rate must be between 8000 and 192000 Hz, got 4000'),
        Case('localize: not audio', _m(f'{audio}:stereo_blocks',
                                       'SoundFile(str(path))\n    except (RuntimeError, '
                                       'soundfile.LibsndfileError)',
                                       'SoundFile(str(path))\n    except (KeyError)'),
             ('localize', f['text']), 1, f'{loc}{f["text"]}: not a readable audio file ('),
        Case('localize: a FIFO', regular, ('localize', f['fifo']), 1,
             f'{loc}{f["fifo"]}: not a regular file (a directory, FIFO or device)'),
        Case('localize: a directory', regular, ('localize', str(files['good'].parent)), 1,
             f'{loc}{files["good"].parent}: not a regular file (a directory, FIFO or device)'),
        Case('localize: no such file', _m(f'{audio}:regular_file', 'if not path.exists():',
                                          'if False:'),
             ('localize', f['good'] + '.missing'), 1, f'{loc}{f["good"]}.missing: no such file'),
        Case('localize --model: a NaN softmax gain',
             _m(f'{model}:_check_values', 'if not math.isfinite(value) or value <= 0.0:',
                'if value <= 0.0:'),
             ('localize', f['good'], '--model', f['nan_gain']), 1,
             f'{loc}{f["nan_gain"]}: softmax_gain must be a positive finite number, got nan'),
        Case('localize --model: arrays in another folder',
             _m(f'{model}:load_model', 'if Path(arrays_name).name != arrays_name or',
                'if False and'),
             ('localize', f['good'], '--model', f['far_arrays']), 1,
             f"{loc}{f['far_arrays']}: 'arrays' must name a file beside the model, got "
             f"'{MODELS / 'kemar_16k.npz'}'"),
        Case('localize --model: JSON nested 100000 deep',
             _m(f'{model}:load_model', 'ValueError, RecursionError) as exc:',
                'ValueError) as exc:'),
             ('localize', f['good'], '--model', f['nested']), 1,
             f'{loc}{f["nested"]}: not a model file (RecursionError: maximum recursion depth'),
        Case('localize --model: a 5000-digit number',
             _m(f'{model}:load_model', '(OSError, ValueError, RecursionError)',
                '(OSError, RecursionError)'),
             ('localize', f['good'], '--model', f['digits']), 1,
             f'{loc}{f["digits"]}: not a model file (ValueError: Exceeds the limit (4300 digits)'),
        Case('localize --model: an array header of 10^12 floats',
             _m(f'{model}:read_arrays', 'if total > max_bytes:', 'if False:'),
             ('localize', f['good'], '--model', f['huge_npy']), 1,
             f'{loc}{folder_of(files)}/huge.npz: corrupt model arrays: e_mso.npy makes them '
             'larger than'),
        Case('recognize: only silence',
             _m('binaural_ssl.speech.pipeline:iter_recognize_file', 'if peak < SILENCE_PEAK:',
                'if False:'),
             ('recognize', f['silence']), 1,
             f'{rec}{f["silence"]}: the file holds only silence (peak below -90 dBFS)'),
        Case('recognize: a FIFO', regular, ('recognize', f['fifo']), 1,
             f'{rec}{f["fifo"]}: not a regular file (a directory, FIFO or device)'),
        Case('recognize --domain: a CJK line after a good one',
             _m(f'{domain}:parse_domain', 'if sentence and not pronounceable(sentence):',
                'if False:'),
             ('recognize', f['good'], '--domain', f['cjk']), 1,
             f"{rec}{f['cjk']}: line 2: '猫が好き' has letters the recognizers cannot pronounce "
             '(they are English: Latin letters, accents allowed)'),
        Case('recognize --domain: a Latin-1 domain',
             _m(f'{domain}:load_domain', "decode('utf-8')", "decode('utf-8', 'replace')"),
             ('recognize', f['good'], '--domain', f['latin1']), 1,
             f'{rec}{f["latin1"]}: domain file is not UTF-8 text (byte 3)'),
        Case('recognize --domain: a JSGF file as domain',
             _m(f'{domain}:parse_domain', ".startswith('#JSGF')", ".startswith('#JSGF!')"),
             ('recognize', f['good'], '--domain', f['jsgf']), 1,
             f'{rec}{f["jsgf"]}: a JSGF grammar, not a list of sentences'),
        Case(f'bag info: a valid bag, alias bomb in metadata (9^{LAUGH_LEVELS} laughs)', laughs,
             ('bag', 'info', f['laughs']), 1,
             f'{bag}{f["laughs"]}/metadata.yaml is not rosbag2 metadata: YAML aliases (*name) '
             'are not allowed in rosbag2 metadata'),
        Case(f'bag info --json: a valid bag, alias bomb in metadata (9^{LAUGH_LEVELS} laughs)',
             laughs, ('bag', 'info', '--json', f['laughs']), 1,
             f'{bag}{f["laughs"]}/metadata.yaml is not rosbag2 metadata: YAML aliases (*name) '
             'are not allowed in rosbag2 metadata'),
        Case('bag info: a FIFO named .mcap',
             _m('binaural_ssl.bag.read:_check_path', 'elif not path.is_file():', 'elif False:'),
             ('bag', 'info', f['fifo_bag']), 1,
             f'{bag}{f["fifo_bag"]} is not a regular file (a FIFO or a device?): not a rosbag2 '
             'storage file'),
    ]
    fifos = (f['fifo'], f['fifo_bag'])
    return [replace(row, results=_no_results, fifo=row.args[-1] in fifos) if row.code else row
            for row in rows]


def folder_of(files: dict[str, Path]) -> Path:
    """Return the folder ``make_files`` wrote into."""
    return files['good'].parent


def run_cli(case: Case, mutation: Mutation | None = None, *, timeout_s: float = TIMEOUT_S,
            in_process: bool = False) -> dict:
    """
    Run one CLI case (with ``mutation`` applied, if any); return its row.

    ``in_process``: call the CLI in this process (the mutation undone after it), for a fast
    test; a case that hangs then hangs the caller (the table runs every case in a process).
    """
    start = time.monotonic()
    if in_process:
        code, out, err = _cli_in_process(case.args, mutation)
    else:
        command = python_command('import sys; from binaural_ssl.cli import main; '
                                 'sys.exit(main(sys.argv[1:]))', mutation)
        try:
            done = subprocess.run(command + list(case.args), capture_output=True, text=True,
                                  timeout=timeout_s, stdin=subprocess.DEVNULL, check=False)
        except subprocess.TimeoutExpired:
            return {'outcome': 'HANG', 'seconds': timeout_s,
                    'line': f'no end in {timeout_s:g} s'}
        code, out, err = done.returncode, done.stdout, done.stderr
    seconds = time.monotonic() - start
    lines = err.strip().splitlines()
    said = lines[-1] if lines else ''
    held, what = case.results(out) if case.results else (True, '')
    if 'Traceback' in err:
        outcome = 'TRACEBACK'
    elif code != case.code:
        outcome, said = 'WRONG', f'exit {code}, not {case.code}: {said}'
    elif (case.code == 1 and len(lines) != 1) or not said.startswith(case.line) or \
            (not case.line and lines):
        outcome, said = 'WRONG', f'said {said!r} ({len(lines)} lines), not {case.line!r}'
    elif not held:
        outcome, said = 'WRONG', what
    else:
        outcome = 'clear error' if case.code == 1 else 'ok'
        said = '; '.join(s for s in (said, what) if s)
    return {'outcome': outcome, 'seconds': seconds, 'line': said}


def _cli_in_process(args: tuple[str, ...], mutation: Mutation | None) -> tuple[int, str, str]:
    """Run ``binaural-ssl args`` here; return (exit code, stdout, stderr with any traceback)."""
    from contextlib import redirect_stderr, redirect_stdout
    import io
    import traceback

    from binaural_ssl.cli import main as cli_main

    undo = mutate(mutation.target, mutation.old, mutation.new) if mutation else None
    out, err = io.StringIO(), io.StringIO()
    try:
        with redirect_stdout(out), redirect_stderr(err):
            try:
                code = cli_main(list(args))
            except SystemExit as exc:
                code = exc.code
            except Exception:   # noqa: B902 - what a subprocess would print as a traceback
                traceback.print_exc()
                code = 1
    finally:
        if undo is not None:
            undo()
    return code, out.getvalue(), err.getvalue()


class _Missing(Exception):
    """A node case's step did not happen in time (the row says which)."""


def ros_domain(offset: int = 0) -> int:
    """Return the exported ``ROS_DOMAIN_ID``, else one of this run's own (150-219)."""
    from binaural_ssl.errors import ParameterError

    exported = os.environ.get('ROS_DOMAIN_ID', '').strip()
    if not exported:
        return 150 + (os.getpid() + offset) % 70
    if not exported.isdigit() or int(exported) > 232:
        raise ParameterError(f'ROS_DOMAIN_ID must be a whole number 0-232, got {exported!r}')
    return int(exported)


class _NodeRun:
    """A node in its own process on ``domain`` (with ``mutation`` applied), its log collected."""

    def __init__(self, executable: str, mutation: Mutation | None, domain: int):
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED='1',
                   ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        command = python_command(f'import sys; from binaural_ssl.nodes.{executable} import '
                                 'main; sys.exit(main())', mutation)
        self.proc = subprocess.Popen(command, env=env, text=True, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=lambda: self.lines.extend(self.proc.stdout),
                                        daemon=True)
        self._reader.start()

    def text(self) -> str:
        """Return what the node printed so far."""
        return ''.join(list(self.lines))

    def wait(self, predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Poll ``predicate`` until true; raise ``_Missing`` on timeout or if the node ended."""
        deadline = time.monotonic() + timeout_s
        while not predicate():
            if self.proc.poll() is not None:
                raise _Missing(f'the node ended (exit {self.proc.returncode}) before {what}')
            if time.monotonic() > deadline:
                raise _Missing(f'no {what} within {timeout_s:g} s')
            time.sleep(0.05)

    def logged(self, text: str) -> Callable[[], bool]:
        """Return a predicate: ``text`` is in the log."""
        return lambda: text in self.text()

    def stop(self) -> tuple[int | None, float, float]:
        """SIGINT the node; return (exit code, None if not ended in 10 s; seconds; its time)."""
        start, sent_at = time.monotonic(), time.time()
        self.proc.send_signal(signal.SIGINT)
        try:
            code = self.proc.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            code = None
        seconds = time.monotonic() - start
        self._reader.join(timeout=2.0)
        return code, seconds, sent_at

    def kill(self) -> None:
        """End the node for good (a case that went wrong), SIGTERM first, and its children."""
        if self.proc.poll() is None:
            children = recognizer_children(self.proc.pid)
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
            for pid in children:      # a recognizer left behind by a SIGKILL
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass


class _Probe:
    """A private rclpy context on ``domain`` with one node spinning in a thread."""

    def __init__(self, domain: int):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        self._rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node('fault_probe', context=self.context)
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(self.node)
        self._spinner = threading.Thread(target=self._executor.spin, daemon=True)
        self._spinner.start()

    def close(self) -> None:
        """Stop spinning, destroy the node and the context."""
        self._executor.shutdown()
        self._spinner.join(timeout=2.0)
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


UTTERANCES = 7           # 1-3 recognized, 4 drained at SIGINT, 5-7 dropped
DRAIN_MARGIN_S = 0.5     # SIGINT this long before utterance 4's decode should end
CLOSE_LIMIT_S = 2.0      # SIGINT to the summary line: the results drained or dropped
SEND_SPEEDUP = 8.0       # audio sent at 8x real time (its clock is the frame count)


def _utterance_chunks(index: int) -> list[np.ndarray]:
    """Return shipped utterance ``index`` with 0.3 s before and 0.8 s after, int16 chunks."""
    from binaural_ssl.audio import to_int16

    talker = talker_audio(index)
    rng = np.random.default_rng(index)
    audio = np.concatenate([np.zeros((4800, 2), np.float32), talker,
                            np.zeros((12800, 2), np.float32)])
    audio = to_int16(audio + 1e-3 * rng.standard_normal(audio.shape))
    return [audio[k:k + LOSS_CHUNK] for k in range(0, len(audio), LOSS_CHUNK)]


def recognizer_killed(mutation: Mutation | None = None, timeout_s: float = TIMEOUT_S) -> dict:
    """
    Feed an ASR bridge utterances, kill its recognizer twice, SIGINT it; the outcome of that.

    1 is recognized; the recognizer is killed and restarts; 2 is recognized; killed again,
    3-7 are sent while it restarts (they wait for it: the queue's 4 plus one); once 3 is
    recognized and 4 is about ``DRAIN_MARGIN_S`` from done (it takes as long as 3 took),
    SIGINT. It holds when 1-3 have results that are not drops, the first result after SIGINT
    is 4's (the drain), the bridge logs its summary within ``CLOSE_LIMIT_S`` and exits 0, and
    the summary counts 7 utterances with 7 outcomes, the drops all "shutting down".
    """
    from std_msgs.msg import Int16MultiArray, String

    from binaural_ssl.nodes.conversions import stereo_to_msg
    from binaural_ssl.nodes.topics import (ASR_RESULT, ASR_STATUS, AUDIO, AUDIO_OUT_QOS,
                                           RESULT_QOS, STATUS_QOS)

    start = time.monotonic()
    chunks = [_utterance_chunks(k) for k in range(UTTERANCES)]
    domain = ros_domain()
    bridge = _NodeRun('asr_bridge_node', mutation, domain)
    probe = _Probe(domain)
    results: list[dict] = []
    statuses: list[dict] = []
    probe.node.create_subscription(String, ASR_RESULT,
                                   lambda m: results.append(json.loads(m.data)), RESULT_QOS)
    probe.node.create_subscription(String, ASR_STATUS,
                                   lambda m: statuses.append(json.loads(m.data)), STATUS_QOS)
    pub = probe.node.create_publisher(Int16MultiArray, AUDIO, AUDIO_OUT_QOS)
    frame = 0

    def send(index: int) -> None:
        nonlocal frame
        for chunk in chunks[index]:
            pub.publish(stereo_to_msg(chunk, first_frame=frame))
            frame += len(chunk)
            time.sleep(len(chunk) / 16000 / SEND_SPEEDUP)

    def kill_recognizer(attempt: int) -> None:
        children = recognizer_children(bridge.proc.pid)
        if not children:
            raise _Missing(f'no recognizer process to kill ({attempt})')
        os.kill(children[0], signal.SIGKILL)
        bridge.wait(bridge.logged(f'restart {attempt} in'), 20.0, f'restart {attempt}')

    try:
        bridge.wait(lambda: pub.get_subscription_count() > 0, timeout_s, 'subscription')
        bridge.wait(bridge.logged('ready in'), timeout_s, 'ready line')
        send(0)
        bridge.wait(lambda: len(results) >= 1, timeout_s, 'result of utterance 1')
        kill_recognizer(1)
        bridge.wait(lambda: statuses and statuses[-1]['recognizer'] == 'running'
                    and statuses[-1]['restarts'] == 1, timeout_s, 'recognizer running again')
        send(1)
        bridge.wait(lambda: len(results) >= 2, timeout_s, 'result of utterance 2')
        kill_recognizer(2)
        for index in range(2, UTTERANCES):
            send(index)
        waited = statuses[-1]['recognizer'] == 'restarting'
        bridge.wait(lambda: len(results) >= 3, timeout_s, 'result of utterance 3')
        # 4 was next in the queue: its decode began as 3's ended and takes about as long.
        third = results[2]
        decode_s = third.get('recognition_finished_at', 0) - third.get('recognition_started_at', 0)
        time.sleep(max(0.0, third.get('recognition_finished_at', 0) + decode_s - DRAIN_MARGIN_S
                       - time.time()))
        code, stop_s, sigint_at = bridge.stop()
    except _Missing as exc:
        return {'outcome': 'WRONG', 'seconds': time.monotonic() - start,
                'line': f'{exc}: {bridge.text()[-300:]}'.replace('\n', ' ')}
    finally:
        bridge.kill()
        probe.close()
    log = bridge.text()
    summary = next((line for line in reversed(log.splitlines())
                    if re.search(r'\d+ utterances', line)), '')
    counts = {key: int(value) for value, key in re.findall(
        r'(\d+) (utterances|accepted|confirm|rejected|dropped)\b', summary)}
    close_s = _stamp(summary) - sigint_at
    outcomes = sum(counts.get(key, 0) for key in ('accepted', 'confirm', 'rejected', 'dropped'))
    shutdown_drops = log.count(SHUTTING_DOWN)
    after = [line for line in log.splitlines() if _stamp(line) > sigint_at
             and re.search(r'\]: (heard: |rejected: |confirm: |dropped: )', line)]
    drained = bool(after) and 'dropped: ' not in after[0]
    said = (f'results 1-3: {", ".join(r["status"] for r in results[:3])}; SIGINT '
            f'{decode_s - DRAIN_MARGIN_S:.2f} s after 3, then {len(after)} results, the first '
            f'{"not " if not drained else ""}drained, {shutdown_drops} dropped as shutting '
            f'down, all out in {close_s:.2f} s, exit {code} in {stop_s:.2f} s; summary: {counts}')
    why = next((why for bad, why in (
        (not waited, 'the recognizer was back before utterances 3-7 were sent'),
        (any(r['status'] == 'dropped' for r in results[:3]), 'utterances 1-3 not all '
         'recognized'),
        (not drained, 'utterance 4, being decoded at SIGINT, was not drained'),
        (not shutdown_drops, 'nothing was left to drop at shutdown'),
        (code != 0 or close_s >= CLOSE_LIMIT_S, f'SIGINT did not end it (exit 0, every '
         f'result out within {CLOSE_LIMIT_S:g} s)'),
        (counts.get('utterances') != UTTERANCES or outcomes != UTTERANCES,
         f'not {UTTERANCES} utterances with one outcome each in the summary'),
        (counts.get('dropped', 0) != shutdown_drops, 'drops other than at shutdown'))
        if bad), None)
    outcome = 'TRACEBACK' if 'Traceback' in log else 'WRONG' if why else 'recovered'
    return {'outcome': outcome, 'seconds': time.monotonic() - start,
            'line': f'{why}: {said}' if why else said}


def _stamp(line: str) -> float:
    """Return the time stamp of a ROS log line (UNIX s), or inf."""
    found = re.search(r'\[(\d+\.\d+)\]', line)
    return float(found.group(1)) if found else float('inf')


def send_lossy_audio(pub, marker_read: Callable[[], bool], *, timeout_s: float = TIMEOUT_S) -> int:
    """
    Publish ``/audio/stereo`` chunks that lose some on the way; return the chunk slots sent.

    First ``LOSS_PACED`` paced chunks whose frame counter skips ``LOSS_SKIPPED``, then
    ``LOSS_BURST`` at once; then a malformed message, again every 2 s until ``marker_read()``
    (the node logged its drop, so it has read or lost everything before it).
    """
    from binaural_ssl.nodes.conversions import stereo_to_msg

    noise = (3000 * np.random.default_rng(3).standard_normal((LOSS_CHUNK, 2))).astype(np.int16)
    slots = LOSS_PACED + len(LOSS_SKIPPED)
    for slot in range(slots):
        if slot not in LOSS_SKIPPED:
            pub.publish(stereo_to_msg(noise, first_frame=slot * LOSS_CHUNK))
            time.sleep(0.02)          # paced: a few chunks queued at most, none overwritten
    for slot in range(slots, slots + LOSS_BURST):
        pub.publish(stereo_to_msg(noise, first_frame=slot * LOSS_CHUNK))
    bad = stereo_to_msg(noise)
    bad.layout.dim[1].size = 3
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        pub.publish(bad)
        marker_deadline = time.monotonic() + 2.0
        while time.monotonic() < marker_deadline:
            if marker_read():
                return slots + LOSS_BURST
            time.sleep(0.05)
    raise TimeoutError('ssl_node never read the end marker')


def loss_summary(log: str) -> tuple[int, int, int]:
    """Return (chunks read, chunks lost, frames lost) from ssl_node's summary line."""
    read = re.search(r'(\d+) chunks, \d+ windows', log)
    lost = re.search(r'(\d+) chunks \((\d+) frames\) lost in transit', log)
    if read is None or lost is None:
        raise ValueError('no ssl_node summary with lost chunks in the log')
    return int(read.group(1)), int(lost.group(1)), int(lost.group(2))


def audio_lost(mutation: Mutation | None = None, timeout_s: float = TIMEOUT_S) -> dict:
    """Feed an ssl_node lossy audio; the outcome: every chunk read or counted lost."""
    from std_msgs.msg import Int16MultiArray

    from binaural_ssl.nodes.topics import AUDIO, AUDIO_OUT_QOS

    start = time.monotonic()
    domain = ros_domain(1)
    node = _NodeRun('ssl_node', mutation, domain)
    probe = _Probe(domain)
    try:
        pub = probe.node.create_publisher(Int16MultiArray, AUDIO, AUDIO_OUT_QOS)
        node.wait(lambda: pub.get_subscription_count() > 0, timeout_s, 'subscription')
        node.wait(node.logged('ready in'), timeout_s, 'ready line')
        sent = send_lossy_audio(pub, node.logged('dropped /audio/stereo message'),
                                timeout_s=timeout_s)
        code, _, _ = node.stop()
    except (_Missing, TimeoutError) as exc:
        return {'outcome': 'WRONG', 'seconds': time.monotonic() - start,
                'line': f'{exc}: {node.text()[-300:]}'.replace('\n', ' ')}
    finally:
        node.kill()
        probe.close()
    text = node.text()
    try:
        read, lost, frames = loss_summary(text)
    except ValueError as exc:
        return {'outcome': 'WRONG', 'seconds': time.monotonic() - start, 'line': str(exc)}
    said = (f'{sent} chunks sent: {read} read + {lost} counted lost ({frames} frames), '
            f'exit {code}')
    why = next((why for bad, why in (
        (read + lost != sent, 'chunks unaccounted for'),
        (lost < len(LOSS_SKIPPED) or frames != lost * LOSS_CHUNK, 'losses miscounted'),
        ('lost before this chunk by its frame counter' not in text, 'no loss warning'),
        (code != 0, 'SIGINT did not end it with exit 0')) if bad), None)
    outcome = 'TRACEBACK' if 'Traceback' in text else 'WRONG' if why else \
        'nothing lost uncounted'
    return {'outcome': outcome, 'seconds': time.monotonic() - start,
            'line': f'{why}: {said}' if why else said}


def ros_cases() -> list[Case]:
    """Return the node cases (they run ``recognizer_killed`` and ``audio_lost``)."""
    worker = 'binaural_ssl.speech.worker:ProcessRecognizer'
    return [
        Case('asr_bridge_node: 7 utterances, recognizer killed twice, then SIGINT', (
            Mutation(f'{worker}._start_child', 'self._worker.requests.put(item)', 'pass'),
            Mutation(f'{worker}.close', 'for item in left:', 'for item in ():'),
            Mutation(f'{worker}.close', 'self._reader.join(timeout=timeout_s)',
                     'self._reader.join(timeout=0.0)')), run=recognizer_killed),
        Case('ssl_node: counter skips 3 chunks, then a 300-chunk burst', (
            Mutation('binaural_ssl.audio_stream:FrameLoss.push',
                     'if self._next < first_frame <=', 'if False and self._next < first_frame <='),
        ), run=audio_lost),
    ]


def run_case(case: Case, mutation: Mutation | None = None, *,
             timeout_s: float = TIMEOUT_S) -> dict:
    """Run one case, a CLI command or a node run; return its row."""
    if case.run is not None:
        return case.run(mutation, timeout_s)
    return run_cli(case, mutation, timeout_s=timeout_s)


HELD = ('ok', 'clear error', 'recovered', 'nothing lost uncounted')


def mutation_rows(todo: list[Case], report: Callable[[str], None] = print) -> list[dict]:
    """
    Run every case of ``todo`` once per mutation; return the rows (``failed``: it did).

    The case is first run as it is: a mutant's failure proves something only for a case
    that holds.
    """
    rows = []
    report('| case | mutation | s | the case failed | what it said |')
    report('|---|---|---|---|---|')
    for case in todo:
        plain = run_case(case)
        for mutation in case.mutations:
            row = run_case(case, mutation, timeout_s=FIFO_HANG_S if case.fifo else TIMEOUT_S) \
                if plain['outcome'] in HELD else {'outcome': 'not run', 'seconds': 0.0,
                                                  'line': f'unmutated: {plain["line"]}'}
            row.update(case=case.name, mutation=str(mutation),
                       failed=plain['outcome'] in HELD and row['outcome'] not in HELD)
            rows.append(row)
            report(f'| {case.name} | `{mutation}` | {row["seconds"]:.1f} | '
                   f'{"yes" if row["failed"] else "NO"} | {row["outcome"]}: '
                   f'{row["line"][:110]} |')
    return rows


@one_line_errors('benchmark faults')
def main(argv: list[str] | None = None) -> int:
    """Print the fault table (or its mutation check); return 0 when every case holds."""
    parser = argparse.ArgumentParser(prog='binaural-ssl benchmark faults',
                                     description=__doc__.split('\n\n')[0])
    parser.add_argument('--no-ros', action='store_true',
                        help='skip the cases that start nodes (ASR bridge, SSL node)')
    parser.add_argument('--mutations', action='store_true',
                        help='for each case, run it with each break of the code it guards: '
                        'every one must make it fail')
    parser.add_argument('--case', action='append', default=[], metavar='TEXT',
                        help='only the cases whose name contains TEXT (repeatable)')
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as folder:
        files = make_files(Path(folder))
        todo = cases(files) + ([] if args.no_ros else ros_cases())
        todo = [c for c in todo if not args.case or any(t in c.name for t in args.case)]
        if args.mutations:
            rows = mutation_rows(todo)
            missed = sum(not row['failed'] for row in rows)
            print(f'{len(rows)} mutations of {len(todo)} cases: {len(rows) - missed} made '
                  f'their case fail, {missed} did not')
            return 0 if rows and not missed else 1
        rows = []
        print('| case | outcome | s | what it said |')
        print('|---|---|---|---|')
        for case in todo:
            row = run_case(case)
            rows.append(row)
            print(f'| {case.name} | {row["outcome"]} | {row["seconds"]:.1f} | '
                  f'{row["line"][:240]} |', flush=True)
    counts = {kind: sum(r['outcome'] == kind for r in rows)
              for kind in ('HANG', 'TRACEBACK', 'WRONG')}
    print(f'{len(rows)} cases: {counts["HANG"]} hangs, {counts["TRACEBACK"]} tracebacks, '
          f'{counts["WRONG"]} wrong outcomes')
    return 0 if not any(counts.values()) else 1


if __name__ == '__main__':
    sys.exit(main())
