"""
The robot split over two network namespaces (``benchmark two-machines --quick``), a cut link.

Needs root and network namespaces: where the kernel refuses, the test skips with its reason.
"""

import json
import subprocess
import sys

from binaural_ssl.lab.benchmarks import two_machines
from binaural_ssl.launch.launcher import cli_command
import pytest

pytestmark = [pytest.mark.integration, pytest.mark.slow]
RATE = 16000
CHUNK = 1024       # the virtual room's chunk (frames)


def test_the_split_loop_survives_a_cut_link(tmp_path):
    """UDP only; the loop holds; the cut is counted; every utterance answered or dropped."""
    reason = two_machines.unavailable()
    if reason:
        pytest.skip(f'no network namespaces here: {reason}')
    out = tmp_path / 'run.json'
    proc = subprocess.run(
        cli_command('benchmark', 'two-machines', '--quick', '--out-dir', tmp_path,
                    '--json', out), capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    run = json.loads(out.read_text())
    # Torn down: no namespace of that run is left.
    listing = subprocess.run(['ip', 'netns', 'list'], capture_output=True, text=True).stdout
    assert not any(name in listing for name in run['namespaces'].values())
    # A real split: no node (nor the monitor) mapped a Fast DDS shared-memory segment.
    assert run['shm'] and all(n == 0 for n in run['shm'].values()), run['shm']
    assert run['sides']['recognizer'] == ['asr_bridge_node']
    # The cut was made and undone, and while it lasted the robot went on localizing.
    cut = run['during_cut']
    assert cut['up_s'] - cut['down_s'] >= 5.0
    assert cut['ssl_estimates'] > 0
    # Across the link nothing was lost but the cut (and what the room itself skipped, behind
    # real time on a busy machine); the ASR bridge counted the cut.
    skipped = run['log']['room']['skipped'] * CHUNK
    asr = run['losses']['asr_bridge_node']
    assert asr['before'] + asr['after'] <= skipped, run['losses']
    assert 3.0 * RATE <= asr['cut'] <= (cut['up_s'] - cut['down_s'] + 1.0) * RATE + skipped
    # Every utterance was answered or dropped with a reason; the lost span is one.
    rows = run['utterances']
    assert len(rows) == 6 and all(row['status'] != 'none' for row in rows), rows
    assert any(row['status'] == 'dropped' and 'lost in transit' in row['reason']
               for row in rows if row['when'] == 'cut')
    # The loop held: sentences came back over the link, before and after the cut, and the
    # localizer found the talkers.
    assert any(row['correct'] for row in rows if row['when'] == 'before'), rows
    assert cut['first_result_after_s'] is not None
    errors = [abs(row['estimated_azimuth_deg'] - row['true_azimuth_deg']) for row in rows
              if row['estimated_azimuth_deg'] is not None]
    assert sum(error < 20.0 for error in errors) > len(rows) / 2, errors
    print(proc.stdout, file=sys.stderr)
