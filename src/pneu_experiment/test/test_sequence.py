"""The experiment's sequencing, in-process: an incomplete record runs again then fails, the
experiment's own pause is no peer's fault, the confirmation trial, the operator's prompts."""

import csv
import errno
import json
from types import SimpleNamespace

import pytest
import rclpy

from pneu_experiment.node import ExperimentNode
from pneu_experiment.peers import OwnStallError
from pneu_experiment.sequence import RECORDING_RETRIES, RecordingGapError, Sequencer, outcome
from pneu_runtime.status import ExitStatus

pytestmark = pytest.mark.graph


@pytest.fixture()
def node(tmp_path):
    rclpy.init(args=['--ros-args', '-p', f'results_dir:={tmp_path}'])
    node = ExperimentNode()
    yield node
    node.destroy_node()
    rclpy.shutdown()


def sequencer(node):
    return Sequencer(node, writer=None)


def flaky(failures, error=RecordingGapError):
    calls = []

    def run_trial(trial):
        calls.append(trial.number)
        if len(calls) <= failures:
            raise error('record incomplete: chamber1/pressure misses 3 of 8000 ticks')
        return {'trial': trial.number, 'status': 'ok'}

    return run_trial, calls


@pytest.mark.parametrize('error', [RecordingGapError, OwnStallError], ids=['gap', 'own-stall'])
@pytest.mark.parametrize('failures', [0, 1, RECORDING_RETRIES])
def test_an_incomplete_record_or_an_own_stall_is_run_again(node, failures, error, capfd):
    runner = sequencer(node)
    runner.run_trial, calls = flaky(failures, error)
    trial = runner.trial(node.design, 0, None, 'trial 1')
    assert runner.run_complete_trial(trial) == {'trial': 1, 'status': 'ok'}
    assert len(calls) == failures + 1
    assert capfd.readouterr().err.count('running it again') == failures


def test_a_record_that_stays_incomplete_fails_the_trial(node, capfd):
    runner = sequencer(node)
    runner.run_trial, calls = flaky(RECORDING_RETRIES + 1)
    row = runner.run_complete_trial(runner.trial(node.design, 0, None, 'trial 1'))
    assert len(calls) == RECORDING_RETRIES + 1
    assert row['trial'] == 1 and row['m'] == 3.0
    assert row['status'] == 'failed: record incomplete: chamber1/pressure misses 3 of 8000 ticks'
    assert 'giving up' in capfd.readouterr().err


def test_a_silence_while_the_experiment_itself_paused_is_its_own_stall(node):
    """A peer's silence is only the peer's fault when the experiment was listening."""
    import time

    from pneu_experiment.peers import PeerLostError

    limit = node.settings['stall_timeout']
    node.recorder.last_state_wall = node.recorder.last_new_state_wall = time.monotonic()
    node.peers.spin_once(0.0)
    time.sleep(limit * 1.2)  # the experiment does not listen
    with pytest.raises(OwnStallError, match='the experiment itself did not listen'):
        node.check_peers_alive(None)
    for _ in range(int(limit * 1.2 / 0.05) + 2):  # it listens, and nothing comes
        node.peers.spin_once(0.05)
    with pytest.raises(PeerLostError, match='stopped publishing'):
        node.check_peers_alive(None)


def test_a_failed_trial_is_logged_without_metrics():
    assert outcome({'trial': 1, 'status': 'failed: plant rejected the factors'}) == \
        'failed: plant rejected the factors'
    assert outcome({'Ts': 0.5, 'OS': 1.0, 'Fmax': 20.0, 'status': 'ok'}) == \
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
    runs, analyses = [], []
    runner = sequencer(physical)

    def run_complete_trial(trial):
        runs.append((trial.factors, trial.number, trial.path))
        return {'trial': trial.number, 'Ts': 1.0, 'OS': 2.0, 'ITAE': 0.01, 'Fmax': 500.0,
                'status': status}

    runner.run_complete_trial = run_complete_trial
    runner.analyse = lambda extra=(): analyses.append(list(extra)) or 0
    assert runner.confirm(None) == expected
    optimum = json.loads((analysed / 'analysis.json').read_text())['optimum']['actual']
    (factors, number, path), = runs
    assert number == 28 and path == analysed / 'confirmation.mcap'  # beside mcap/, not in it
    assert factors['m'] == pytest.approx(optimum['m'])
    # A physical rig's operator fits one of the design's cylinders, not an optimum's bore.
    assert factors['d'] in (0.006, 0.025, 0.05)
    assert factors['d'] == min((0.006, 0.025, 0.05), key=lambda d: abs(d - optimum['d']))
    record = json.loads((analysed / 'confirmation.json').read_text())
    assert record['factors'] == factors and record['status'] == status
    assert record['measured'] == {'Ts': 1.0, 'OS': 2.0, 'ITAE': 0.01, 'Fmax': 500.0}
    assert analyses == [['--confirmation', str(analysed / 'confirmation.json')]]


def test_the_operator_is_told_the_settings_once_per_change(physical, capfd):
    rig = physical.rig
    rig.settings = {**rig.settings, 'operator_prompt': False}
    design = physical.design
    for index in (0, 0, 1):
        rig.operator_settings(SimpleNamespace(design=design,
                                              factors=design.factor_values(index)))
    log = capfd.readouterr().err
    assert log.count('operator: set the load to 3 kg, set the supply to 0.2 MPa, fit the 6 mm '
                     'cylinder') == 1
    assert log.count('fit the 25 mm cylinder') == 1


def test_a_second_commander_fails_the_trial_naming_both(node, monkeypatch):
    from pneu_experiment.peers import PeerLostError

    monkeypatch.setattr(node.peers, 'publishers', lambda topic: ['/controller', '/controller_old'])
    with pytest.raises(PeerLostError, match='two nodes publish /valve/command: /controller, '
                                            '/controller_old; only /controller may command'):
        sequencer(node).check_commanders()
    monkeypatch.setattr(node.peers, 'publishers', lambda topic: ['/controller'])
    sequencer(node).check_commanders()  # the controller alone: nothing to say


def _full(*args, **kwargs):
    raise OSError(errno.ENOSPC, 'No space left on device')


def test_a_full_disk_while_writing_a_record_is_one_line_and_exit_6(node, tmp_path, capfd):
    """Trial 2's MCAP does not fit: the run stops with RESULTS_UNWRITABLE and one line, trial
    1's row is kept, and no traceback is shown."""
    from pneu_analysis.trials import TrialsWriter
    from pneu_experiment.sequence import ResultsUnwritableError

    writer = TrialsWriter(tmp_path / 'trials.csv', [f.name for f in node.design.factors])
    runner = Sequencer(node, writer)

    def run_trial(trial):
        if trial.number == 2:
            node.recorder.write_mcap = _full
            runner.write_record(trial, SimpleNamespace(start_ns=0), {'status': 'ok'})
        return trial.row(status='ok')

    runner.run_trial = run_trial
    node.valve = SimpleNamespace(minimum=0.0, centre=2.5, maximum=5.0)
    assert runner.run_trials(node.design, None) == ExitStatus.RESULTS_UNWRITABLE == 6
    writer.close()
    err = capfd.readouterr().err
    assert 'results folder full: writing ' in err and 'trial_02.mcap failed (No space left on ' \
        'device). Completed trials are in ' in err and 'free space and run again' in err
    assert 'Traceback' not in err
    with (tmp_path / 'trials.csv').open(newline='') as table:
        assert [row['trial'] for row in csv.DictReader(table)] == ['1']
    runner.writer = SimpleNamespace(append=_full, path=tmp_path / 'trials.csv')
    with pytest.raises(ResultsUnwritableError, match='results folder full: writing .*trials.csv'):
        runner.append({'trial': 3})  # the table itself on a full disk


@pytest.mark.parametrize('previous, free, refused', [(0, 1e3, False), (1e6, 3e6, False),
                                                     (1e6, 1.5e6, True)],
                         ids=['first trial', 'room for two', 'less than two'])
def test_space_for_twice_the_previous_trial_is_checked_before_each(node, tmp_path, monkeypatch,
                                                                     previous, free, refused):
    import shutil

    from pneu_experiment.sequence import ResultsUnwritableError

    folder = tmp_path / 'mcap'
    folder.mkdir()
    if previous:
        (folder / 'trial_01.mcap').write_bytes(b'\0' * int(previous))
    monkeypatch.setattr(shutil, 'disk_usage', lambda path: SimpleNamespace(free=free))
    if refused:
        with pytest.raises(ResultsUnwritableError, match=r'results folder full: .* has 1\.5 MB '
                                                         r'free, a trial needs about 2\.0 MB'):
            sequencer(node).check_space(folder)
    else:
        sequencer(node).check_space(folder)


@pytest.mark.parametrize('joint, positions, reason', [
    (['other'], [0.1], "joint state has no 'piston' joint"),
    (['piston'], [], "joint state carries no position for 'piston'"),
], ids=['another joint', 'no position'])
def test_a_state_that_cannot_be_read_fails_the_trial_not_the_run(joint, positions, reason):
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    from pneu_contract import plausibility
    from pneu_experiment.sequence import ImplausibleError, check_latest_readings

    data = serialize_message(JointState(name=joint, position=positions))
    with pytest.raises(ImplausibleError, match=reason):
        check_latest_readings((0, data), SimpleNamespace(messages={}),
                              plausibility.Limits(0.2, 0.4e6))


@pytest.mark.parametrize('x, p1, p2', [
    pytest.param(0.1, 101e3, 500e3, id='plausible'),
    pytest.param(150.0, 101e3, 500e3, id='position-in-mm'),
    pytest.param(0.1, 0.0, 400e3, id='gauge-pressure'),
    pytest.param(-0.05, 1.0, 2e6, id='every-rule'),
    pytest.param(float('nan'), float('nan'), 0.0, id='nan-not-judged'),
])
@pytest.mark.parametrize('published', [True, False], ids=['pressures', 'no-pressures'])
def test_the_latest_readings_are_judged_as_a_stream_of_one_sample(x, p1, p2, published):
    """The newest state and the newest of each pressure: the lines of ``stream_problems`` on
    those samples, joined."""
    from pneu_contract import cdr, plausibility
    from pneu_experiment.recorder import PRESSURES
    from pneu_experiment.sequence import ImplausibleError, check_latest_readings

    units = plausibility.Limits(0.2, 0.4e6)
    messages = {topic: [(0, 5, cdr.PRESSURE.pack(4, 9e9)), (0, 5, cdr.PRESSURE.pack(5, p))]
                for topic, p in zip(PRESSURES, (p1, p2), strict=True)} if published else {}
    expected = plausibility.stream_problems(units, [5], [x], pressures=[
        [p] if published else None for p in (p1, p2)])
    state = (5, cdr.STATE.pack(5, x, 0.0, 0.0))
    if not expected:
        check_latest_readings(state, SimpleNamespace(messages=messages), units)
        return
    with pytest.raises(ImplausibleError) as raised:
        check_latest_readings(state, SimpleNamespace(messages=messages), units)
    assert str(raised.value) == '; '.join(expected)


@pytest.mark.parametrize('wall_age, answered, pause, windowed, expected', [
    pytest.param(0.1, 1_200, 0.0, True, None, id='alive'),
    pytest.param(0.6, 1_200, 0.0, True, 'plant stopped publishing at t = 1.234 s (no state for '
                 '0.5 s)', id='driver-silent'),
    pytest.param(0.1, 500, 0.0, True, 'fuzzy_controller stopped answering at t = 1.234 s (no '
                 'valid answer for 0.5 s)', id='controller-silent'),
    pytest.param(0.1, 500, 0.0, False, 'fuzzy_controller stopped answering (no valid answer '
                 'for 0.5 s)', id='no-window'),
    pytest.param(0.6, 1_200, 0.4, True, 'the experiment itself did not listen for 0.400 s at '
                 't = 1.234 s', id='own-stall'),
])
def test_a_lost_peer_is_named_with_the_time_in_the_window(wall_age, answered, pause, windowed,
                                                          expected):
    """The text of a lost peer, with the window's time of the newest state when a window is
    open (built only for a lost peer)."""
    import time

    from pneu_experiment.peers import PeerLostError

    start_ns, ms = 5_000_000_000, 1_000_000
    now = time.monotonic()
    node = SimpleNamespace(
        recorder=SimpleNamespace(latest_state=(start_ns + 1_234 * ms, b''),
                                 last_state_wall=now - wall_age, last_new_state_wall=now - wall_age,
                                 latest_answered_ns=start_ns + answered * ms, acknowledged_ns=None),
        settings={'stall_timeout': 0.5, 'controller_node': 'fuzzy_controller'},
        answers_from_ns=0, rig=SimpleNamespace(clock_mode='realtime', driver_label='plant'),
        peers=SimpleNamespace(longest_pause=lambda since: pause, publishers=lambda topic: []))
    record = SimpleNamespace(start_ns=start_ns) if windowed else None
    if expected is None:
        assert ExperimentNode.check_peers_alive(node, record) is None
        return
    with pytest.raises((PeerLostError, OwnStallError)) as raised:
        ExperimentNode.check_peers_alive(node, record)
    assert str(raised.value).endswith(expected)
