"""Peers that die in the middle of a trial: the trial fails with a reason that names the node, and
the run then stops with a non-zero status within peer_timeout, or goes on once the peer is back.
Never a hang, never a silent ``not_settled``.

A peer is killed with SIGKILL (a crash: no goodbye to the graph, its endpoints stay until their
lease ends). The graphs run on Fast DDS over UDP only, as the other graph tests do (conftest.py:
over shared memory a dead reader stalls the plant's publish for a second), each test in a ROS
domain of its own, so nothing of a killed peer reaches the next test.
"""

import signal
import time

import pandas as pd
import pytest
from graph_tools import experiment, read_until, wait_for_log
from launch_graph import ros2_run, stop

pytestmark = [pytest.mark.graph, pytest.mark.usefixtures('own_ros_domain')]
# [s] The experiment's one timeout for a peer to appear at start-up and to come back once lost
# (the behaviour under test). 2 s failed at start-up on a cold machine (the plant not yet seen,
# though up); 10 s keeps the come-back bound short. (A separate start-up timeout in the
# experiment would let this be short again.)
PEER_TIMEOUT = 10.0
STALL_TIMEOUT = 0.5  # [s] the node's default: a silence this long fails the trial
READY_TIMEOUT = 120.0  # [s] for a node to be up: generous, a cold machine compiles and imports


def single_trial_design(path, trials=1):
    rows = {'trial': list(range(1, trials + 1)), 'm': [5.0] * trials, 'Ps': [0.4] * trials,
            'd': [0.025] * trials}
    pd.DataFrame(rows).to_csv(path, index=False)
    return path


def start_graph(clock_mode, log):
    """Plant and controller, once both are up (the experiment's peer_timeout is short here)."""
    plant = ros2_run('pneu_plant', 'plant', '-p', f'clock_mode:={clock_mode}', log=log)
    controller = ros2_run('pneu_fuzzy_controller', 'controller', log=log)
    wait_for_log(log.name, ['plant up', 'controller up'], timeout=READY_TIMEOUT)
    return plant, controller


def start_experiment(tmp_path, trials=1, duration=60.0, peer_timeout=PEER_TIMEOUT,
                     stall_timeout=STALL_TIMEOUT):
    """The experiment on a design of ``trials`` equal runs, into tmp_path/r, no analysis."""
    return experiment('-p', f'design:={single_trial_design(tmp_path / "d.csv", trials)}',
                      '-p', f'duration:={duration}', '-p', f'results_dir:={tmp_path / "r"}',
                      '-p', 'analyze:=false', '-p', f'peer_timeout:={peer_timeout}',
                      '-p', f'stall_timeout:={stall_timeout}')


@pytest.mark.parametrize('clock_mode', ['lockstep', 'realtime'])
def test_a_controller_stopped_mid_trial_fails_the_trial_and_stops_the_run(clock_mode, tmp_path):
    with (tmp_path / 'nodes.log').open('wb') as log:
        plant, controller = start_graph(clock_mode, log)
        try:
            run = start_experiment(tmp_path)
            output = read_until(run, 'recording', timeout=READY_TIMEOUT)
            time.sleep(0.5)
            controller.send_signal(signal.SIGKILL)
            killed = time.monotonic()
            output += run.communicate(timeout=PEER_TIMEOUT + 60.0)[0]
            elapsed = time.monotonic() - killed
        finally:
            stop(run)
            for node in (plant, controller):
                stop(node)
    assert run.returncode == 3, output
    # Detected within the stall timeout, then at most peer_timeout of waiting (plus slack for a
    # loaded machine).
    assert elapsed < STALL_TIMEOUT + PEER_TIMEOUT + 10.0, output
    row = pd.read_csv(tmp_path / 'r' / 'trials.csv').iloc[0]
    assert row['status'].startswith('failed: controller stopped answering at t = '), row
    assert 'did not come back' in output


def test_the_run_goes_on_when_the_controller_comes_back(tmp_path):
    with (tmp_path / 'nodes.log').open('wb') as log:
        plant, controller = start_graph('lockstep', log)
        try:
            # Here the peer comes back, so a generous peer_timeout costs nothing; and trial 2
            # must be ok, so no 0.5 s stall of a loaded machine may fail it (the kill is still
            # seen, within the 5 s).
            run = start_experiment(tmp_path, trials=2, duration=10.0,
                                   peer_timeout=READY_TIMEOUT, stall_timeout=5.0)
            output = read_until(run, 'recording', timeout=READY_TIMEOUT)
            controller.send_signal(signal.SIGKILL)
            output += read_until(run, 'to come back', timeout=60.0)
            controller = ros2_run('pneu_fuzzy_controller', 'controller', log=log)
            output += run.communicate(timeout=READY_TIMEOUT + 180.0)[0]
        finally:
            stop(run)
            for node in (plant, controller):
                stop(node)
    assert run.returncode == 4, output  # done, with a failed trial to run again
    table = pd.read_csv(tmp_path / 'r' / 'trials.csv')
    assert table.loc[0, 'status'].startswith('failed: controller stopped answering')
    assert table.loc[1, 'status'] == 'ok', output


def test_a_plant_killed_mid_trial_fails_the_trial_naming_it(tmp_path):
    with (tmp_path / 'nodes.log').open('wb') as log:
        plant, controller = start_graph('realtime', log)
        try:
            run = start_experiment(tmp_path)
            output = read_until(run, 'recording', timeout=READY_TIMEOUT)
            plant.send_signal(signal.SIGKILL)
            output += run.communicate(timeout=PEER_TIMEOUT + 60.0)[0]
        finally:
            stop(run)
            for node in (plant, controller):
                stop(node)
    assert run.returncode == 3, output
    row = pd.read_csv(tmp_path / 'r' / 'trials.csv').iloc[0]
    # (named as discovery knows it: /plant while its endpoints outlive it)
    assert row['status'].startswith('failed: ') and \
        'plant stopped publishing at t = ' in row['status'], row
