"""The experiment on a physical rig: controller + experiment (``rig:=physical``) against the
hardware-like driver double, with ``pneu_plant`` absent from the workspace of every process of
the graph (any import of it would fail). Every trial must come out ok with a complete MCAP
record, the operator must be told what to set, and with ``operator_prompt`` the experiment must
wait for ``experiment/continue``."""

import json
import subprocess
import time

import pandas as pd
import pytest
import rclpy
from graph_tools import (
    LOOSE_LOOP_LIMITS,
    experiment,
    read_until,
    wait_for_log,
    without_package,
)
from launch_graph import ros2_run, stop
from std_srvs.srv import Trigger

import pneu_recording as recording

pytestmark = pytest.mark.graph
DURATION = 1.5  # [s]


@pytest.fixture()
def rig(tmp_path):
    """The driver double and the controller, neither able to import pneu_plant."""
    env = without_package('pneu_plant')
    log = (tmp_path / 'nodes.log').open('wb')
    nodes = [ros2_run('pneu_contract', 'driver_double', log=log, env=env),
             ros2_run('pneu_fuzzy_controller', 'controller', log=log, env=env)]
    wait_for_log(log.name, ['driver double up', 'controller up'], timeout=120.0)
    yield env
    for node in nodes:
        assert stop(node) == 0
    log.close()
    assert 'ModuleNotFoundError' not in (tmp_path / 'nodes.log').read_text()


def design(tmp_path, trials):
    path = tmp_path / 'design.csv'
    # Ps at the double's 0.4 MPa: no operator turns its regulator, and a chamber above the
    # supply a trial sets fails that trial (pneu_contract.plausibility).
    runs = [(3.0, 0.4, 0.006), (10.0, 0.4, 0.05), (10.0, 0.4, 0.05)][:trials]
    pd.DataFrame({'trial': range(1, trials + 1), 'm': [r[0] for r in runs],
                  'Ps': [r[1] for r in runs], 'd': [r[2] for r in runs]}).to_csv(path,
                                                                             index=False)
    return path


def test_a_physical_rig_runs_the_experiment_without_the_emulator(rig, tmp_path):
    results = tmp_path / 'results'
    run = subprocess.run(
        ['ros2', 'run', 'pneu_experiment', 'experiment', '--ros-args', '-p', 'rig:=physical',
         '-p', 'operator_prompt:=false', '-p', f'design:={design(tmp_path, 3)}',
         '-p', f'duration:={DURATION}', '-p', f'results_dir:={results}',
         *LOOSE_LOOP_LIMITS], capture_output=True, text=True, timeout=300, env=rig)
    output = run.stdout + run.stderr
    assert run.returncode == 0, output
    assert 'ModuleNotFoundError' not in output and 'Traceback' not in output
    table = pd.read_csv(results / 'trials.csv')
    assert list(table['status']) == ['ok'] * 3, table[['trial', 'status']]
    # The factors recorded are the ones the design asked the operator for.
    assert list(table['m']) == [3.0, 10.0, 10.0] and list(table['d']) == [0.006, 0.05, 0.05]
    # Told once per change of the settings: trials 2 and 3 share theirs.
    assert output.count('operator: set the load to') == 2
    assert 'fit the 6 mm cylinder' in output and 'fit the 50 mm cylinder' in output
    # A physical rig's record has no 1 ms grid; it is complete by rate and gaps.
    assert (table['state_rate'] - 1000.0).abs().max() < 50.0
    assert (table['max_gap'] < 0.02).all()
    readable, problems = recording.read_trials(sorted((results / 'mcap').glob('*.mcap')))
    assert problems == [] and len(readable) == 3
    for path, metadata, arrays in readable:
        assert recording.check_complete(metadata, arrays) is None, path
        assert metadata['rig'] == 'physical' and metadata['clock_mode'] == ''
        assert arrays['t'][-1] > DURATION - 0.01
    analysis = json.loads((results / 'analysis.json').read_text())
    assert analysis['n_trials'] == 3


def test_the_operator_is_waited_for(rig, tmp_path):
    results = tmp_path / 'results'
    run = experiment('-p', 'rig:=physical', '-p', f'design:={design(tmp_path, 1)}',
                     '-p', f'duration:={DURATION}', '-p', f'results_dir:={results}',
                     '-p', 'analyze:=false', *LOOSE_LOOP_LIMITS, env=rig)
    try:
        output = read_until(run, 'then call /experiment/continue', timeout=60.0)
        time.sleep(1.0)
        assert not (results / 'trials.csv').exists() or \
            len(pd.read_csv(results / 'trials.csv')) == 0  # nothing runs before the operator
        rclpy.init()
        node = rclpy.create_node('operator')
        try:
            client = node.create_client(Trigger, '/experiment/continue')
            assert client.wait_for_service(timeout_sec=60.0)
            future = client.call_async(Trigger.Request())
            rclpy.spin_until_future_complete(node, future, timeout_sec=30.0)
            assert future.result().success
        finally:
            node.destroy_node()
            rclpy.shutdown()
        output += run.communicate(timeout=120)[0]
    finally:
        stop(run)
    assert run.returncode == 0, output
    assert list(pd.read_csv(results / 'trials.csv')['status']) == ['ok']
