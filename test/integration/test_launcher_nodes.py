"""The launcher with the real bag player node: its params file, logs, a loop stopped by SIGINT."""

import io
from pathlib import Path

from binaural_ssl.lab.bag_record import record_scene
from binaural_ssl.launch import Launcher
import numpy as np
import pytest
from ros_test_utils import unique_domain_env, wait_for
from scene_test_utils import T0_NS, TinyScene

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.ros
@pytest.mark.integration
def test_launches_the_bag_player_node_with_its_params_file(tmp_path):
    """The real bag player as a launched node: params file accepted, logs prefixed, exit 0."""
    bag = record_scene(TinyScene(np.random.default_rng(3), seconds=0.5), tmp_path / 'b',
                       start_time_ns=T0_NS)
    out = io.StringIO()
    launcher = Launcher(env=unique_domain_env(), out=out, sigint_timeout_s=20.0)
    launcher.add_node('bag_player', params={'bag': str(bag), 'rate': 10.0})
    assert launcher.run() == 0, out.getvalue()
    text = out.getvalue()
    assert '--params-file' in text and str(REPO / 'config' / 'bag_player.yaml') in text
    assert '[bag_player] [INFO]' in text and 'played 36 messages' in text


@pytest.mark.ros
@pytest.mark.integration
def test_looping_bag_player_stops_on_sigint(tmp_path):
    """A looping player stops on the forwarded SIGINT alone (no SIGTERM), with exit code 0."""
    bag = record_scene(TinyScene(np.random.default_rng(4), seconds=0.5), tmp_path / 'b',
                       start_time_ns=T0_NS)
    out = io.StringIO()
    launcher = Launcher(env=unique_domain_env(), out=out, sigint_timeout_s=20.0)
    launcher.add_node('bag_player', params={'bag': str(bag), 'loop': True, 'rate': 4.0})
    launcher.start()
    wait_for(lambda: 'playing ' in out.getvalue(), 30.0, what='the player to start')
    codes = launcher.stop()
    text = out.getvalue()
    assert codes == {'bag_player': 0}, text
    assert 'SIGTERM' not in text and '[bag_player] [INFO]' in text
