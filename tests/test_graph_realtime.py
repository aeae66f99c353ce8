"""The experiment on a realtime plant (as with a physical valve driver): the wall clock paces the
loop, the controller answers the newest state, every trial's record is complete, and the loop
quality is recorded per trial. A controller starved of CPU must fail its trial, not pass as ok.

The figures (answered fraction, latency) depend on the machine's load, so the test that needs a
good loop asks for loose limits; the targets are met (or not) in bench/bench_realtime.py.
"""

import signal
import subprocess
import threading
import time

import numpy as np
import pandas as pd
import pytest
from graph_tools import LOOSE_LOOP_LIMITS, experiment, read_until, wait_for_log
from launch_graph import ros2_run, stop

import pneu_recording as recording
from pneu_analysis import analyze

pytestmark = pytest.mark.graph
DURATION = 1.5  # [s]: the trial below settles in about 0.45 s


# Plant and controller as two processes, or composed in one (the launch file's default).
FORMS = {
    'two-processes': [('pneu_plant', 'plant', '-p', 'clock_mode:=realtime'),
                      ('pneu_fuzzy_controller', 'controller')],
    'composed': [('pneu_bringup', 'emulated_rig', '-p', 'clock_mode:=realtime')],
}


class Graph(list):
    """The node processes; ``stop()`` ends them (each must exit 0) and returns their log."""

    def __init__(self, log_path, form: str = 'two-processes'):
        self.log_path = log_path
        self.log = log_path.open('wb')
        super().__init__([ros2_run(*command, log=self.log) for command in FORMS[form]])

    def stop(self) -> str:
        if not self.log.closed:
            for node in self:
                assert stop(node) == 0
            self.log.close()
        return self.log_path.read_text()


@pytest.fixture()
def realtime_graph(request, tmp_path):
    graph = Graph(tmp_path / 'nodes.log', getattr(request, 'param', 'two-processes'))
    wait_for_log(tmp_path / 'nodes.log', ['plant up', 'controller up'], timeout=120.0)
    yield graph
    graph.stop()


def design_file(tmp_path):
    path = tmp_path / 'design.csv'
    pd.DataFrame({'trial': [1], 'm': [5.0], 'Ps': [0.4], 'd': [0.025]}).to_csv(path, index=False)
    return path


@pytest.mark.parametrize('realtime_graph', list(FORMS), indirect=True)
def test_a_realtime_trial_is_recorded_completely_with_its_loop_quality(realtime_graph,
                                                                         tmp_path):
    results = tmp_path / 'results'
    run = subprocess.run(
        ['ros2', 'run', 'pneu_experiment', 'experiment', '--ros-args',
         '-p', f'design:={design_file(tmp_path)}', '-p', f'duration:={DURATION}',
         '-p', f'results_dir:={results}', '-p', 'analyze:=false', *LOOSE_LOOP_LIMITS],
        capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    table = pd.read_csv(results / 'trials.csv')
    assert list(table['status']) == ['ok']
    row = table.iloc[0]
    assert 0.5 <= row['answered'] <= 1.0
    assert 0.0 <= row['latency_p50'] <= row['latency_p99']
    assert row['state_rate'] == pytest.approx(1000.0, rel=1e-6)  # the plant's exact grid
    assert row['skipped_ticks'] == 0 and row['gaps'] == 0
    assert row['watchdog_trips'] >= 0
    readable, problems = recording.read_trials(sorted((results / 'mcap').glob('*.mcap')))
    assert problems == []
    _, replays, _ = analyze.replay(readable, ['m', 'Ps', 'd'])
    trajectory = replays[1]['arrays']
    assert len(trajectory['t']) == int(DURATION * 1000)
    assert not np.isnan(trajectory['P1']).any() and not np.isnan(trajectory['P2']).any()
    nodes_log = realtime_graph.stop()  # the plant sums its loop up when it stops
    assert 'ticks behind' not in nodes_log  # neither start-up nor the holds between steps
    assert 'loop latency over the last' in nodes_log


def test_a_starved_controller_fails_its_trial(realtime_graph, tmp_path):
    """SIGSTOP the controller for 0.2 s twice in the trial: the plant's watchdog trips and a
    fifth of the states go unanswered; the trial must be marked failed: loop ..."""
    controller = realtime_graph[1]
    results = tmp_path / 'results'
    run = experiment('-p', f'design:={design_file(tmp_path)}', '-p', 'duration:=2.0',
                     '-p', f'results_dir:={results}', '-p', 'analyze:=false',
                     '-p', 'stall_timeout:=5.0')
    output = read_until(run, 'recording', timeout=60.0)

    def starve():
        for _ in range(2):
            time.sleep(0.3)
            controller.send_signal(signal.SIGSTOP)
            time.sleep(0.2)
            controller.send_signal(signal.SIGCONT)

    thread = threading.Thread(target=starve)
    thread.start()
    output += run.communicate(timeout=120)[0]
    thread.join()
    assert run.returncode == 4, output  # done, with a failed trial
    row = pd.read_csv(results / 'trials.csv').iloc[0]
    assert row['status'].startswith('failed: loop '), row['status']
    assert 'watchdog trip' in row['status'] and row['watchdog_trips'] >= 1
    assert row['answered'] < 0.95
