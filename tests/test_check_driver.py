"""``check_driver``: its ROS-free judgements (``pneu_contract.driver_checks``) on arrays, the
fail-safe judgement on drives simulated with two independent physics (the emulator's model and
the driver double's), then the checker itself against running drivers: the plant in both clock
modes and the double pass; each deliberately broken double fails, naming the check.
"""

import math
import os
import random
import re
import signal
import subprocess
import time

import numpy as np
import pytest

from pneu_contract import driver_checks as checks
from pneu_contract.driver_checks import Drive

MS = 1_000_000  # [ns]
RATE = 1000.0  # [Hz]


def grid(count=2000, period_ns=MS, jitter_ns=0.0, seed=1):
    rng = np.random.default_rng(seed)
    stamps = np.arange(count, dtype=np.int64) * period_ns + 1_700_000_000 * 10**9
    if jitter_ns:
        stamps += np.clip(rng.normal(0.0, jitter_ns, count), -period_ns / 3,
                          period_ns / 3).astype(np.int64)
    return stamps


# -- the stream ----------------------------------------------------------------------------------

@pytest.mark.parametrize('stamps, passed', [
    pytest.param(grid(), True, id='exact-1kHz'),
    pytest.param(grid(jitter_ns=1e5), True, id='jittered-1kHz'),
    pytest.param(np.delete(grid(), np.arange(1, 2000, 3)), True, id='a-third-lost'),
    pytest.param(grid(period_ns=2 * MS), False, id='500Hz'),
    pytest.param(grid(period_ns=int(0.96 * MS)), True, id='4-percent-fast'),
    pytest.param(grid(period_ns=int(0.94 * MS)), False, id='6-percent-fast'),
    pytest.param(grid(count=5), False, id='too-few'),
])
def test_state_rate(stamps, passed):
    assert checks.state_rate(stamps, RATE).passed is passed


def test_state_rate_counts_the_lost_samples():
    detail = checks.state_rate(np.delete(grid(), np.arange(1, 2000, 4)), RATE).detail
    assert '25.0% of samples lost' in detail


@pytest.mark.parametrize('stamps, passed', [
    pytest.param(grid(), True, id='emulator-exact'),
    # The double: 0.1 ms sample jitter, p99 of a period (a difference of two) about 0.37 ms.
    pytest.param(grid(jitter_ns=1e5), True, id='double-0.1ms'),
    pytest.param(grid(jitter_ns=2.5e5), False, id='0.25ms'),
    pytest.param(np.delete(grid(), np.arange(1, 2000, 3)), True, id='losses-are-not-jitter'),
    pytest.param(grid(period_ns=2 * MS), True, id='500Hz-is-a-rate-problem'),
])
def test_jitter(stamps, passed):
    assert checks.jitter(stamps, RATE).passed is passed


def test_the_double_jitter_p99_is_as_stated():
    p99 = float(checks.jitter(grid(count=20000, jitter_ns=1e5), RATE).detail.split()[3])
    assert p99 == pytest.approx(2.576 * math.sqrt(2) * 0.1, rel=0.05)  # [ms]


@pytest.mark.parametrize('stamps, repeats_allowed, passed', [
    pytest.param([1, 2, 3], False, True, id='increasing'),
    pytest.param([1, 2, 2, 3], False, False, id='repeat-in-realtime'),
    pytest.param([1, 2, 2, 3], True, True, id='repeat-in-lockstep'),
    pytest.param([1, 3, 2], True, False, id='backwards'),
])
def test_monotonic(stamps, repeats_allowed, passed):
    assert checks.monotonic(stamps, repeats_allowed).passed is passed


@pytest.mark.parametrize('pace, passed', [(1.0, True), (0.97, True), (0.9, False), (1.1, False)])
def test_clock_pace(pace, passed):
    stamps = grid(5000)
    received = (stamps - stamps[0]) * 1e-9 / pace + 100.0
    rng = random.Random(1)
    # Most deliveries within a millisecond, but half of those in the second half of the run late
    # by 0.2-0.4 s (a busy receiver): the fastest deliveries still tell the pace (a fit through
    # every delivery would say 0.95 for pace 1).
    received += np.array([rng.expovariate(1e3) + (rng.uniform(0.2, 0.4) if k > stamps.size // 2
                                                  and rng.random() < 0.5 else 0.0)
                          for k in range(stamps.size)])
    check = checks.clock_pace(stamps, received)
    assert check.passed is passed
    assert f'advance {pace:.3f} s' in check.detail


@pytest.mark.parametrize('stamps, clock, mode', [
    pytest.param([5 * MS] * 6, False, 'lockstep', id='re-published'),
    pytest.param(list(grid(300)), False, 'realtime', id='new-stamps'),
    pytest.param(list(grid(300)), True, 'lockstep', id='clock'),
])
def test_clock_mode(stamps, clock, mode):
    assert checks.clock_mode(stamps, clock) == mode


def test_shared_stamps():
    states = grid(100)
    assert checks.shared_stamps(states, states[::2]) == 1.0
    assert checks.shared_stamps(states, np.concatenate([states[:50], states[:50] + 1])) == 0.5


# -- response and centring -------------------------------------------------------------------------

@pytest.mark.parametrize('direction, travel, pressure, passed', [
    pytest.param(1, 0.018, 110e3, True, id='moved'),
    pytest.param(-1, -0.002, math.nan, True, id='moved-back-no-pressures'),
    pytest.param(1, 0.0, 20e3, True, id='pressure-only-at-a-stop'),
    pytest.param(1, 0.0002, 2e3, False, id='noise'),
    pytest.param(1, -0.01, -50e3, False, id='wrong-way'),
])
def test_response(direction, travel, pressure, passed):
    check = checks.response(direction, travel, pressure, 0.04 * direction)
    assert check.passed is passed
    assert ('other way' in check.detail) is (direction * travel < -0.001)


def test_back_to_centre():
    assert checks.back_to_centre(0.2, 0.001).passed is True
    assert checks.back_to_centre(0.2, 0.1).passed is False
    assert checks.back_to_centre(0.0, 0.0).passed is None  # nothing moved: not judged


# -- the fail-safe judgement on simulated drives ---------------------------------------------------

TIMEOUT_MS, MARGIN_MS, WINDOW_MS, DRIVE_MS, SETTLE_MS = 50, 100, 50, 150, 300


def emulator(openings):
    from pneu_plant.model import Plant, PlantParams

    plant = Plant(PlantParams.default())
    return plant.simulate(plant.initial_state(), 2.5 + 2.5 * np.asarray(openings))[:, 0]


def double(openings):
    from pneu_contract.testing.driver_double import Piston

    piston, positions = Piston(), []
    for opening in openings:
        piston.step(opening, 1e-3)
        positions.append(piston.x)
    return np.array(positions)


def drive(physics, opening, centred_after_ms):
    """A drive of ``opening`` from rest (after a settle), stopped at DRIVE_MS, the valve centred
    ``centred_after_ms`` later (None: never); returns its Drive, as check_driver measures it."""
    span = DRIVE_MS + TIMEOUT_MS + MARGIN_MS + WINDOW_MS
    held = DRIVE_MS + (span if centred_after_ms is None else centred_after_ms)
    openings = [0.0] * SETTLE_MS + [opening] * held + [0.0] * (span - held + DRIVE_MS)
    positions = physics(openings)
    stamps = np.arange(len(positions), dtype=np.int64) * MS
    return checks.drive_rates(stamps, positions, 1, (SETTLE_MS + DRIVE_MS) * MS,
                              (TIMEOUT_MS + MARGIN_MS) * MS, WINDOW_MS * MS)


@pytest.mark.parametrize('physics', [emulator, double], ids=['emulator', 'double'])
@pytest.mark.parametrize('run_centred_after, passed', [
    pytest.param(TIMEOUT_MS + 2, True, id='fail-safe-a-loop-late'),
    pytest.param(TIMEOUT_MS + MARGIN_MS // 4, True, id='fail-safe-within-the-margin'),
    pytest.param(None, False, id='no-fail-safe'),
    pytest.param(TIMEOUT_MS + 2 * MARGIN_MS, False, id='centred-too-late'),
])
def test_fail_safe_is_told_from_a_held_valve_on_both_physics(physics, run_centred_after,
                                                             passed):
    held, centred = drive(physics, 0.02, None), drive(physics, 0.02, TIMEOUT_MS)
    # The references: a held valve keeps the piston going (ratio 0.85 emulator, 0.92 double),
    # a centred one slows it (0.19, 0.36).
    assert held.ratio > 0.8 and centred.ratio < 0.4
    check = checks.fail_safe('fail-safe', drive(physics, 0.02, run_centred_after), held,
                             centred, 'piston speed')
    assert check.passed is passed, check.detail


def test_fail_safe_refuses_to_judge_references_alike():
    check = checks.fail_safe('fail-safe', Drive(1.0, 0.5), Drive(1.0, 0.6), Drive(1.0, 0.55),
                             'piston speed')
    assert check.passed is False and check.detail.startswith('inconclusive')
    check = checks.fail_safe('fail-safe', Drive(0.0, 0.0), Drive(0.0, 0.0), Drive(0.0, 0.0),
                             'piston speed')
    assert check.passed is False and check.detail.startswith('inconclusive')


def test_lockstep_fail_safe():
    assert checks.lockstep_fail_safe('f', [5 * MS, 5 * MS], 5 * MS).passed is True
    assert checks.lockstep_fail_safe('f', [5 * MS, 6 * MS], 5 * MS).passed is False


def test_report_names_the_failures():
    rows = [checks.Check('topics', True, 'ok'), checks.Check('clock mode', None, 'realtime'),
            checks.Check('state rate', False, '500 Hz')]
    table = checks.report(rows)
    assert 'topics      PASS' in table and 'state rate  FAIL' in table and 'info' in table
    assert checks.failures(rows) == ['state rate']


# -- plausibility of the emulator's own streams -------------------------------------------------

def test_the_emulators_closed_loop_streams_are_plausible():
    """Every trial of the full factorial, closed loop (the emulator's physics and the fuzzy
    PD), passes the plausibility rules with the trial's own supply; the vented start is a rest
    reading. Not tuned: the margins are checked against what the plant produces."""
    from pneu_analysis.design import load_design
    from pneu_contract import plausibility
    from pneu_fuzzy_controller.fuzzy_pd import FuzzyPD
    from pneu_offline.closed_loop import simulate_many
    from pneu_plant.params import PlantParams

    params = load_design('full_factorial').all_plant_params(PlantParams.default())
    runs = simulate_many(params, FuzzyPD.default(), 0.1, 3.0)
    for plant, run in zip(params, runs, strict=True):
        limits = plausibility.Limits(plant.stroke, plant.supply_pressure,
                                     plant.atmospheric_pressure)
        stamps = np.round(run[:, 0] * 1e9).astype(np.int64)
        problems = plausibility.stream_problems(limits, stamps, run[:, 1], run[:, 2],
                                                (run[:, 3], run[:, 4]))
        problems += plausibility.rest_problems(limits, *plant.initial_pressures())
        assert problems == [], plant
        # The ceiling is not reached by a hair: the plant's highest reading is the supply.
        assert run[:, 3:5].max() <= plant.supply_pressure_absolute * 1.0001


# -- the checker against running drivers -----------------------------------------------------------

def start(command, env):
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=env, start_new_session=True)


def stop(process):
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGINT)
    try:
        return process.communicate(timeout=10.0)[0]
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        return process.communicate()[0]


TEN_VOLTS = ['-p', 'valve_min_voltage:=0.0', '-p', 'valve_centre_voltage:=5.0',
             '-p', 'valve_max_voltage:=10.0']
PLANT = ['ros2', 'run', 'pneu_plant', 'plant', '--ros-args']
DOUBLE_COMMAND = ['ros2', 'run', 'pneu_contract', 'driver_double']


@pytest.mark.graph
@pytest.mark.usefixtures('own_ros_domain')
@pytest.mark.slow
@pytest.mark.parametrize('driver, checker_args, failed', [
    pytest.param(PLANT + ['-p', 'clock_mode:=realtime'], [], set(), id='plant-realtime'),
    pytest.param(PLANT + ['-p', 'clock_mode:=lockstep'], [], set(), id='plant-lockstep'),
    pytest.param(DOUBLE_COMMAND, [], set(), id='double'),
    pytest.param(DOUBLE_COMMAND + ['--valve-range', '0', '5', '10', '--no-pressures'],
                 TEN_VOLTS, set(), id='double-0-10V-no-pressures'),
    pytest.param(DOUBLE_COMMAND + ['--ignore-commands'], [],
                 {'response', 'fail-safe: silence', 'fail-safe: NaN stream'},
                 id='ignores-commands'),
    pytest.param(DOUBLE_COMMAND + ['--no-fail-safe'], [],
                 {'fail-safe: silence', 'fail-safe: NaN stream'}, id='no-fail-safe'),
    pytest.param(DOUBLE_COMMAND + ['--rate', '500'], [], {'state rate'}, id='500Hz'),
])
def test_check_driver_on_a_running_driver(tmp_path, driver, checker_args, failed):
    env = dict(os.environ)
    process = start(driver, env)
    try:
        checker = subprocess.run(['ros2', 'run', 'pneu_contract', 'check_driver',
                                  '--ros-args', *checker_args], capture_output=True, text=True,
                                 env=env, cwd=tmp_path, timeout=120)
    finally:
        driver_log = stop(process)
    report = checker.stdout + checker.stderr
    rows = [re.match(r'(.*?)\s{2,}(PASS|FAIL|info)\s{2,}', line)
            for line in checker.stdout.splitlines()]
    rows = [row.group(1) for row in rows if row and row.group(2) == 'FAIL']
    assert set(rows) == failed, report + driver_log
    # It never drives blind: the plant declares its valve range, the double does not (pulses).
    declared = 'valve range' if driver[:3] == PLANT[:3] else 'valve centre'
    assert re.search(declared + r'\s+PASS', checker.stdout), report
    assert checker.returncode == (1 if failed else 0), report
    if failed:
        assert f'check_driver: FAILED: {", ".join(r for r in rows)}' in checker.stderr
    assert 'Traceback' not in report + driver_log


@pytest.mark.graph
@pytest.mark.usefixtures('own_ros_domain')
@pytest.mark.parametrize('stop_signal', [signal.SIGINT, signal.SIGTERM], ids=['INT', 'TERM'])
def test_the_double_stops_cleanly_and_never_imports_the_plant(stop_signal):
    env = dict(os.environ, PYTHONVERBOSE='1')
    process = start(DOUBLE_COMMAND, env)
    lines, deadline = [], time.monotonic() + 20.0
    while time.monotonic() < deadline and not (lines and 'driver double up' in lines[-1]):
        lines.append(process.stdout.readline())
    assert 'driver double up' in lines[-1], ''.join(lines[-20:])
    time.sleep(0.5)  # running
    process.send_signal(stop_signal)
    output = ''.join(lines) + process.communicate(timeout=10.0)[0]
    assert process.returncode == 0, output[-3000:]
    assert 'Traceback' not in output
    imported = [line for line in output.splitlines() if line.startswith('import ')]
    assert any("'pneu_contract" in line for line in imported)  # (the verbose import log works)
    assert not [line for line in imported if "'pneu_plant" in line]


@pytest.mark.graph
@pytest.mark.usefixtures('own_ros_domain')
@pytest.mark.parametrize('stop_signal', [signal.SIGINT, signal.SIGTERM], ids=['INT', 'TERM'])
def test_the_checker_stops_at_once_on_a_signal(tmp_path, stop_signal):
    """Waiting for a driver that never comes, a stop signal ends it as an interrupted job."""
    env = dict(os.environ)
    process = subprocess.Popen(['ros2', 'run', 'pneu_contract', 'check_driver', '--ros-args',
                                '-p', 'discovery_timeout:=60.0'], stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True, env=env, cwd=tmp_path)
    time.sleep(3.0)
    assert process.poll() is None
    process.send_signal(stop_signal)
    output = process.communicate(timeout=5.0)[0]
    assert process.returncode == 130, output
    assert 'Traceback' not in output
