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


def physical_trial(path, true_base, trial, m, ps, d, rng, jitter=0.3e-3, lost=0.01,
                   delay_ticks=0, noise=(POSITION_NOISE, PRESSURE_NOISE), duration=DURATION,
                   **record):
    """A physical rig's trial: its driver's clock (not 0 at the start), stamps jittered by up
    to +-``jitter`` [s] (no 1 ms grid: uniform, or Gaussian of that standard deviation when
    ``jitter`` is a ('gauss', s) pair), the fraction ``lost`` of the samples lost (state,
    pressures and the command that would have answered them: the valve holds the previous one),
    each command taking effect ``delay_ticks`` ms after the state it answers, a 0-10 V valve,
    no velocity or force published, no clock_mode. ``noise`` is (position [m], pressure [Pa]);
    ``duration`` [s].

    The truth is simulated on the model's 1 ms grid: a whole-tick delay and jitter below half a
    tick keep it exact for the replay's midpoint rule (a fractional delay would test that rule's
    half-tick error, not the fit). The true motion between the ticks is the linear
    interpolation of its states (its error, a dt^2 / 8 = 1.3 um at 10 m/s^2, is far below the
    noise)."""
    params = trial_params(true_base, m, ps, d)
    closed = closed_loop.simulate(params, FuzzyPD.default(), SETPOINT, duration)
    n = len(closed)
    dropped = np.sort(rng.choice(np.arange(1, n), size=int(n * lost), replace=False))
    answers = closed[:, 5].copy()  # the command answering each state
    for k in dropped:  # unanswered: the valve holds the previous command
        answers[k] = answers[k - 1]
    # Tick k applies the command answering state k - delay_ticks (centred before the first).
    voltages = np.concatenate([np.full(delay_ticks, PAPER_VALVE.centre),
                               answers[:n - delay_ticks]])
    plant = Plant(params)
    truth = np.vstack([plant.initial_state(), plant.simulate(plant.initial_state(), voltages)])
    if isinstance(jitter, tuple):
        offsets = np.clip(rng.normal(0.0, jitter[1], n), -0.45e-3, 0.45e-3)
    else:
        offsets = rng.uniform(-jitter, jitter, n)
    offsets[0] = 0.0
    times = np.arange(n) * 1e-3 + offsets  # [s] from the first sample
    kept = np.setdiff1d(np.arange(n), dropped)
    times, applied = times[kept], answers[kept]
    grid = np.arange(truth.shape[0]) * 1e-3
    x = measured(np.interp(times, grid, truth[:, 0]), noise[0], POSITION_QUANTUM, rng)
    p1 = measured(np.interp(times, grid, truth[:, 2]), noise[1], PRESSURE_QUANTUM, rng)
    p2 = measured(np.interp(times, grid, truth[:, 3]), noise[1], PRESSURE_QUANTUM, rng)
    p1[rng.choice(np.arange(1, len(kept)), size=5, replace=False)] = math.nan  # pressure only
    valve = ValveRange(0.0, 5.0, 10.0)
    commands = np.array([PAPER_VALVE.convert(u, valve) for u in applied])
    start_ns = 1_765_974_321_012_345_678  # the driver's system clock
    stamps = start_ns + np.round(times * 1e9).astype(np.int64)
    metadata = {'trial': trial, 'm': m, 'Ps': ps, 'd': d, 'setpoint': SETPOINT,
                'start_stamp_ns': start_ns, 'duration': duration, 'rig': 'physical',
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



# -- several seeds, physical rig recordings, the rig 25-50 % off the defaults (issue 18) --------
# Short trials (1 s: each step has settled) keep them cheap enough for every make test; each
# case runs the CLI end to end, global stage included. Each estimate within 3 standard errors
# of the truth (an unbiased fit, as above) and within 3 %: a relative error above 3 % means the
# fit stopped in the wrong minimum, the failure of issue 18.
SEED_DURATION = 1.0  # [s]
SEED_DELAY_TICKS = 1  # [ms] the physical driver's command delay
SEED_TOLERANCE = 0.03  # relative
SEED_CASES = [
    pytest.param({'viscous_friction': 350.0, 'sonic_conductance': 1.0e-8}, 1,
                 id='2-free-seed-1'),
    pytest.param({'viscous_friction': 180.0, 'sonic_conductance': 1.9e-8}, 2,
                 id='2-free-seed-2'),
    pytest.param({'viscous_friction': 180.0, 'sonic_conductance': 1.9e-8,
                  'coulomb_friction': 5.4}, 3, id='3-free-seed-3'),
    pytest.param({'viscous_friction': 350.0, 'sonic_conductance': 1.05e-8,
                  'coulomb_friction': 2.8}, 4, id='3-free-seed-4'),
    pytest.param({'viscous_friction': 350.0, 'sonic_conductance': 1.05e-8,
                  'coulomb_friction': 2.8, 'critical_pressure_ratio': 0.38}, 5,
                 id='4-free-seed-5', marks=pytest.mark.slow),  # the heaviest: 96 points
]


def physical_recordings_of(folder, truth, seed, corners=CORNERS):
    """Short trials of a physical rig at ``truth``: 0.1 ms Gaussian jitter, 1 % lost, the
    driver's command delay, the driver's clock."""
    rng = np.random.default_rng(seed)
    base = dataclasses.replace(PlantParams.default(), **truth)
    for trial, m, ps, d in corners:
        physical_trial(folder / f'trial_{trial:02d}.mcap', base, trial, m, ps, d, rng,
                       jitter=('gauss', 0.1e-3), lost=0.01, delay_ticks=SEED_DELAY_TICKS,
                       duration=SEED_DURATION)
    return folder


def calibrated_to(folder, out, names, capsys):
    """``calibrate`` end to end: (calibration.json, stdout)."""
    status = calibrate.main(['--mcap', str(folder), '--free', ','.join(names), '--out', str(out),
                             '--command-delay', str(SEED_DELAY_TICKS * 1e-3)])
    captured = capsys.readouterr()
    assert status == 0, captured.err
    return json.loads((out / 'calibration.json').read_text()), captured.out


def assert_close_to(result, truth):
    for name, value in truth.items():
        entry = result['parameters'][name]
        error = entry['value'] - value
        assert abs(error) < 3.0 * entry['standard_error'], (name, entry, value)
        assert abs(error) < SEED_TOLERANCE * value, (name, entry, value)
        assert not entry['at_bound'], (name, entry)


@pytest.mark.parametrize('truth, seed', SEED_CASES)
def test_a_rig_far_off_the_defaults_is_found_from_the_default_start(truth, seed, tmp_path,
                                                                    capsys):
    default = PlantParams.default()
    for name, value in truth.items():  # the case is what it claims: 25-50 % off
        assert 0.25 <= abs(value / getattr(default, name) - 1.0) <= 0.5, name
    folder = physical_recordings_of(tmp_path / 'mcap', truth, seed)
    result, output = calibrated_to(folder, tmp_path / 'out', list(truth), capsys)
    assert_close_to(result, truth)
    assert result['identifiable'] and result['identifiability']['identified']
    assert 'not identified' not in output
    for signal, noise in (('x', POSITION_NOISE), ('P1', PRESSURE_NOISE), ('P2', PRESSURE_NOISE)):
        assert result['residual_rms'][signal] == pytest.approx(noise, rel=0.05), signal


def test_a_parameter_the_trials_cannot_inform_is_reported_unidentified(tmp_path, capsys):
    # Every trial at the friction reference bore (25 mm): the friction's bore exponent scales
    # nothing, so no data can tell it. It must come out as not determined (infinite error, the
    # sentence, the starts disagreeing on it), not as a confident value; the two parameters
    # the trials do inform keep their errors and are recovered.
    truth = {'viscous_friction': 350.0, 'sonic_conductance': 1.0e-8}
    corners = [(1, 5.0, 0.4, 0.025), (2, 10.0, 0.6, 0.025), (3, 3.0, 0.2, 0.025)]
    folder = physical_recordings_of(tmp_path / 'mcap', truth, 6, corners)
    names = [*truth, 'friction_bore_exponent']
    result, output = calibrated_to(folder, tmp_path / 'out', names, capsys)
    assert_close_to(result, truth)
    assert not result['identifiable']
    assert result['parameters']['friction_bore_exponent']['standard_error'] is None  # inf
    assert 'friction_bore_exponent = ' in output and '+- inf 1' in output
    sentence = 'friction_bore_exponent is not determined by these trials'
    assert f'not identified: {sentence}' in output
    assert [s.split(' (')[0] for s in result['identifiability']['undetermined']] == [sentence]
    assert 'disagreed' in result['global_stage']['agreement']
    assert sentence in (tmp_path / 'out' / 'calibration.html').read_text()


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

