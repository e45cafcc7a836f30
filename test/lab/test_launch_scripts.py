"""The launch scripts' node sets as --dry-run prints them (replay.py plays a bag of the lab)."""

from pathlib import Path
import subprocess
import sys

from audio_common_test_utils import write_bag
from binaural_ssl.lab.bag_record import record_scene
import numpy as np
import pytest
from scene_test_utils import T0_NS, TinyScene

REPO = Path(__file__).resolve().parents[2]


def _script(name, *argv):
    """Run a launch script; return (exit code, stdout, stderr)."""
    proc = subprocess.run([sys.executable, str(REPO / 'launch_scripts' / name), *argv],
                          capture_output=True, text=True, timeout=120)
    return proc.returncode, proc.stdout, proc.stderr


@pytest.mark.parametrize('script,argv,nodes', [
    ('robot.py', [], ['ssl_node', 'head_controller_node', 'asr_bridge_node']),
    ('virtual_room.py', [], ['mock_neck_node', 'virtual_room_node', 'ssl_node',
                             'head_controller_node', 'asr_bridge_node']),
    ('replay.py', ['--bag', 'BAG'], ['ssl_node', 'head_controller_node', 'asr_bridge_node',
                                     'mock_neck_node', 'bag_player']),
])
def test_launch_scripts_build_their_node_sets(tmp_path, script, argv, nodes):
    """Each launch script starts its nodes, each with its params file and the overrides."""
    bag = record_scene(TinyScene(np.random.default_rng(3), seconds=0.5), tmp_path / 'b',
                       start_time_ns=T0_NS)
    argv = [str(bag) if a == 'BAG' else a for a in argv]
    code, out, err = _script(script, '--dry-run', '--param', 'ssl_node:window_s:=0.4',
                             '--remap', '/audio/stereo:=/robot/audio', *argv)
    assert code == 0, err
    lines = out.splitlines()
    assert [line.split(':')[0] for line in lines] == nodes
    for line in lines:
        name = line.split(':')[0]
        assert f'--params-file {REPO / "config" / name}.yaml' in line
        assert '-r /audio/stereo:=/robot/audio' in line
    assert '-p window_s:=0.4' in lines[nodes.index('ssl_node')]
    if script == 'replay.py':
        assert all('use_sim_time:=true' in line for line in lines[:4])
        assert f'bag:={bag}' in lines[-1] and 'wait_for_subscribers:=2' in lines[-1]
        assert '-r /joint_states:=/mock_neck/joint_states' in lines[3]


def test_audio_common_adds_the_relay_at_ssl_nodes_rate(tmp_path):
    """--audio-common: the relay, its YAML and ssl_node's rate; replay waits through it."""
    code, out, err = _script('robot.py', '--dry-run', '--audio-common', 'AudioStamped',
                             '--param', 'ssl_node:sample_rate_hz:=48000')
    assert code == 0, err
    relay = out.splitlines()[-1]
    assert relay.startswith('audio_common_relay: ')
    assert '-m binaural_ssl.nodes.audio_common_relay' in relay
    assert f'--params-file {REPO / "config" / "audio_common_relay.yaml"}' in relay
    assert all(f'-p {p}' in relay for p in (
        'input:=AudioStamped', 'sample_rate_hz:=48000', 'min_subscribers:=0')), relay

    bag = write_bag('ros_drivers', tmp_path / 'ac', np.zeros((8000, 2), np.int16),
                    rate_hz=16000, t0_ns=T0_NS)
    code, out, err = _script('replay.py', '--dry-run', '--bag', str(bag), '--audio-common',
                             'AudioDataStamped')
    assert code == 0, err
    lines = {line.split(':')[0]: line for line in out.splitlines()}
    assert 'min_subscribers:=2' in lines['audio_common_relay']
    assert 'wait_topics:=[/audio_stamped, /audio_info]' in lines['bag_player']
    assert 'wait_for_subscribers:=1' in lines['bag_player']


def test_robot_sample_rate_reaches_both_nodes_and_the_relay():
    """robot.py --sample-rate-hz: one option for the rate of every node that reads the audio."""
    code, out, err = _script('robot.py', '--dry-run', '--audio-common', 'AudioDataStamped',
                             '--sample-rate-hz', '48000')
    assert code == 0, err
    lines = {line.split(':')[0]: line for line in out.splitlines()}
    for name in ('ssl_node', 'asr_bridge_node', 'audio_common_relay'):
        assert '-p sample_rate_hz:=48000' in lines[name], lines[name]
    assert 'sample_rate_hz' not in lines['head_controller_node']


def test_replay_of_audio_common_refuses_a_bag_without_its_topics(tmp_path):
    """A bag of /audio/stereo replayed as audio_common: one line naming the missing topic."""
    bag = record_scene(TinyScene(np.random.default_rng(3), seconds=0.5), tmp_path / 'b',
                       start_time_ns=T0_NS)
    code, out, err = _script('replay.py', '--bag', str(bag), '--audio-common',
                             'AudioDataStamped')
    assert code == 1 and err.count('\n') == 1, err
    assert 'has no /audio_stamped to replay' in err     # /audio_info may be missing
