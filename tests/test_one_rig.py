"""One experiment per results folder, one rig per graph, and lockstep records that lose nothing
under load (issue 22), over real processes.

The busy-loop test is the behaviour: the plant waits for the recorder (the recorder window)
instead of the recorder losing samples, so every record is complete on its first try and the
results equal the batch path to 1e-9, while two busy loops load both cores.
"""

import multiprocessing
import re
import subprocess
import time

import numpy as np
import pandas as pd
import pytest
from graph_tools import wait_for_log
from launch_graph import ros2_run, stop

from pneu_analysis.design import Design
from pneu_fuzzy_controller.fuzzy_pd import FuzzyPD
from pneu_offline.batch import run_design
from pneu_plant.model import PlantParams
from pneu_runtime.results_lock import ResultsLock

pytestmark = [pytest.mark.graph, pytest.mark.usefixtures('own_ros_domain')]
READY_TIMEOUT = 120.0  # [s] for a node to be up: generous, a cold machine compiles and imports
DURATION = 1.0  # [s] of plant time per trial


def experiment(*args, timeout=300):
    return subprocess.run(['ros2', 'run', 'pneu_experiment', 'experiment', '--ros-args',
                           '-p', 'analyze:=false', *args],
                          capture_output=True, text=True, timeout=timeout)


def design(path, trials):
    levels = [(3.0, 0.2, 0.006), (10.0, 0.6, 0.05), (5.0, 0.4, 0.025)]
    runs = [levels[i % len(levels)] for i in range(trials)]
    pd.DataFrame({'trial': range(1, trials + 1), 'm': [r[0] for r in runs],
                  'Ps': [r[1] for r in runs], 'd': [r[2] for r in runs]}).to_csv(path,
                                                                                 index=False)
    return path


@pytest.fixture()
def rig(tmp_path):
    log = (tmp_path / 'nodes.log').open('wb')
    nodes = [ros2_run('pneu_plant', 'plant', '-p', 'clock_mode:=lockstep', log=log),
             ros2_run('pneu_fuzzy_controller', 'controller', log=log)]
    wait_for_log(log.name, ['plant up', 'controller up'], timeout=READY_TIMEOUT)
    yield log
    for node in nodes:
        stop(node)
    log.close()


def _holder(folder, ready, release):
    with ResultsLock(folder, 'experiment /experiment'):
        ready.set()
        release.wait(60)


def test_a_second_experiment_into_a_held_folder_is_refused_at_once(tmp_path):
    ready, release = multiprocessing.Event(), multiprocessing.Event()
    holder = multiprocessing.Process(target=_holder, args=(tmp_path, ready, release))
    holder.start()
    try:
        assert ready.wait(30)
        run = experiment('-p', f'results_dir:={tmp_path}', timeout=180)
        ended = time.time()
        assert run.returncode == 2, run.stdout + run.stderr
        # At once once up (start-up itself takes seconds on a loaded machine): no peer is
        # waited for. The log line's stamp is the node's wall clock [s].
        up = float(re.search(r'\[(\d+\.\d+)\] \[experiment\]: experiment up', run.stderr)[1])
        assert ended - up < 10.0
        assert f'pid {holder.pid} on ' in run.stderr
        assert 'is in use by experiment /experiment' in run.stderr
    finally:
        release.set()
        holder.join(30)


def test_a_second_plant_in_the_graph_is_refused_naming_both(rig, tmp_path):
    second = ros2_run('pneu_plant', 'plant', '-p', 'clock_mode:=lockstep', log=rig)
    try:
        time.sleep(3.0)  # the second plant announces itself
        run = experiment('-p', f'design:={design(tmp_path / "d.csv", 1)}',
                         '-p', f'results_dir:={tmp_path / "results"}', '-p', 'peer_timeout:=60.0')
        assert run.returncode == 2, run.stdout + run.stderr
        assert 'two nodes publish /piston/joint_states: /plant, /plant; stop the other rig ' \
               'first' in run.stderr
        # Before any trial: at start-up, or (found late on a loaded machine) before trial 1,
        # when the table has its header but no row.
        table = tmp_path / 'results' / 'trials.csv'
        assert not table.exists() or pd.read_csv(table).empty
        assert not list((tmp_path / 'results').glob('mcap/*'))
    finally:
        stop(second)


def _busy(seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        pass


def test_lockstep_records_are_complete_under_load_and_equal_the_batch_path(rig, tmp_path):
    path = design(tmp_path / 'design.csv', 6)
    loads = [multiprocessing.Process(target=_busy, args=(240.0,)) for _ in range(2)]
    for load in loads:
        load.start()
    try:
        run = experiment('-p', f'design:={path}', '-p', f'duration:={DURATION}',
                         '-p', f'results_dir:={tmp_path / "results"}', '-p', 'peer_timeout:=60.0',
                         timeout=600)
    finally:
        for load in loads:
            load.terminate()
            load.join(10)
    assert run.returncode == 0, run.stdout + run.stderr
    assert 'running it again' not in run.stderr  # complete on the first try
    table = pd.read_csv(tmp_path / 'results' / 'trials.csv')
    batch, _ = run_design(Design.from_csv(path), PlantParams.default(), FuzzyPD.default(),
                          duration=DURATION)
    assert list(table['status']) == list(batch['status'])  # no trial failed
    for column in ('Ts', 'OS', 'ITAE', 'Fmax'):
        np.testing.assert_allclose(table[column], batch[column], rtol=1e-9, atol=1e-12,
                                   err_msg=column)
