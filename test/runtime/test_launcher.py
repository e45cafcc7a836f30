"""The Launcher: prefixed logs, Ctrl-C forwarded, escalation to SIGTERM/SIGKILL, deaths."""

import io
from pathlib import Path
import signal
import subprocess
import sys

from binaural_ssl.errors import ParameterError
from binaural_ssl.launch import config_dir, Launcher, node_command, ros_value
import pytest
from ros_test_utils import python_command, wait_for

REPO = Path(__file__).resolve().parents[2]

# A child that says when its SIGINT handler is in place, then reports the signal and exits 0.
POLITE = ('import signal, sys, time\n'
          'signal.signal(signal.SIGINT, lambda *a: (print("got SIGINT", flush=True), '
          'sys.exit(0)))\n'
          'print("ready", flush=True)\n'
          'time.sleep(60)\n')
DEAF_TO_SIGINT = ('import signal, time\n'
                  'signal.signal(signal.SIGINT, signal.SIG_IGN)\n'
                  'print("ready", flush=True)\n'
                  'time.sleep(60)\n')
DEAF = ('import signal, time\n'
        'signal.signal(signal.SIGINT, signal.SIG_IGN)\n'
        'signal.signal(signal.SIGTERM, signal.SIG_IGN)\n'
        'print("ready", flush=True)\n'
        'time.sleep(60)\n')


def _ready(launcher):
    """Return True once every child printed "ready"."""
    return all('ready' in p.output() for p in launcher.processes)


def test_output_is_prefixed_with_the_process_name():
    """Each child's lines (stdout and stderr) come out as ``[name] line``."""
    out = io.StringIO()
    launcher = Launcher(out=out)
    launcher.add_process('alpha', python_command('print("hello"); print("two", flush=True)'))
    launcher.add_process('beta', python_command('import sys; print("oops", file=sys.stderr)'))
    launcher.start()
    assert launcher.wait(timeout_s=30.0)
    codes = launcher.stop()
    text = out.getvalue()
    assert codes == {'alpha': 0, 'beta': 0}
    for line in ('[alpha] hello\n', '[alpha] two\n', '[beta] oops\n'):
        assert line in text
    assert '[launcher] alpha exited with code 0' in text


def test_stop_forwards_sigint_and_children_exit_cleanly():
    """stop() sends SIGINT; a child that handles it exits 0 without SIGTERM."""
    out = io.StringIO()
    launcher = Launcher(out=out, sigint_timeout_s=20.0)
    launcher.add_process('polite', python_command(POLITE))
    launcher.start()
    wait_for(lambda: _ready(launcher), 20.0, what='child ready')
    assert launcher.stop() == {'polite': 0}
    assert '[polite] got SIGINT' in out.getvalue()
    assert 'SIGTERM' not in out.getvalue()


def test_escalates_to_sigterm_then_sigkill():
    """A child deaf to SIGINT gets SIGTERM; one deaf to both gets SIGKILL."""
    out = io.StringIO()
    launcher = Launcher(out=out, sigint_timeout_s=0.3, sigterm_timeout_s=0.3)
    launcher.add_process('no_int', python_command(DEAF_TO_SIGINT))
    launcher.add_process('deaf', python_command(DEAF))
    launcher.start()
    wait_for(lambda: _ready(launcher), 20.0, what='children ready')
    codes = launcher.stop()
    assert codes == {'no_int': -signal.SIGTERM, 'deaf': -signal.SIGKILL}
    text = out.getvalue()
    assert 'SIGTERM to no_int, deaf' in text and 'SIGKILL to deaf' in text
    assert launcher.processes[1].needed_kill and not launcher.processes[0].needed_kill


def test_a_dead_required_child_is_reported_and_stops_the_rest():
    """A required child that dies is reported; the others are stopped; run() returns 1."""
    out = io.StringIO()
    launcher = Launcher(out=out, sigint_timeout_s=20.0)
    launcher.add_process('crasher', python_command('import sys; sys.exit(3)'), required=True)
    launcher.add_process('polite', python_command(POLITE))
    assert launcher.run() == 1
    text = out.getvalue()
    assert '[launcher] crasher exited with code 3 (died) and is required: stopping all' in text
    assert launcher.processes[1].returncode is not None


def test_a_dead_optional_child_is_reported_while_others_run():
    """An optional child's death is reported once; wait() keeps watching the others."""
    out = io.StringIO()
    launcher = Launcher(out=out)
    launcher.add_process('crasher', python_command('import os; os.kill(os.getpid(), 9)'))
    launcher.add_process('polite', python_command(POLITE))
    launcher.start()
    wait_for(lambda: launcher.wait(timeout_s=0.05) is False
             and 'crasher was killed' in out.getvalue(), 20.0, what='the death report')
    assert 'crasher was killed by signal 9 (died)' in out.getvalue()
    assert launcher.processes[1].running()
    launcher.stop()


def test_launcher_process_forwards_ctrl_c(tmp_path):
    """SIGINT to a launcher process reaches every child; the launcher then exits 0."""
    script = tmp_path / 'launch_two.py'
    script.write_text(
        'import sys\n'
        'from binaural_ssl.launch import Launcher\n'
        'launcher = Launcher(sigint_timeout_s=20.0)\n'
        f'for name in ("one", "two"):\n'
        f'    launcher.add_process(name, [sys.executable, "-c", {POLITE!r}])\n'
        'sys.exit(launcher.run())\n')
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    lines = []
    try:
        for line in proc.stdout:
            lines.append(line)
            if sum('] ready' in x for x in lines) == 2:
                break
        proc.send_signal(signal.SIGINT)
        rest, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    text = ''.join(lines) + rest
    assert proc.returncode == 0, text
    assert '[one] got SIGINT' in text and '[two] got SIGINT' in text
    assert '[launcher] stop requested' in text


def test_add_node_builds_the_ros_command():
    """add_node: executable, --ros-args, the node's params file, -p overrides, -r remaps."""
    launcher = Launcher(out=io.StringIO())
    proc = launcher.add_node('bag_player', params={'rate': 2.0, 'loop': True, 'bag': '/x y',
                                                   'topics': ['/a', '/b']},
                             remaps={'/audio/stereo': '/robot/audio'})
    cmd = proc.cmd
    base = node_command('bag_player')  # console script, or python -m before installing
    assert cmd[:len(base)] == base
    assert base[-1].endswith('bag_player')
    i = cmd.index('--ros-args')
    assert cmd[i + 1:i + 3] == ['--params-file', str(config_dir() / 'bag_player.yaml')]
    for arg in ('rate:=2.0', 'loop:=true', 'bag:=/x y', 'topics:=[/a, /b]',
                '/audio/stereo:=/robot/audio'):
        assert arg in cmd
    with pytest.raises(ParameterError, match='added already'):
        launcher.add_node('bag_player')
    with pytest.raises(ParameterError, match='does not exist'):
        launcher.add_node('ssl_node', params_file='/no/such.yaml')


def test_ros_value_and_node_command():
    """YAML texts for -p and the console-script lookup."""
    assert ros_value(True) == 'true'
    assert ros_value('1.0') == "'1.0'"
    assert ros_value(3) == '3'
    assert ros_value([1.5, 2.0]) == '[1.5, 2.0]'
    assert node_command('no_such_node_xyz') == [sys.executable, '-m',
                                                'binaural_ssl.nodes.no_such_node_xyz']


def _script(name, *argv):
    """Run a launch script; return (exit code, stdout, stderr)."""
    proc = subprocess.run([sys.executable, str(REPO / 'launch_scripts' / name), *argv],
                          capture_output=True, text=True, timeout=120)
    return proc.returncode, proc.stdout, proc.stderr


@pytest.mark.parametrize('script,argv,message', [
    ('robot.py', ['--param', 'ssl_node=3'], '--param must look like NODE:NAME:=VALUE'),
    ('robot.py', ['--param', 'virtual_room_node:seed:=1'], 'not in this set'),
    ('virtual_room.py', ['--remap', '/a'], '--remap must look like FROM:=TO'),
    ('replay.py', ['--bag', '/no/such/bag'], 'no bag at /no/such/bag'),
    ('replay.py', ['--bag', '.', '--rate', '0'], '--rate must be between'),
])
def test_launch_scripts_reject_bad_options(script, argv, message):
    """Bad options: one line on stderr, exit 1, nothing started."""
    code, out, err = _script(script, *argv)
    assert code == 1 and err.count('\n') == 1 and message in err, err


def test_running_works_as_attribute_and_call():
    """``proc.running`` and ``proc.running()`` agree, before and after the child ends."""
    launcher = Launcher(out=io.StringIO())
    proc = launcher.add_process('quick', python_command('print("ready", flush=True)'))
    assert not proc.running and not proc.running()
    launcher.start()
    launcher.wait(timeout_s=30.0)
    launcher.stop()
    assert proc.returncode == 0
    assert not proc.running and proc.running() is False
