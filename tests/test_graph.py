"""The node graph over real topics: plant and controller as `ros2 run` processes, two or
composed in one (`pneu_bringup emulated_rig`).

The lockstep graph must give exactly what the batch path gives (same plant and controller code,
same stepping), the MCAP replay must give the same metrics again, bad parameters must be
rejected over the parameter service, a dead peer must end the experiment with a clear message
instead of a hang, a results folder holds one experiment, and a setpoint beyond the stroke is
refused with the reason.
"""

import subprocess
import time

import numpy as np
import pandas as pd
import pytest
import rclpy
import yaml
from graph_tools import wait_for_log
from launch_graph import ros2_run, stop
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

import pneu_recording as recording
from pneu_analysis import analyze
from pneu_analysis.design import Design
from pneu_fuzzy_controller.fuzzy_pd import FuzzyPD
from pneu_offline.batch import run_design
from pneu_plant.model import PlantParams

pytestmark = pytest.mark.graph
DURATION = 1.0  # [s] of plant time per trial


# Plant and controller as two processes (the physical rig's topology, composed:=false) and
# composed in one (the launch file's default for the emulator): the same graph to the experiment.
FORMS = {
    'two-processes': [('pneu_plant', 'plant', '-p', 'clock_mode:=lockstep'),
                      ('pneu_fuzzy_controller', 'controller')],
    'composed': [('pneu_bringup', 'emulated_rig', '-p', 'clock_mode:=lockstep')],
}


@pytest.fixture(scope='module', params=list(FORMS))
def graph(request, tmp_path_factory):
    logs = open(tmp_path_factory.mktemp('logs') / 'nodes.log', 'wb')  # noqa: SIM115
    nodes = [ros2_run(*command, log=logs) for command in FORMS[request.param]]
    # Ready when both say so (a cold, loaded machine takes seconds to import and compile).
    wait_for_log(logs.name, ['plant up', 'controller up'], timeout=120.0)
    yield nodes
    for node in nodes:
        assert stop(node) == 0
    logs.close()


def test_lockstep_graph_equals_the_batch_path(graph, tmp_path):
    design_path = tmp_path / 'design.csv'
    pd.DataFrame({'trial': [1, 2], 'm': [3.0, 10.0], 'Ps': [0.6, 0.4],
                  'd': [0.025, 0.05]}).to_csv(design_path, index=False)
    results = tmp_path / 'results'
    run = subprocess.run(['ros2', 'run', 'pneu_experiment', 'experiment', '--ros-args',
                          '-p', f'design:={design_path}', '-p', f'duration:={DURATION}',
                          '-p', f'results_dir:={results}', '-p', 'analyze:=false'],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    graph_table = pd.read_csv(results / 'trials.csv')
    batch_table, _ = run_design(Design.from_csv(design_path), PlantParams.default(),
                                FuzzyPD.default(), duration=DURATION)
    for column in ('Ts', 'OS', 'ITAE', 'Fmax', 'ess'):
        np.testing.assert_allclose(graph_table[column], batch_table[column], rtol=1e-9,
                                   atol=1e-12, err_msg=column)
    readable, problems = recording.read_trials(sorted((results / 'mcap').glob('*.mcap')))
    assert problems == []
    replayed, replays, problems = analyze.replay(readable, ['m', 'Ps', 'd'])
    assert problems == []
    trajectories = {trial: replay['arrays'] for trial, replay in replays.items()}
    for column in ('Ts', 'OS', 'ITAE', 'Fmax'):
        np.testing.assert_allclose(replayed[column], graph_table[column], rtol=1e-12)
    assert len(trajectories[1]['t']) == int(DURATION * 1000)
    for trial in (1, 2):  # complete: every tick has its pressures and its answer
        for column in ('P1', 'P2', 'u'):
            assert not np.isnan(trajectories[trial][column]).any(), (trial, column)
    # Lockstep answers every state; the loop-quality columns say so.
    assert (graph_table['answered'] == 1.0).all()
    assert (graph_table['skipped_ticks'] == 0).all() and (graph_table['gaps'] == 0).all()
    definition = yaml.safe_load((results / 'experiment.yaml').read_text())
    assert definition['definition']['setpoint'] == 0.1
    assert definition['sessions'][0]['versions']['numpy']

    # The same folder with another setpoint is another experiment: refused, nothing touched.
    before = (results / 'trials.csv').read_text()
    again = subprocess.run(['ros2', 'run', 'pneu_experiment', 'experiment', '--ros-args',
                            '-p', f'design:={design_path}', '-p', f'duration:={DURATION}',
                            '-p', 'setpoint:=0.12', '-p', f'results_dir:={results}',
                            '-p', 'analyze:=false'], capture_output=True, text=True,
                           timeout=120)
    assert again.returncode == 2, again.stdout + again.stderr
    assert 'holds a different experiment (setpoint: 0.1 -> 0.12)' in again.stderr
    assert (results / 'trials.csv').read_text() == before


def test_a_setpoint_beyond_the_stroke_is_refused_with_the_reason(graph, tmp_path):
    run = subprocess.run(['ros2', 'run', 'pneu_experiment', 'experiment', '--ros-args',
                          '-p', 'setpoint:=0.5', '-p', f'results_dir:={tmp_path}',
                          '-p', 'analyze:=false'], capture_output=True, text=True, timeout=60)
    assert run.returncode == 2
    assert "setpoint = 0.5 m must lie in (0, 0.2] m: the plant's stroke is 0.2 m" in run.stderr
    assert 'Traceback' not in run.stdout + run.stderr


def test_plant_rejects_bad_parameters_as_a_whole(graph):
    rclpy.init()
    node = rclpy.create_node('parameter_probe')
    try:
        client = AsyncParameterClient(node, 'plant')
        assert client.wait_for_services(timeout_sec=60.0)

        def set_atomically(*changes):
            future = client.set_parameters_atomically(
                [Parameter(n, value=v) for n, v in changes])
            rclpy.spin_until_future_complete(node, future, timeout_sec=30.0)
            return future.result().result

        def load_mass():
            future = client.get_parameters(['load_mass'])
            rclpy.spin_until_future_complete(node, future, timeout_sec=30.0)
            return future.result().values[0].double_value

        before = load_mass()
        result = set_atomically(('load_mass', before + 2.0), ('breakaway_force', 0.1))
        assert not result.successful
        assert 'breakaway_force = 0.1 N must be >= coulomb_friction' in result.reason
        assert load_mass() == before  # nothing of the rejected change was applied
        result = set_atomically(('bore', -0.01))
        assert not result.successful and 'bore' in result.reason and '-0.01' in result.reason
        assert set_atomically(('load_mass', before + 2.0)).successful
        assert load_mass() == before + 2.0
        assert set_atomically(('load_mass', before)).successful
    finally:
        node.destroy_node()
        rclpy.shutdown()


def test_a_dead_plant_ends_the_experiment_clearly(tmp_path):
    start = time.monotonic()
    run = subprocess.run(['ros2', 'run', 'pneu_experiment', 'experiment', '--ros-args',
                          '-p', 'plant_node:=no_such_plant', '-p', 'peer_timeout:=1.0',
                          '-p', 'startup_timeout:=1.0',  # the start-up wait is under test
                          '-p', f'results_dir:={tmp_path}', '-p', 'analyze:=false'],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 3
    output = run.stdout + run.stderr
    assert 'experiment cannot start' in output and 'no_such_plant' in output
    assert time.monotonic() - start < 30
