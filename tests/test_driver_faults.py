"""The faults a lab makes with a physical driver (issue #17), injected into the driver double:
each gives its one clear message and a documented exit status, and nothing drives blind.

* ``check_driver`` against a 0-5 V driver with a 0-10 V range: declared, it refuses to drive
  naming both ranges; undeclared, its centre pulse moves the piston and it stops, "the valve is
  not centred at 5.0 V". Positions in mm (beyond the stroke, or scattering at rest) and gauge
  pressures fail its ``units`` check before it drives.
* The experiment on a physical rig (2-trial designs, 2 s trials): a driver clock stepping back
  or forward 10 s ends the trial at once, positions in mm and gauge pressures fail the trials
  with the plausibility line; exit 4 (failed trials), the run goes on to the next trial. A
  second controller started during trial 1 fails it naming both, and (still there) stops the
  run before trial 2 with exit 2, as the start-up check would.
"""

import contextlib
import os
import re
import signal
import subprocess

import pandas as pd
import pytest
from graph_tools import LOOSE_LOOP_LIMITS, experiment, read_until, wait_for_log, without_package
from launch_graph import stop

from pneu_runtime.status import ExitStatus

# Each test in a ROS domain of its own (conftest.py): nothing of another test's nodes is seen.
pytestmark = [pytest.mark.graph, pytest.mark.usefixtures('own_ros_domain')]
DOUBLE = ['ros2', 'run', 'pneu_contract', 'driver_double']
CONTROLLER = ['ros2', 'run', 'pneu_fuzzy_controller', 'controller']
TEN_VOLTS = ['-p', 'valve_min_voltage:=0.0', '-p', 'valve_centre_voltage:=5.0',
             '-p', 'valve_max_voltage:=10.0']
DURATION = 2.0  # [s] per trial


@contextlib.contextmanager
def nodes(commands, env, log_path, ready):
    """Start ``commands`` (each in its own process group, output to ``log_path``), wait for
    the ``ready`` lines, stop them with SIGINT at the end (SIGKILL if they hang)."""
    log = open(log_path, 'wb')  # noqa: SIM115 (closed below, after the processes)
    processes = [subprocess.Popen(c, stdout=log, stderr=subprocess.STDOUT, env=env,
                                  start_new_session=True) for c in commands]
    try:
        wait_for_log(log_path, ready, timeout=120.0)
        yield
    finally:
        for process in processes:
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGINT)
        for process in processes:
            try:
                process.wait(10.0)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait()
        log.close()


def failed_rows(stdout: str) -> dict:
    """check_driver's FAIL rows: name -> detail."""
    rows = [re.match(r'(.*?)\s{2,}FAIL\s{2,}(.*)', line) for line in stdout.splitlines()]
    return {row.group(1): row.group(2) for row in rows if row}


# -- check_driver ----------------------------------------------------------------------------------

@pytest.mark.parametrize('double_options, checker_args, failed, message', [
    pytest.param(['--declare-valve-range'], TEN_VOLTS, 'valve range',
                 'the driver declares 0/2.5/5 V, the checker has 0/5/10 V', id='declared-range'),
    pytest.param([], TEN_VOLTS, 'valve centre', 'the valve is not centred at 5.0 V',
                 id='undeclared-range'),
    pytest.param(['--position-scale', '1000', '--start-position', '0.05'], [], 'units',
                 'm is beyond the 0.2 m stroke: is the position in mm?', id='mm'),
    pytest.param(['--position-scale', '1000'], [], 'units', 'from one sample to the next (at '
                 'most 1 mm): is the position in mm?', id='mm-at-rest'),
    pytest.param(['--gauge-pressures'], [], 'units',
                 'chamber 1 reads 0 kPa absolute, below atmospheric (101 kPa): are the pressures '
                 'gauge', id='gauge'),
])
def test_check_driver_names_the_fault_and_drives_nothing_blind(tmp_path, double_options,
                                                              checker_args, failed, message):
    env = dict(os.environ)
    with nodes([DOUBLE + double_options], env, tmp_path / 'double.log', ['driver double up']):
        checker = subprocess.run(['ros2', 'run', 'pneu_contract', 'check_driver', '--ros-args',
                                  *checker_args], capture_output=True, text=True, env=env,
                                 cwd=tmp_path, timeout=120)
    report = checker.stdout + checker.stderr
    assert checker.returncode == ExitStatus.CHECKS_FAILED, report
    rows = failed_rows(checker.stdout)
    assert list(rows) == [failed], report  # the one cause; nothing driven after it
    assert message in rows[failed], report
    assert 'probe_opening' not in report and 'response' not in checker.stdout
    assert 'Traceback' not in report


# -- the experiment on a physical rig --------------------------------------------------------------

def run_experiment(tmp_path, double_options, duration=DURATION, during=None):
    """The double (with ``double_options``) and the controller, neither able to import
    pneu_plant, and a 2-trial physical-rig experiment of ``duration`` [s] trials;
    ``during(env, folder)``: a context entered once trial 1 records, left when the run has
    ended. (exit status, output, trials.csv)."""
    env = without_package('pneu_plant')
    design = tmp_path / 'design.csv'
    pd.DataFrame({'trial': [1, 2], 'm': [5.0, 5.0], 'Ps': [0.4, 0.6],
                  'd': [0.025, 0.025]}).to_csv(design, index=False)
    results = tmp_path / 'results'
    with nodes([DOUBLE + double_options, CONTROLLER], env, tmp_path / 'nodes.log',
               ['driver double up', 'controller up']):
        run = experiment('-p', 'rig:=physical', '-p', 'operator_prompt:=false',
                         '-p', f'design:={design}', '-p', 'analyze:=false',
                         '-p', f'duration:={duration}', '-p', f'results_dir:={results}',
                         # (a loaded machine stalled the double 0.83 s once: no stall is
                         # tested here)
                         '-p', 'stall_timeout:=2.0', *LOOSE_LOOP_LIMITS, env=env)
        try:
            output = read_until(run, 'recording', timeout=120.0) if during else ''
            with during(env, tmp_path) if during else contextlib.nullcontext():
                output += run.communicate(timeout=180)[0]
        finally:
            stop(run)
    assert 'Traceback' not in output, output
    return run.returncode, output, pd.read_csv(results / 'trials.csv')


@contextlib.contextmanager
def second_commander(env, folder):
    """A leftover controller, ``/controller_old``, started while trial 1 records."""
    with nodes([[*CONTROLLER, '--ros-args', '-r', '__node:=controller_old']], env,
               folder / 'second.log', ['controller up']):
        yield


def test_a_second_commander_during_a_trial_fails_it_naming_both(tmp_path):
    # 6 s trials: the leftover controller starts (a second or two) and is seen within the first.
    status, output, table = run_experiment(tmp_path, [], duration=6.0,
                                           during=second_commander)
    both = ('two nodes publish /valve/command: /controller, /controller_old; only /controller '
            'may command the valve')
    assert list(table['status']) == [f'failed: {both}'], table
    # Still there before trial 2: the one-rig check refuses to go on, as at start-up.
    assert status == ExitStatus.USAGE, output
    assert f'before trial 2: {both}' in output, output


@pytest.mark.parametrize('double_options, first, second', [
    pytest.param(['--clock-step', '-10', '1.0'],
                 r'failed: driver clock stepped back 10\.000 s at t = 1\.\d{3} s', 'next',
                 id='clock-step-back'),
    pytest.param(['--clock-step', '10', '1.0'],
                 r'failed: driver clock stepped forward (9\.9[5-9]\d|10\.0[0-4]\d) s at '
                 r't = 1\.\d{3} s', 'next',
                 id='clock-step-forward'),  # (ahead of the receipts: their jitter, < 50 ms)
    pytest.param(['--position-scale', '1000', '--position-noise', '0'],
                 r'failed: x = .* m is beyond the 0\.2 m stroke: is the position in mm',
                 'same', id='mm'),
    pytest.param(['--gauge-pressures'],
                 r'failed: chamber 1 reads \d+ kPa absolute, below atmospheric \(101 kPa\): are '
                 'the pressures gauge', 'same', id='gauge'),
])
def test_a_faulty_driver_fails_the_trial_with_its_reason(tmp_path, double_options,
                                                         first, second):
    status, output, table = run_experiment(tmp_path, double_options)
    assert status == ExitStatus.FAILED_TRIALS, output
    statuses = list(table['status'])
    assert len(statuses) == 2, table
    assert re.match(first, statuses[0]), statuses
    if second == 'same':
        assert re.match(first, statuses[1]), statuses
        # No metrics of readings in the wrong units.
        assert 'Ts' not in table or table['Ts'].isna().all(), table
    else:  # the run went on: the next trial ran and has its metrics (its loop may be slow)
        assert statuses[1] == 'ok' or statuses[1].startswith('failed: loop'), statuses
        assert table['Ts'].notna().iloc[1], table
