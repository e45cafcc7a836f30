"""
The fault table (``benchmark faults``): every case holds, and a break of what it guards fails it.

Fast here (CI): the CLI cases run in this process; every mutation still applies to the code
(its piece of source is found once); the mutants of five cases, which once passed on broken
code, make their case fail. The whole check, every case in its own process, the node cases
and every mutation: ``binaural-ssl benchmark faults --mutations`` (minutes).
"""

from binaural_ssl.errors import ParameterError
from binaural_ssl.lab.benchmarks import faults
from binaural_ssl.lab.benchmarks.mutation import mutate
import pytest

pytestmark = pytest.mark.integration

# Cases whose mutants fail fast in this process (no model decode, no FIFO read that blocks).
FAST_MUTANTS = ('localize: clipped audio', 'localize --model: arrays in another folder',
                'bag info: a valid bag, alias bomb', 'localize: a NaN sample',
                'localize --model: a 5000-digit number')


@pytest.fixture(scope='module')
def table(tmp_path_factory):
    """Return the CLI cases on their files (made once for the module)."""
    return {case.name: case for case in faults.cases(faults.make_files(
        tmp_path_factory.mktemp('faults')))}


@pytest.mark.timeout(300)
def test_every_cli_case_gets_its_specific_answer(table):
    """Each case: its exit code, its line (the content, not only one line), its results."""
    rows = {name: faults.run_cli(case, in_process=True) for name, case in table.items()}
    wrong = {name: row for name, row in rows.items() if row['outcome'] not in faults.HELD}
    assert not wrong, wrong
    assert '3 estimates at +29' in rows['localize: a good file']['line']
    assert len(table) == 23


def test_every_mutation_applies_to_the_current_code(table):
    """A mutation whose piece of source is gone would test nothing: each is found once."""
    mutations = [m for case in list(table.values()) + faults.ros_cases() for m in case.mutations]
    assert len(mutations) >= len(table) + 2
    for mutation in mutations:
        undo = mutate(mutation.target, mutation.old, mutation.new)
        undo()
    with pytest.raises(ValueError, match='occurs 0 times'):
        mutate('binaural_ssl.audio:regular_file', 'no such text', '')


@pytest.mark.timeout(300)
@pytest.mark.parametrize('name', FAST_MUTANTS)
def test_a_break_of_the_guarded_code_fails_its_case(table, name):
    """The case holds, then with its mutation applied it does not (and the mutation is undone)."""
    (case,) = [case for key, case in table.items() if key.startswith(name)]
    assert faults.run_cli(case, in_process=True)['outcome'] in faults.HELD
    for mutation in case.mutations:
        row = faults.run_cli(case, mutation, in_process=True)
        assert row['outcome'] not in faults.HELD, (str(mutation), row)
    assert faults.run_cli(case, in_process=True)['outcome'] in faults.HELD


def test_the_node_cases_honour_an_exported_ros_domain_id(monkeypatch):
    """ROS_DOMAIN_ID exported: that one; unset: one of its own; nonsense: one clear error."""
    monkeypatch.setenv('ROS_DOMAIN_ID', '42')
    assert faults.ros_domain() == faults.ros_domain(1) == 42
    monkeypatch.delenv('ROS_DOMAIN_ID')
    assert 150 <= faults.ros_domain() < 220
    monkeypatch.setenv('ROS_DOMAIN_ID', 'seven')
    with pytest.raises(ParameterError, match='must be a whole number 0-232, got .seven.'):
        faults.ros_domain()
