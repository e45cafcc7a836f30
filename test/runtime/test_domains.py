"""Private ROS domains: two runs at once never hold the same ROS_DOMAIN_ID."""

import subprocess
import sys

from binaural_ssl.launch.domains import reserve_domain_id
import pytest

HOLD = ('import sys, time; from binaural_ssl.launch.domains import reserve_domain_id; '
        'print(reserve_domain_id(231, 232), flush=True); sys.stdin.read()')


def test_a_run_never_gets_the_id_another_live_run_holds():
    holder = subprocess.Popen([sys.executable, '-c', HOLD], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True)
    try:
        held = int(holder.stdout.readline())
        mine = reserve_domain_id(231, 232)
        assert {held, mine} == {231, 232}
        assert reserve_domain_id(231, 232) == mine
    finally:
        holder.stdin.close()
        holder.wait(timeout=30)


def test_a_full_range_is_one_clear_error():
    holder = subprocess.Popen([sys.executable, '-c', HOLD.replace('231, 232', '230, 230')],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert int(holder.stdout.readline()) == 230
        with pytest.raises(RuntimeError, match='230..230 are held by other runs'):
            reserve_domain_id(230, 230)
    finally:
        holder.stdin.close()
        holder.wait(timeout=30)
