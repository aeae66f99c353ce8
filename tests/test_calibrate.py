"""Calibration of the plant model to recorded trials (``calibrate``): recordings made from known
parameters plus sensor noise, written as the experiment writes them, fitted back.

Tolerances. The recordings are the plant's own closed loop at parameters that differ from the
default set in the two free parameters, plus Gaussian noise (20 um position, 1 kPa pressure, the
calibration's stated noise scales) and the quantisation of 16-bit (position, 0.2 m) and 12-bit
(pressure, 1 MPa) converters. The model then has no error, so the fit must be unbiased: each
estimate within 3 of its standard errors of the true value (the errors come from the Jacobian
and the residual variance: they follow from the noise and the sensitivity; over 10 noise seeds
the errors scattered by 0.9 and 1.3 standard errors, at most 2.8). The data must also identify
each parameter well: a relative standard error below 0.1 % (10 to 60 times what the fit gives,
so the bound fails when the data stop informing a parameter, not with the seed), and the
residual RMS equals the noise (within 5 %: 6000 samples per signal give a 1 % sampling error).
"""

import dataclasses
import json
import math

import numpy as np
import pytest
from rclpy.serialization import serialize_message

import pneu_recording as recording
from pneu_analysis.design import paper_factors
from pneu_contract import messages
from pneu_contract.contract import PAPER_VALVE, ValveRange
from pneu_fuzzy_controller.fuzzy_pd import FuzzyPD
from pneu_offline import batch, closed_loop
from pneu_offline import calibration as calibrate
from pneu_plant import plant_node
from pneu_plant.model import Plant, PlantParams
from pneu_runtime.params import check_startup

FREE = ('viscous_friction', 'sonic_conductance')
# The rig "measured": +60 % viscous friction, -18 % valve conductance against the default set.
TRUE = {'viscous_friction': 400.0, 'sonic_conductance': 1.2e-8}
CORNERS = [  # (trial, m [kg], Ps [MPa], d [m]): centre, the heavy big corner, the light small one
    (1, 5.0, 0.4, 0.025),
    (2, 10.0, 0.6, 0.05),
    (3, 3.0, 0.2, 0.006),
]
DURATION = 2.0  # [s] every trial has settled by then
SETPOINT = 0.1  # [m]
POSITION_NOISE, PRESSURE_NOISE = 20e-6, 1.0e3  # [m], [Pa]
POSITION_QUANTUM, PRESSURE_QUANTUM = 0.2 / 2**16, 1.0e6 / 2**12  # [m], [Pa]
TICK_NS = 1_000_000
MAX_RELATIVE_ERROR = 1e-3  # of each standard error (see the module docstring)
CHANNELS = {  # as the experiment records them: fully qualified topics, the publishers' QoS
    '/' + messages.STATE_TOPIC: recording.Channel('sensor_msgs/msg/JointState',
                                                  [dict(recording.STREAM_OFFERED_QOS)]),
    '/' + messages.PRESSURE_TOPICS[0]: recording.Channel('sensor_msgs/msg/FluidPressure',
                                                         [dict(recording.STREAM_OFFERED_QOS)]),
    '/' + messages.PRESSURE_TOPICS[1]: recording.Channel('sensor_msgs/msg/FluidPressure',
                                                         [dict(recording.STREAM_OFFERED_QOS)]),
    '/' + messages.COMMAND_TOPIC: recording.Channel('sensor_msgs/msg/JointState',
                                                    [dict(recording.STREAM_OFFERED_QOS)]),
    '/' + messages.SETPOINT_TOPIC: recording.Channel('std_msgs/msg/Float64',
                                                     [dict(recording.SETPOINT_OFFERED_QOS)]),
}


def trial_params(base, m, ps, d):
    return dataclasses.replace(base, load_mass=m, supply_pressure=ps * 1e6, bore=d)


def measured(values, noise, quantum, rng):
    """``values`` as a transducer reports them: Gaussian noise, then the converter's quantum."""
    return np.round((values + rng.normal(0.0, noise, values.size)) / quantum) * quantum


def write_trial(path, metadata, stamps_ns, x, velocity, p1, p2, force, commands,
                command_topic=True):
    """One trial file as the experiment writes it: the trial record, the setpoint, then per
    sample the state, both pressures (NaN: not recorded) and the command answering it."""
    state, chamber_1, chamber_2, command, setpoint = CHANNELS
    with recording.McapRecorder(path, CHANNELS if command_topic else {
            k: v for k, v in CHANNELS.items() if k != command}) as recorder:
        recorder.add_metadata('trial', metadata)
        recorder.write(setpoint, int(stamps_ns[0]),
                       serialize_message(messages.setpoint_message(SETPOINT)), int(stamps_ns[0]))
        for k, stamp in enumerate(int(s) for s in stamps_ns):
            joint, first, second = messages.state_messages(stamp, x[k], velocity[k], p1[k], p2[k],
                                                           force[k])
            recorder.write(state, stamp + 20_000, serialize_message(joint), stamp)
            if math.isfinite(p1[k]):
                recorder.write(chamber_1, stamp + 25_000, serialize_message(first), stamp)
            if math.isfinite(p2[k]):
                recorder.write(chamber_2, stamp + 25_000, serialize_message(second), stamp)
            if command_topic and math.isfinite(commands[k]):
                recorder.write(command, stamp + 300_000,
                               serialize_message(messages.command_message(stamp, commands[k])),
                               stamp)


def emulator_trial(path, true_base, trial, m, ps, d, rng, **options):
    """A lockstep emulator trial: the closed loop at the true parameters, measured with noise."""
    params = trial_params(true_base, m, ps, d)
    trajectory = closed_loop.simulate(params, FuzzyPD.default(), SETPOINT, DURATION)
    start_ns = 7 * TICK_NS  # the plant's clock after a reset is not 0
    stamps = start_ns + np.arange(len(trajectory)) * TICK_NS
    x = measured(trajectory[:, 1], POSITION_NOISE, POSITION_QUANTUM, rng)
    p1 = measured(trajectory[:, 3], PRESSURE_NOISE, PRESSURE_QUANTUM, rng)
    p2 = measured(trajectory[:, 4], PRESSURE_NOISE, PRESSURE_QUANTUM, rng)
    metadata = {'trial': trial, 'm': m, 'Ps': ps, 'd': d, 'setpoint': SETPOINT,
                'start_stamp_ns': start_ns, 'duration': DURATION, 'rig': 'emulator',
                'clock_mode': 'lockstep', 'valve_min_voltage': 0.0, 'valve_centre_voltage': 2.5,
                'valve_max_voltage': 5.0, 'status': 'ok', 'complete': True}
    write_trial(path, metadata, stamps, x, trajectory[:, 2], p1, p2,
                params.piston_area * (p1 - p2), trajectory[:, 5], **options)


def physical_trial(path, true_base, trial, m, ps, d, rng, **record):
    """A physical rig's trial: its driver's clock (not 0 at the start), stamps jittered by up
    to +-0.3 ms (no 1 ms grid), 1 % of the samples lost (state, pressures and the command that
    would have answered them: the valve holds the previous one), a 0-10 V valve, no velocity or
    force published, no clock_mode. The true motion between the model's ticks is the linear
    interpolation of its states (its error, a dt^2 / 8 = 1.3 um at 10 m/s^2, is far below the
    noise)."""
    params = trial_params(true_base, m, ps, d)
    closed = closed_loop.simulate(params, FuzzyPD.default(), SETPOINT, DURATION)
    n = len(closed)
    lost = np.sort(rng.choice(np.arange(1, n), size=n // 100, replace=False))
    voltages = closed[:, 5].copy()
    for k in lost:  # unanswered: the valve holds the previous command
        voltages[k] = voltages[k - 1]
    plant = Plant(params)
    truth = np.vstack([plant.initial_state(), plant.simulate(plant.initial_state(), voltages)])
    jitter = rng.uniform(-0.3, 0.3, n) * 1e-3
    jitter[0] = 0.0
    times = np.arange(n) * 1e-3 + jitter  # [s] from the first sample
    kept = np.setdiff1d(np.arange(n), lost)
    times, applied = times[kept], voltages[kept]
    grid = np.arange(truth.shape[0]) * 1e-3
    x = measured(np.interp(times, grid, truth[:, 0]), POSITION_NOISE, POSITION_QUANTUM, rng)
    p1 = measured(np.interp(times, grid, truth[:, 2]), PRESSURE_NOISE, PRESSURE_QUANTUM, rng)
    p2 = measured(np.interp(times, grid, truth[:, 3]), PRESSURE_NOISE, PRESSURE_QUANTUM, rng)
    p1[rng.choice(np.arange(1, len(kept)), size=5, replace=False)] = math.nan  # pressure only
    valve = ValveRange(0.0, 5.0, 10.0)
    commands = np.array([PAPER_VALVE.convert(u, valve) for u in applied])
    start_ns = 12_345_678_901
    stamps = start_ns + np.round(times * 1e9).astype(np.int64)
    metadata = {'trial': trial, 'm': m, 'Ps': ps, 'd': d, 'setpoint': SETPOINT,
                'start_stamp_ns': start_ns, 'duration': DURATION, 'rig': 'physical',
                'clock_mode': '', 'valve_min_voltage': 0.0, 'valve_centre_voltage': 5.0,
                'valve_max_voltage': 10.0, 'status': 'ok', 'complete': True, **record}
    nan = np.full(len(kept), math.nan)
    write_trial(path, metadata, stamps, x, nan, p1, p2, nan, commands)


def true_base():
    return dataclasses.replace(PlantParams.default(), **TRUE)


@pytest.fixture(scope='module')
def emulator_recordings(tmp_path_factory):
    folder = tmp_path_factory.mktemp('emulator') / 'mcap'
    rng = np.random.default_rng(20140417)
    for trial, m, ps, d in CORNERS:
        emulator_trial(folder / f'trial_{trial:02d}.mcap', true_base(), trial, m, ps, d, rng)
    return folder


@pytest.fixture(scope='module')
def physical_recordings(tmp_path_factory):
    folder = tmp_path_factory.mktemp('physical') / 'mcap'
    rng = np.random.default_rng(54)
    for trial, m, ps, d in CORNERS:
        # The experiment marks a trial partial when a stream missed samples; its data still
        # count.
        record = {'complete': False, 'incomplete_reason': 'P1 missed 5 samples'} \
            if trial == 2 else {}
        physical_trial(folder / f'trial_{trial:02d}.mcap', true_base(), trial, m, ps, d, rng,
                       **record)
    return folder


def calibrated(folder, out, *extra):
    status = calibrate.main(['--mcap', str(folder), '--free', ','.join(FREE), '--out', str(out),
                             *extra])
    assert status == 0
    return json.loads((out / 'calibration.json').read_text())


def assert_recovered(result):
    for name in FREE:
        entry = result['parameters'][name]
        error, standard_error = entry['value'] - TRUE[name], entry['standard_error']
        assert abs(error) < 3.0 * standard_error, (name, entry, TRUE[name])
        assert standard_error < MAX_RELATIVE_ERROR * TRUE[name], (name, entry)
        assert not entry['at_bound']
    for signal, noise in (('x', POSITION_NOISE), ('P1', PRESSURE_NOISE), ('P2', PRESSURE_NOISE)):
        assert result['residual_rms'][signal] == pytest.approx(noise, rel=0.05), signal
    # Soft L1 at 3 noise scales: 2 cost / dof of Gaussian residuals is E[2 rho(z)] = 0.92.
    assert 0.85 < result['residual_variance'] < 1.05


@pytest.mark.slow
def test_the_fit_recovers_the_parameters_of_an_emulator_recording(emulator_recordings, tmp_path):
    out = tmp_path / 'calibration'
    result = calibrated(emulator_recordings, out)
    assert_recovered(result)
    assert [t['clock_mode'] for t in result['trials']] == ['lockstep'] * 3
    # The fitted set is a parameters file the plant and batch take: the base set with the fit.
    loaded = PlantParams.from_yaml(out / 'calibrated.yaml')
    expected = {name: entry['value'] for name, entry in result['parameters'].items()}
    assert loaded == dataclasses.replace(PlantParams.default(), **expected)
    check_startup(plant_node.PROGRAM.params, 'plant',
                          ['--ros-args', '--params-file', str(out / 'calibrated.yaml')])
    assert batch.main(['--plant-params', str(out / 'calibrated.yaml'), '--duration', '0.2',
                       '--no-analysis', '--out', str(tmp_path / 'batch')]) == 0
    page = (out / 'calibration.html').read_text()
    for trial, *_ in CORNERS:
        figure = out / f'calibration_trial_{trial:02d}.png'
        assert figure.stat().st_size > 10_000 and f'src="{figure.name}"' in page
    assert 'viscous_friction' in page and '<img' in page


@pytest.mark.slow
def test_the_fit_recovers_the_parameters_of_a_physical_rig_recording(physical_recordings,
                                                                      tmp_path, capsys):
    result = calibrated(physical_recordings, tmp_path / 'calibration')
    assert_recovered(result)
    for trial in result['trials']:
        assert trial['valve_range'] == [0.0, 5.0, 10.0] and trial['clock_mode'] is None
        assert trial['samples'] == DURATION * 1000 - DURATION * 10  # 1 % lost
    assert [t['incomplete'] for t in result['trials']] == [None, 'P1 missed 5 samples', None]
    assert ('calibrate: warning: trial 2 (trial_02.mcap) is partial (P1 missed 5 samples); '
            'fitted on the samples it has') in capsys.readouterr().err


@pytest.mark.slow
def test_a_saturated_pressure_transducer_does_not_dominate_the_fit(emulator_recordings):
    # The big bore's P1 clipped at 500 kPa (a transducer's range): 67 samples up to 150 noise
    # scales off. The soft-L1 loss keeps the estimates within 3 standard errors; least squares
    # (linear loss) moves sonic_conductance by 8.5 of them.
    base = PlantParams.default()
    factors = paper_factors()
    noise = {'x': POSITION_NOISE, 'P1': PRESSURE_NOISE, 'P2': PRESSURE_NOISE}
    trials = [calibrate.load_trial(path, base, factors, noise)
              for path in sorted(emulator_recordings.glob('*.mcap'))]
    big = trials[1]
    assert big.factors['d'] == 0.05 and (big.measured['P1'] > 500e3).sum() > 50
    big.measured['P1'] = np.minimum(big.measured['P1'], 500e3)
    fitted = calibrate.fit(trials, calibrate.free_parameters(list(FREE), base, factors), noise)
    for name in FREE:
        assert abs(fitted.values[name] - TRUE[name]) < 3.0 * fitted.standard_errors[name], name


@pytest.mark.parametrize('stamps_ms, delay, expected', [
    pytest.param([0.0, 1.0, 2.0, 3.0], 0.0, [1.0, 2.0, 3.0, 4.0], id='lockstep'),
    pytest.param([0.4, 1.2, 2.9, 5.3], 0.0, [1.0, 1.0, 1.0, 3.0, 3.0, 4.0, 4.0, 4.0],
                 id='jittered'),
    pytest.param([0.4, 1.2, 2.9, 5.3], 0.0007, [2.5, 1.0, 1.0, 1.0, 3.0, 3.0, 4.0, 4.0],
                 id='latency-0.7ms'),
])
def test_commands_are_held_onto_the_model_ticks(stamps_ms, delay, expected):
    # Tick k gets the command in effect at its midpoint (k + 0.5) ms, a command taking effect
    # ``delay`` after the stamp of the state it answers; before the first the valve is centred.
    # In lockstep the command answering tick k's state drives tick k. The second state of the
    # jittered stamps went unanswered (NaN): the valve holds the first command.
    u = np.array([1.0, 2.0, 3.0, 4.0])
    if len(expected) > 4:
        u[1] = math.nan
    voltages = calibrate.tick_voltages(np.array(stamps_ms) * 1e-3, u, len(expected), delay)
    np.testing.assert_array_equal(voltages, expected)


def test_a_command_gap_longer_than_the_watchdog_centres_the_valve():
    t = np.array([0.0, 0.1])
    u = np.array([4.0, 1.0])
    voltages = calibrate.tick_voltages(t, u, 200, watchdog_timeout=0.05)
    # The valve is centred once the held command is older than the timeout (at 50 ms).
    assert voltages[49] == 4.0 and voltages[50] == 2.5 and voltages[99] == 2.5
    assert voltages[100] == 1.0


def synthetic_trial(n=10):
    """A trial at rest at x = 0 with both chambers at 100 kPa, for the checks of the fit."""
    params = PlantParams.default()
    measured = {'x': np.zeros(n), 'P1': np.full(n, 1e5), 'P2': np.full(n, 1e5)}
    y0 = np.array([0.0, 0.0, 1e5, 1e5, 0.0])
    return calibrate.Trial(path=None, label='trial 5 (trial_05.mcap)', metadata={}, factors={},
                           factor_text='', params=params, t=np.arange(n) * 1e-3,
                           measured=measured, voltages=np.full(n - 1, 2.5), y0=y0, initial=(),
                           valve=PAPER_VALVE)


SUPPLY = PlantParams.default().supply_pressure_absolute
FOLLOW_CASES = [
    pytest.param(None, None, None, id='follows'),
    pytest.param(2, 500.0, 'the simulated P1 drops to 500 Pa, 513.2 Pa below 0.01 x atmospheric',
                 id='vacuum'),
    pytest.param(3, 4.0 * SUPPLY, 'the simulated P2 reaches 2.005e+06 Pa, 4 x the supply',
                 id='overpressure'),
    pytest.param(1, math.nan, "the fitted model's simulation is not finite", id='not-finite'),
    pytest.param(0, 1e-3, 'x residual RMS 0.0009487 m after the fit is 47.4 noise scales '
                          '(2e-05 m), above --max-residual 10', id='residual'),
]


@pytest.mark.parametrize('column, value, needle', FOLLOW_CASES)
def test_a_trial_the_fitted_model_cannot_follow_is_named(column, value, needle):
    trial = synthetic_trial()
    states = np.tile(trial.y0, (10, 1))
    if column is not None:
        states[1:, column] = value
    summary = calibrate.trial_summary(trial, states)
    noise = {'x': POSITION_NOISE, 'P1': PRESSURE_NOISE, 'P2': PRESSURE_NOISE}
    if needle is None:
        calibrate.check_followed(trial, trial.params, summary, noise, 10.0)
        return
    with pytest.raises(calibrate.CalibrationError) as error:
        calibrate.check_followed(trial, trial.params, summary, noise, 10.0)
    assert str(error.value).startswith('trial 5 (trial_05.mcap): ') and needle in str(error.value)


# -- bad input: exit status 2, "calibrate: <message>", nothing written ---------------------------
@pytest.fixture(scope='module')
def bad_recordings(tmp_path_factory):
    folder = tmp_path_factory.mktemp('bad')
    rng = np.random.default_rng(7)
    emulator_trial(folder / 'no_commands' / 'trial_01.mcap', true_base(), 1, 5.0, 0.4, 0.025,
                   rng, command_topic=False)
    (folder / 'empty').mkdir()
    (folder / 'not_mcap').mkdir()
    (folder / 'not_mcap' / 'trial_01.mcap').write_text('trial,m\n1,5\n')
    # A valve with 0.4 V of overlap (dead zone) that the model, fitted in friction and
    # conductance only, does not have: it cannot follow the recording.
    emulator_trial(folder / 'dead_zone' / 'trial_01.mcap',
                   dataclasses.replace(true_base(), valve_dead_zone=0.4), 1, 5.0, 0.4, 0.025,
                   rng)
    # A rig with a longer stroke, its piston sent beyond the model's 0.2 m.
    long_rig = dataclasses.replace(true_base(), stroke=0.4)
    params = trial_params(long_rig, 5.0, 0.4, 0.025)
    trajectory = closed_loop.simulate(params, FuzzyPD.default(), 0.3, 1.0)
    stamps = np.arange(len(trajectory)) * TICK_NS
    write_trial(folder / 'long_stroke' / 'trial_01.mcap',
                {'trial': 1, 'm': 5.0, 'Ps': 0.4, 'd': 0.025, 'start_stamp_ns': 0,
                 'duration': 1.0}, stamps, trajectory[:, 1], trajectory[:, 2], trajectory[:, 3],
                trajectory[:, 4], np.zeros(len(trajectory)), trajectory[:, 5])
    # Pressures recorded gauge, not absolute.
    atmosphere = PlantParams.default().atmospheric_pressure
    params = trial_params(true_base(), 5.0, 0.2, 0.025)
    trajectory = closed_loop.simulate(params, FuzzyPD.default(), SETPOINT, 1.0)
    write_trial(folder / 'gauge' / 'trial_01.mcap',
                {'trial': 1, 'm': 5.0, 'Ps': 0.2, 'd': 0.025, 'start_stamp_ns': 0,
                 'duration': 1.0}, stamps, trajectory[:, 1], trajectory[:, 2],
                trajectory[:, 3] - atmosphere, trajectory[:, 4] - atmosphere,
                np.zeros(len(trajectory)), trajectory[:, 5])
    return folder


BAD_CASES = [
    pytest.param('no_commands', ['--free', 'viscous_friction'],
                 ['no_commands/trial_01.mcap: no valve commands recorded'], id='no-commands'),
    pytest.param('empty', ['--free', 'viscous_friction'], ['empty: no .mcap files'],
                 id='folder-without-mcap'),
    pytest.param('not_mcap', ['--free', 'viscous_friction'],
                 ['not_mcap/trial_01.mcap', 'not an MCAP file'], id='not-an-mcap-file'),
    pytest.param('no_commands', ['--free', 'viscous_fricton'],
                 ["--free viscous_fricton: not a plant parameter; did you mean "
                  "'viscous_friction'?"], id='unknown-name'),
    pytest.param('no_commands', ['--free', 'viscous_friction,bore'],
                 ['--free bore: a factor (d) that each trial sets'], id='a-factor'),
    pytest.param('no_commands', ['--free', 'Ps'], ['--free Ps: Ps is a factor (supply_pressure)'],
                 id='a-factor-name'),
    pytest.param('no_commands', ['--free', 'substeps'],
                 ['--free substeps: a whole number, not a real number'], id='not-a-float'),
    pytest.param('no_commands', ['--free', 'initial_state'],
                 ["--free initial_state: one of ['vented', 'retracted']"], id='a-choice'),
    pytest.param('no_commands', ['--free', 'viscous_friction', '--bounds',
                                 'viscous_friction=-5:100'],
                 ['viscous_friction must stay within its allowed range [0, 100000]'],
                 id='bounds-outside-the-range'),
    pytest.param('no_commands', ['--free', 'coulomb_friction,breakaway_force'],
                 ['fit one of them at a time'], id='coupled-pair'),
    pytest.param('dead_zone', ['--free', 'viscous_friction,sonic_conductance'],
                 ['trial 1 (trial_01.mcap): the model cannot follow it:', 'noise scales',
                  'above --max-residual 10'], id='model-cannot-follow',
                 marks=pytest.mark.slow),  # the whole fit, its global stage included
    pytest.param('long_stroke', ['--free', 'viscous_friction'],
                 ["trial 1 (trial_01.mcap): the recorded position spans", "beyond the model's "
                  "stroke [0, 0.2] m"], id='beyond-the-stroke'),
    pytest.param('gauge', ['--free', 'viscous_friction'],
                 ['trial 1 (trial_01.mcap): recorded P1 goes down to', 'must be absolute'],
                 id='gauge-pressures'),
]


@pytest.mark.parametrize('folder, arguments, needles', BAD_CASES)
def test_bad_input_fails_clearly_and_writes_nothing(bad_recordings, tmp_path, capsys, folder,
                                                    arguments, needles):
    out = tmp_path / 'out'
    out.mkdir()
    (out / 'calibration.json').write_text('previous')
    status = calibrate.main(['--mcap', str(bad_recordings / folder), *arguments, '--out',
                             str(out)])
    error = capsys.readouterr().err
    assert status == 2
    assert error.startswith('calibrate: ') and error.count('\n') == 1, error
    for needle in needles:
        assert needle in error
    assert sorted(p.name for p in out.iterdir()) == ['calibration.json']
    assert (out / 'calibration.json').read_text() == 'previous'
    assert not list(tmp_path.glob('.calibrate-*'))  # no scratch folder left behind


def test_help_prints_usage_with_examples_and_exits_0(capsys):
    with pytest.raises(SystemExit) as stop:
        calibrate.main(['--help'])
    assert stop.value.code == 0
    text = capsys.readouterr().out
    assert text.startswith('usage: calibrate') and '--free NAME[,NAME...]' in text
    assert 'ros2 run pneu_offline calibrate --mcap results/mcap' in text

