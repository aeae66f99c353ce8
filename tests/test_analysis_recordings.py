"""analyze --mcap: bad recordings are named with what is wrong and left out, the readable trials
of a folder are still analysed; the setpoint and the factors come from each file's trial record,
and the step-response figure shows the recorded setpoint."""

import html
import json
import shutil

import numpy as np
import pandas as pd
import pytest
from rclpy.serialization import serialize_message

import pneu_recording as recording
from pneu_analysis import analyze, report
from pneu_contract import messages

TICK_NS = 1_000_000
START_NS = 7 * TICK_NS
TAU = 0.05  # [s] of the recorded first-order step: Ts = TAU ln 50 = 0.196 s
TOPICS = {'/' + messages.STATE_TOPIC: 'sensor_msgs/msg/JointState',
          '/' + messages.PRESSURE_TOPICS[0]: 'sensor_msgs/msg/FluidPressure',
          '/' + messages.PRESSURE_TOPICS[1]: 'sensor_msgs/msg/FluidPressure',
          '/' + messages.COMMAND_TOPIC: 'sensor_msgs/msg/JointState'}
CHANNELS = {topic: recording.Channel(type_name, [recording.STREAM_OFFERED_QOS])
            for topic, type_name in TOPICS.items()}
STATE, P1, P2, COMMAND = TOPICS
SETPOINT = 0.05  # [m]: not the default 0.1 m, so a figure that ignores the record shows it
GOOD = {1: (3.0, 0.2, 0.006), 2: (5.0, 0.4, 0.025), 3: (10.0, 0.6, 0.05)}
LATIN_SQUARE = [9 * a + 3 * b + (a + b) % 3 + 1 for a in range(3) for b in range(3)]


def write_trial(path, trial, factors, ticks=600, recorded_ticks=None, metadata=None,
                finish=True):
    """A trial of ``ticks`` ms stepping to SETPOINT (first order), ``recorded_ticks`` of it
    recorded; ``metadata`` replaces the trial record (None: a complete one)."""
    m, ps, d = factors
    record = {'trial': trial, 'm': m, 'Ps': ps, 'd': d, 'setpoint': SETPOINT,
              'start_stamp_ns': START_NS, 'duration': ticks * 1e-3}
    recorder = recording.McapRecorder(path, CHANNELS)
    recorder.add_metadata('trial', record if metadata is None else metadata)
    for k in range(recorded_ticks or ticks):
        stamp = START_NS + k * TICK_NS
        x = SETPOINT * (1.0 - np.exp(-k * 1e-3 / TAU))
        joint, chamber_1, chamber_2 = messages.state_messages(stamp, x, 0.0, 3e5, 1e5, 100.0)
        for topic, message in ((STATE, joint), (P1, chamber_1), (P2, chamber_2),
                               (COMMAND, messages.command_message(stamp, 3.0))):
            recorder.write(topic, stamp, serialize_message(message), stamp)
    if finish:
        recorder.close()


@pytest.fixture(scope='module')
def folder(tmp_path_factory):
    """Three good trials and one file for each way a recording can be bad."""
    folder = tmp_path_factory.mktemp('mcap')
    for trial, factors in GOOD.items():
        write_trial(folder / f'trial_{trial:02d}.mcap', trial, factors)
    whole = (folder / 'trial_01.mcap').read_bytes()
    (folder / 'trial_04.mcap').write_bytes(whole[:len(whole) // 2])
    (folder / 'trial_05.mcap').write_text('trial,m,Ps,d\n5,3,0.2,0.006\n')
    (folder / 'trial_06.mcap').write_bytes(b'\0' * 10)
    (folder / 'trial_07.mcap').write_bytes(bytes(np.random.default_rng(7).integers(
        0, 256, 4096, dtype=np.uint8)))
    write_trial(folder / 'trial_08.mcap', 8, GOOD[1], recorded_ticks=300)
    write_trial(folder / 'trial_09.mcap', 9, GOOD[2],
                metadata={'trial': 9, 'm': 5.0, 'Ps': 0.4, 'd': 0.025,
                          'start_stamp_ns': START_NS, 'duration': 0.6})
    write_trial(folder / 'trial_10.mcap', 10, GOOD[3], finish=False)
    write_trial(folder / 'trial_28.mcap', 28, (6.2, 0.51, 0.05))  # a confirmation run
    return folder


BAD = {  # file -> what its reason must say
    'trial_04.mcap': 'truncated',
    'trial_05.mcap': 'not an MCAP file',
    'trial_06.mcap': 'not an MCAP file',
    'trial_07.mcap': 'not an MCAP file',
    'trial_08.mcap': 'partial',
    'trial_09.mcap': "its trial metadata lacks ['setpoint']",
    'trial_10.mcap.partial': '.partial',
    'trial_28.mcap': "not a run of the design: 6.2 is not one of the design's levels of m",
}


def test_a_folder_with_bad_recordings_is_analysed_without_them(folder, tmp_path, capsys):
    out = tmp_path / 'out'
    with pytest.warns(UserWarning) as caught:
        assert analyze.main(['--mcap', str(folder), '--out', str(out), '--paper', 'none']) == 0
    messages_ = [str(w.message) for w in caught]
    for name, reason in BAD.items():
        assert any(m.startswith(f'{folder / name}: not replayed: ') and reason in m
                   for m in messages_), (name, messages_)
    result = json.loads((out / 'analysis.json').read_text())
    assert result['n_trials'] == 3
    assert [t['trial'] for t in result['trials']] == [1, 2, 3]
    problems = {p['file']: p['reason'] for p in result['recording_problems']}
    assert set(problems) == {str(folder / name) for name in BAD}
    for name, reason in BAD.items():
        assert reason in problems[str(folder / name)]
    excluded = {e['file']: e for e in result['excluded_trials']}
    assert set(excluded) == set(problems)
    assert all(e['trial'] is None and e['status'] == 'not replayed' for e in excluded.values())
    replayed = (out / 'trials_replayed.csv').read_text().splitlines()
    assert len(replayed) == 4
    first = result['trials'][0]
    assert first['Ts'] == pytest.approx(TAU * np.log(50), abs=1.5e-3)  # one tick, and the band
    assert (first['m'], first['Ps'], first['d'], first['Fmax']) == (3.0, 0.2, 0.006, 100.0)
    # the setpoint of the record, not 0.1 m: Ts and the figure both use it
    assert result['step_responses'] == {'setpoints': [SETPOINT],
                                        'title': 'Step responses 0 -> 50 mm'}
    assert html.escape('Step responses 0 -> 50 mm') in (out / 'report.html').read_text()
    output = capsys.readouterr().out
    assert f'excluded: trial ? ({folder / "trial_04.mcap"}): ' in output


def test_replayed_trials_that_did_not_settle_or_failed_are_excluded_with_their_file(
        folder, tmp_path):
    trials = tmp_path / 'mcap'
    trials.mkdir()
    for name in ('trial_01.mcap', 'trial_02.mcap', 'trial_03.mcap'):
        shutil.copy(folder / name, trials / name)
    write_trial(trials / 'trial_11.mcap', 11, GOOD[2], ticks=100)  # 0.1 s: ends outside the band
    loop = 'failed: loop answered 71 % of the states'  # its metrics alone would say ok
    write_trial(trials / 'trial_12.mcap', 12, GOOD[3], metadata={
        'trial': 12, 'm': 10.0, 'Ps': 0.6, 'd': 0.05, 'setpoint': SETPOINT,
        'start_stamp_ns': START_NS, 'duration': 0.6, 'status': loop})
    with pytest.warns(UserWarning, match=r'excluded trials \(status not ok\): 11 \(not_settled\)'):
        assert analyze.main(['--mcap', str(trials), '--out', str(tmp_path / 'out'),
                             '--paper', 'none']) == 0
    result = json.loads((tmp_path / 'out' / 'analysis.json').read_text())
    assert result['n_trials'] == 3
    assert result['excluded_trials'] == [
        {'trial': 11, 'file': str(trials / 'trial_11.mcap'), 'status': 'not_settled',
         'reason': "status 'not_settled'"},
        {'trial': 12, 'file': str(trials / 'trial_12.mcap'), 'status': loop,
         'reason': f'status {loop!r}'}]


def test_with_a_table_bad_recordings_only_lose_their_step_response(folder, tmp_path):
    table = tmp_path / 'trials.csv'
    paper = pd.read_csv(analyze.config_path('paper_table4.csv'))
    paper[paper['trial'].isin(LATIN_SQUARE)].to_csv(table, index=False)  # no surface: quick
    out = tmp_path / 'out'
    with pytest.warns(UserWarning, match='not replayed'):
        assert analyze.main(['--table', str(table), '--mcap', str(folder), '--out', str(out),
                             '--paper', 'none']) == 0
    result = json.loads((out / 'analysis.json').read_text())
    assert result['n_trials'] == 9 and result['excluded_trials'] == []
    assert len(result['recording_problems']) == len(BAD)
    assert not (out / 'trials_replayed.csv').exists()
    assert result['step_responses']['setpoints'] == [SETPOINT]


def test_nothing_replayable_is_an_error_naming_every_file(folder, tmp_path, capsys):
    only_bad = tmp_path / 'bad'
    only_bad.mkdir()
    for name in BAD:
        shutil.copy(folder / name, only_bad / name)
    out = tmp_path / 'out'
    out.mkdir()
    with pytest.warns(UserWarning):
        assert analyze.main(['--mcap', str(only_bad), '--out', str(out)]) == 2
    error = capsys.readouterr().err
    assert error.startswith('analyze: no trial could be replayed: ')
    for name, reason in BAD.items():
        assert f'{only_bad / name}: ' in error and reason in error
    assert list(out.iterdir()) == []  # no trials_replayed.csv either


def test_a_trial_recorded_twice_is_an_error_naming_both_files(folder, tmp_path, capsys):
    copies = tmp_path / 'copies'
    copies.mkdir()
    shutil.copy(folder / 'trial_02.mcap', copies / 'trial_02.mcap')
    shutil.copy(folder / 'trial_02.mcap', copies / 'trial_02_again.mcap')
    assert analyze.main(['--mcap', str(copies), '--out', str(tmp_path / 'out')]) == 2
    assert (f'trial 2 is recorded twice: {copies / "trial_02.mcap"} and '
            f'{copies / "trial_02_again.mcap"}') in capsys.readouterr().err


@pytest.mark.parametrize('setpoints, title', [
    pytest.param({1: 0.1, 2: 0.1}, 'Step responses 0 -> 100 mm', id='one-setpoint'),
    pytest.param({1: 0.05, 2: 0.15}, 'Step responses 0 -> 50, 150 mm', id='two-setpoints'),
    pytest.param({}, 'Step responses (setpoint not recorded)', id='none-recorded'),
])
def test_step_title_comes_from_the_data(setpoints, title):
    trajectories = {1: {'t': np.arange(3.0), 'x': np.zeros(3)},
                    2: {'t': np.arange(3.0), 'x': np.zeros(3)}}
    assert report.step_title(trajectories, setpoints) == title


def test_batch_trajectories_carry_their_setpoint(tmp_path):
    columns = np.array(['t', 'x', 'v', 'P1', 'P2', 'u'])
    trajectory = np.zeros((5, 6))
    np.savez(tmp_path / 'with.npz', columns=columns, setpoint=np.float64(0.08),
             trial_1=trajectory, trial_2=trajectory)
    np.savez(tmp_path / 'without.npz', columns=columns, trial_1=trajectory)
    trajectories, setpoints = analyze.read_trajectories(tmp_path / 'with.npz')
    assert sorted(trajectories) == [1, 2] and setpoints == {1: 0.08, 2: 0.08}
    assert analyze.read_trajectories(tmp_path / 'without.npz')[1] == {}
    (tmp_path / 'bad.npz').write_text('not numpy')
    with pytest.raises(ValueError, match='bad.npz: not a batch trajectories file'):
        analyze.read_trajectories(tmp_path / 'bad.npz')
