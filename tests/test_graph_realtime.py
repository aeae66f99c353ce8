"""The experiment on a realtime plant (as with a physical valve driver): the wall clock paces the
loop, the controller answers the newest state, and every trial's record is still complete."""

import subprocess
import time

import numpy as np
import pandas as pd
import pytest
from launch_graph import ros2_run, stop

from pneu_experiment import analyze

pytestmark = pytest.mark.graph
DURATION = 1.0  # [s]


def test_a_realtime_trial_is_recorded_completely(tmp_path):
    log_path = tmp_path / 'nodes.log'
    with log_path.open('wb') as log:
        nodes = [ros2_run('pneu_plant', 'plant', '-p', 'clock_mode:=realtime', log=log),
                 ros2_run('pneu_fuzzy_controller', 'controller', log=log)]
        try:
            time.sleep(2.0)
            design = tmp_path / 'design.csv'
            pd.DataFrame({'trial': [1], 'm': [10.0], 'Ps': [0.6], 'd': [0.05]}).to_csv(
                design, index=False)
            results = tmp_path / 'results'
            run = subprocess.run(
                ['ros2', 'run', 'pneu_experiment', 'experiment', '--ros-args',
                 '-p', f'design:={design}', '-p', f'duration:={DURATION}',
                 '-p', f'results_dir:={results}', '-p', 'analyze:=false'],
                capture_output=True, text=True, timeout=120)
        finally:
            for node in nodes:
                assert stop(node) == 0
    assert run.returncode == 0, run.stdout + run.stderr
    table = pd.read_csv(results / 'trials.csv')
    assert list(table['status']) == ['ok']
    _, trajectories = analyze.replay(sorted((results / 'mcap').glob('*.mcap')),
                                     ['m', 'Ps', 'd'])
    trajectory = trajectories[1]
    assert len(trajectory['t']) == int(DURATION * 1000)
    assert not np.isnan(trajectory['P1']).any() and not np.isnan(trajectory['P2']).any()
    # The controller answers the newest state: most ticks have their own answer, not all.
    assert np.isfinite(trajectory['u']).mean() > 0.5
    nodes_log = log_path.read_text()
    assert 'ticks behind' not in nodes_log  # neither start-up nor the holds between steps
    assert 'loop latency over the last' in nodes_log
