"""The experiment node's handling of an incomplete record, in-process: run again, then fail."""

import pytest
import rclpy

from pneu_experiment.experiment_node import (
    RECORDING_RETRIES,
    ExperimentNode,
    RecordingGapError,
)

pytestmark = pytest.mark.graph


@pytest.fixture()
def node(tmp_path):
    rclpy.init(args=['--ros-args', '-p', f'results_dir:={tmp_path}'])
    node = ExperimentNode()
    yield node
    node.destroy_node()
    rclpy.shutdown()


def flaky(failures):
    calls = []

    def run_trial(index, trial, trial_params, path=None):
        calls.append(trial)
        if len(calls) <= failures:
            raise RecordingGapError('record incomplete: chamber1/pressure misses 3 of 8000 ticks')
        return {'trial': trial, 'status': 'ok'}

    return run_trial, calls


@pytest.mark.parametrize('failures', [0, 1, RECORDING_RETRIES])
def test_an_incomplete_record_is_run_again(node, failures, capfd):
    node.run_trial, calls = flaky(failures)
    assert node.run_complete_trial(0, 1, None) == {'trial': 1, 'status': 'ok'}
    assert len(calls) == failures + 1
    assert capfd.readouterr().err.count('running it again') == failures


def test_a_record_that_stays_incomplete_fails_the_trial(node, capfd):
    node.run_trial, calls = flaky(RECORDING_RETRIES + 1)
    row = node.run_complete_trial(0, 1, None)
    assert len(calls) == RECORDING_RETRIES + 1
    assert row['trial'] == 1 and row['m'] == 3.0
    assert row['status'] == 'failed: record incomplete: chamber1/pressure misses 3 of 8000 ticks'
    assert 'giving up' in capfd.readouterr().err


def test_a_failed_trial_is_logged_without_metrics():
    from pneu_experiment.experiment_node import _outcome

    assert _outcome({'trial': 1, 'status': 'failed: plant rejected the factors'}) == \
        'failed: plant rejected the factors'
    assert _outcome({'Ts': 0.5, 'OS': 1.0, 'Fmax': 20.0, 'status': 'ok'}) == \
        'Ts = 0.500 s, OS = 1.00 %, Fmax = 20.0 N (ok)'


@pytest.fixture(scope='module')
def analysed(tmp_path_factory):
    """A results folder whose analysis (of the paper's Table 4) has a desirability optimum."""
    from pneu_analysis import analyze

    folder = tmp_path_factory.mktemp('analysed')
    assert analyze.main(['--table', str(analyze.config_path('paper_table4.csv')),
                         '--out', str(folder), '--paper', 'none']) == 0
    return folder


@pytest.fixture()
def physical(analysed):
    rclpy.init(args=['--ros-args', '-p', f'results_dir:={analysed}', '-p', 'rig:=physical'])
    node = ExperimentNode()
    yield node
    node.destroy_node()
    rclpy.shutdown()


@pytest.mark.parametrize('status, expected', [
    pytest.param('ok', 0, id='ok'),
    pytest.param('failed: loop answered 93.1 % < 99 %', 4, id='failed'),
])
def test_the_confirmation_runs_the_optimum_and_compares_it(physical, analysed, status,
                                                            expected):
    import json

    runs, analyses = [], []

    def run_complete_trial(index, trial, trial_params, path=None):
        runs.append((physical.design.factor_values(index), trial, path))
        return {'trial': trial, 'Ts': 1.0, 'OS': 2.0, 'ITAE': 0.01, 'Fmax': 500.0,
                'status': status}

    physical.run_complete_trial = run_complete_trial
    physical.analyse = lambda extra=(): analyses.append(list(extra)) or 0
    assert physical.confirm(None) == expected
    optimum = json.loads((analysed / 'analysis.json').read_text())['optimum']['actual']
    (factors, trial, path), = runs
    assert trial == 28 and path == analysed / 'confirmation.mcap'  # beside mcap/, not in it
    assert factors['m'] == pytest.approx(optimum['m'])
    # A physical rig's operator fits one of the design's cylinders, not an optimum's bore.
    assert factors['d'] in (0.006, 0.025, 0.05)
    assert factors['d'] == min((0.006, 0.025, 0.05), key=lambda d: abs(d - optimum['d']))
    record = json.loads((analysed / 'confirmation.json').read_text())
    assert record['factors'] == factors and record['status'] == status
    assert record['measured'] == {'Ts': 1.0, 'OS': 2.0, 'ITAE': 0.01, 'Fmax': 500.0}
    assert analyses == [['--confirmation', str(analysed / 'confirmation.json')]]


def test_the_operator_is_told_the_settings_once_per_change(physical, capfd):
    physical.settings = {**physical.settings, 'operator_prompt': False}
    factors = physical.design.factor_values(0)
    physical.operator_settings(factors)
    physical.operator_settings(factors)
    physical.operator_settings(physical.design.factor_values(1))
    log = capfd.readouterr().err
    assert log.count('operator: set the load to 3 kg, set the supply to 0.2 MPa, fit the 6 mm '
                     'cylinder') == 1
    assert log.count('fit the 25 mm cylinder') == 1
