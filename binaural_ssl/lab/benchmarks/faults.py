"""
Hostile inputs and failures, one row each: ``binaural-ssl benchmark faults``.

Every case runs a real command (``binaural-ssl localize / recognize / bag info``, or an ASR
bridge node whose recognizer is killed) in its own process with a time limit, on files this
script makes in a temporary folder. A case passes when the command ends in time, prints no
traceback and answers as it should: a clear one-line error (exit 1), a normal result (exit 0)
or, for the killed recognizer, a restart and a SIGINT that ends the node within 2 s; for
``ssl_node`` fed chunks whose frame counter skips three and then a burst that overflows its
queue, a summary that accounts for every chunk sent (read or counted lost). Printed:
one row per case, then the totals of hangs, tracebacks and wrong outcomes (all 0 when the
package holds).
"""

import argparse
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
from binaural_ssl.lab.demo.run import recognizer_children
import numpy as np

TIMEOUT_S = 120.0
LOSS_CHUNK = 1024
LOSS_PACED = 20
LOSS_SKIPPED = (7, 12, 13)   # chunk slots whose counter values are never sent
LOSS_BURST = 300
MODELS = Path(__file__).resolve().parents[2] / 'data' / 'models'


def _cli() -> list[str]:
    return [sys.executable, '-c', 'import sys; from binaural_ssl.cli import main; '
            'sys.exit(main(sys.argv[1:]))']


def make_files(folder: Path) -> dict[str, Path]:
    """Write the hostile inputs (and one good file) into ``folder``; return them by name."""
    import soundfile

    from binaural_ssl.audio import write_wav

    rng = np.random.default_rng(0)
    files = {}
    speech = 0.1 * rng.standard_normal((32000, 2)).astype(np.float32)
    files['good'] = folder / 'good.wav'
    write_wav(files['good'], speech, 16000)
    files['mono'] = folder / 'mono.wav'
    soundfile.write(str(files['mono']), speech[:, 0], 16000)
    files['nan'] = folder / 'nan.wav'
    bad = speech.copy()
    bad[100, 0] = np.nan
    soundfile.write(str(files['nan']), bad, 16000, subtype='FLOAT')
    files['empty'] = folder / 'empty.wav'
    soundfile.write(str(files['empty']), np.zeros((0, 2), np.float32), 16000)
    files['rate'] = folder / 'rate_4k.wav'
    soundfile.write(str(files['rate']), speech[:8000], 4000)
    files['silence'] = folder / 'silence.wav'
    write_wav(files['silence'], np.zeros((32000, 2), np.float32), 16000)
    files['clipped'] = folder / 'clipped.wav'
    write_wav(files['clipped'], np.clip(40.0 * speech, -1.0, 1.0), 16000)
    files['text'] = folder / 'text.wav'
    files['text'].write_text('not audio\n', encoding='utf-8')
    files['fifo'] = folder / 'fifo.wav'
    os.mkfifo(files['fifo'])
    files['cjk'] = folder / 'cjk.txt'
    files['cjk'].write_text('猫が好き\n犬も好き\n', encoding='utf-8')
    files['latin1'] = folder / 'latin1.txt'
    files['latin1'].write_bytes('caf\xe9 au lait\n'.encode('latin-1'))
    files['jsgf'] = folder / 'grammar.txt'
    files['jsgf'].write_text('#JSGF V1.0;\ngrammar g;\npublic <s> = turn left;\n',
                             encoding='utf-8')
    # Model files: a NaN gain, deep nesting, a 5000-digit number, a huge declared array.
    source = json.loads((MODELS / 'kemar_16k.json').read_text(encoding='utf-8'))
    for name, edit in (('nan_gain', lambda d: d.update(softmax_gain=float('nan'))),
                       ('far_arrays', lambda d: d.update(arrays='/etc/passwd'))):
        model = dict(source)
        edit(model)
        files[name] = folder / f'{name}.json'
        files[name].write_text(json.dumps(model), encoding='utf-8')
        shutil.copy(MODELS / 'kemar_16k.npz', folder / 'kemar_16k.npz')
    files['nested'] = folder / 'nested.json'
    files['nested'].write_text('[' * 100000 + ']' * 100000, encoding='utf-8')
    files['digits'] = folder / 'digits.json'
    files['digits'].write_text('{"format_version": ' + '9' * 5000 + '}', encoding='utf-8')
    files['huge_npy'] = folder / 'huge.json'
    files['huge_npy'].write_text(json.dumps(dict(source, arrays='huge.npz')), encoding='utf-8')
    _huge_npz(MODELS / 'kemar_16k.npz', folder / 'huge.npz')
    # A bag whose metadata.yaml holds a billion-laughs alias tree in custom_data.
    bag = folder / 'laughs_bag'
    bag.mkdir()
    lines = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    lines += [f'a{k}: &a{k} [' + ', '.join([f'*a{k - 1}'] * 9) + ']' for k in range(1, 10)]
    (bag / 'metadata.yaml').write_text(
        'rosbag2_bagfile_information:\n  version: 9\n  custom_data:\n'
        + ''.join(f'    {line}\n' for line in lines), encoding='utf-8')
    files['laughs'] = bag
    files['fifo_bag'] = folder / 'stream.mcap'
    os.mkfifo(files['fifo_bag'])
    return files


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


def cases(files: dict[str, Path]) -> list[tuple[str, list[str], str]]:
    """Return ``(case, command arguments, expected)``; expected: 'error' or 'ok'."""
    good = str(files['good'])
    rows = [('localize: a good file', ['localize', good], 'ok'),
            ('localize: clipped audio', ['localize', str(files['clipped'])], 'ok')]
    for key, what in (('mono', 'a mono file'), ('nan', 'a NaN sample'),
                      ('empty', 'no frames'), ('rate', 'a 4 kHz rate'),
                      ('text', 'not audio'), ('fifo', 'a FIFO')):
        rows.append((f'localize: {what}', ['localize', str(files[key])], 'error'))
    rows.append(('localize: a directory', ['localize', str(files['good'].parent)], 'error'))
    rows.append(('localize: no such file', ['localize', str(files['good']) + '.missing'],
                 'error'))
    for key, what in (('nan_gain', 'a NaN softmax gain'), ('far_arrays', 'arrays elsewhere'),
                      ('nested', 'JSON nested 100000 deep'), ('digits', 'a 5000-digit number'),
                      ('huge_npy', 'an array header of 10^12 floats')):
        rows.append((f'localize --model: {what}', ['localize', good, '--model', str(files[key])],
                     'error'))
    rows.append(('recognize: only silence', ['recognize', str(files['silence'])], 'error'))
    rows.append(('recognize: a FIFO', ['recognize', str(files['fifo'])], 'error'))
    for key, what in (('cjk', 'a CJK domain'), ('latin1', 'a Latin-1 domain'),
                      ('jsgf', 'a JSGF file as domain')):
        rows.append((f'recognize --domain: {what}',
                     ['recognize', good, '--domain', str(files[key])], 'error'))
    rows.append(('bag info: billion-laughs metadata', ['bag', 'info', str(files['laughs'])],
                 'error'))
    rows.append(('bag info --json: billion-laughs metadata',
                 ['bag', 'info', '--json', str(files['laughs'])], 'error'))
    rows.append(('bag info: a FIFO named .mcap', ['bag', 'info', str(files['fifo_bag'])],
                 'error'))
    return rows


def run_case(args: list[str], expected: str) -> dict:
    """Run one CLI case; return its outcome, time and the line it printed."""
    start = time.monotonic()
    try:
        done = subprocess.run(_cli() + args, capture_output=True, text=True,
                              timeout=TIMEOUT_S, stdin=subprocess.DEVNULL, check=False)
    except subprocess.TimeoutExpired:
        return {'outcome': 'HANG', 'seconds': TIMEOUT_S, 'line': ''}
    seconds = time.monotonic() - start
    err = done.stderr.strip().splitlines()
    if 'Traceback' in done.stderr:
        outcome = 'TRACEBACK'
    elif expected == 'error':
        outcome = 'clear error' if done.returncode == 1 and len(err) == 1 else 'WRONG'
    else:
        outcome = 'ok' if done.returncode == 0 else 'WRONG'
    return {'outcome': outcome, 'seconds': seconds, 'line': err[-1] if err else ''}


def recognizer_killed() -> dict:
    """Start an ASR bridge, kill its recognizer twice, SIGINT it; the outcome of that."""
    from binaural_ssl.launch.launcher import node_command

    env = dict(os.environ, ROS_DOMAIN_ID=str(150 + os.getpid() % 70),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    proc = subprocess.Popen(node_command('asr_bridge_node'), env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    log: list[str] = []
    reader = threading.Thread(target=lambda: log.extend(proc.stdout), daemon=True)
    reader.start()

    def wait_for(text: str, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if any(text in line for line in list(log)):
                return True
            time.sleep(0.1)
        return False

    outcome, seconds = 'WRONG', 0.0
    try:
        wait_for('recognizing', 60.0)
        time.sleep(3.0)                  # the recognizer loads its model meanwhile
        for attempt in (1, 2):
            children = recognizer_children(proc.pid)
            if not children:
                break
            os.kill(children[0], signal.SIGKILL)
            if not wait_for(f'restart {attempt}', 20.0):
                break
            if attempt == 1:
                time.sleep(4.0)          # let it come back, then kill it again
        else:
            start = time.monotonic()
            proc.send_signal(signal.SIGINT)
            try:
                code = proc.wait(timeout=10.0)
                seconds = time.monotonic() - start
                reader.join(timeout=2.0)
                traceback = 'Traceback' in ''.join(log)
                outcome = ('TRACEBACK' if traceback else 'recovered' if code == 0
                           and seconds < 2.0 else 'WRONG')
            except subprocess.TimeoutExpired:
                outcome = 'HANG'
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return {'outcome': outcome, 'seconds': seconds,
            'line': f'restarted twice, stopped by SIGINT in {seconds:.2f} s'
            if outcome == 'recovered' else ''.join(log)[-200:].replace('\n', ' ')}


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


def audio_lost() -> dict:
    """Feed an ssl_node lossy audio; the outcome: every chunk read or counted lost."""
    import rclpy
    from rclpy.context import Context
    from std_msgs.msg import Int16MultiArray

    from binaural_ssl.launch.launcher import node_command
    from binaural_ssl.nodes.topics import AUDIO_OUT_QOS

    domain = 150 + (os.getpid() + 1) % 70
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    proc = subprocess.Popen(node_command('ssl_node'), env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    log: list[str] = []
    reader = threading.Thread(target=lambda: log.extend(proc.stdout), daemon=True)
    reader.start()
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    start = time.monotonic()
    try:
        node = rclpy.create_node('fault_audio', context=context)
        pub = node.create_publisher(Int16MultiArray, '/audio/stereo', AUDIO_OUT_QOS)
        deadline = time.monotonic() + TIMEOUT_S
        while not any('ready in' in line for line in list(log)):
            if time.monotonic() > deadline or proc.poll() is not None:
                return {'outcome': 'HANG' if proc.poll() is None else 'WRONG',
                        'seconds': time.monotonic() - start, 'line': ''.join(log)[-200:]}
            time.sleep(0.1)
        sent = send_lossy_audio(pub, lambda: any('dropped /audio/stereo message' in line
                                                 for line in list(log)))
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=10.0)
        reader.join(timeout=2.0)
    except (TimeoutError, subprocess.TimeoutExpired):
        return {'outcome': 'HANG', 'seconds': time.monotonic() - start, 'line': ''}
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        rclpy.try_shutdown(context=context)
    text = ''.join(log)
    try:
        read, lost, frames = loss_summary(text)
    except ValueError as exc:
        return {'outcome': 'WRONG', 'seconds': time.monotonic() - start, 'line': str(exc)}
    warned = 'lost before this chunk by its frame counter' in text
    good = read + lost == sent and lost >= len(LOSS_SKIPPED) and warned and \
        frames == lost * LOSS_CHUNK
    return {'outcome': 'TRACEBACK' if 'Traceback' in text else
            'nothing lost uncounted' if good else 'WRONG',
            'seconds': time.monotonic() - start,
            'line': f'{sent} chunks sent: {read} read + {lost} counted lost (logged)'}


@one_line_errors('benchmark faults')
def main(argv: list[str] | None = None) -> int:
    """Print the fault table; return 0 when every case holds, else 1."""
    parser = argparse.ArgumentParser(prog='binaural-ssl benchmark faults',
                                     description=__doc__.split('\n\n')[0])
    parser.add_argument('--no-ros', action='store_true',
                        help='skip the cases that start nodes (ASR bridge, SSL node)')
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as folder:
        files = make_files(Path(folder))
        rows = []
        print('| case | outcome | s | what it said |')
        print('|---|---|---|---|')
        todo = [(name, lambda a=a, e=e: run_case(a, e)) for name, a, e in cases(files)]
        if not args.no_ros:
            todo.append(('asr_bridge_node: recognizer killed twice, then SIGINT',
                         recognizer_killed))
            todo.append(('ssl_node: counter skips 3 chunks, then a 300-chunk burst',
                         audio_lost))
        for name, run in todo:
            row = run()
            rows.append(row)
            print(f'| {name} | {row["outcome"]} | {row["seconds"]:.1f} | '
                  f'{row["line"][:110]} |', flush=True)
    counts = {kind: sum(r['outcome'] == kind for r in rows)
              for kind in ('HANG', 'TRACEBACK', 'WRONG')}
    print(f'{len(rows)} cases: {counts["HANG"]} hangs, {counts["TRACEBACK"]} tracebacks, '
          f'{counts["WRONG"]} wrong outcomes')
    return 0 if not any(counts.values()) else 1


if __name__ == '__main__':
    sys.exit(main())
