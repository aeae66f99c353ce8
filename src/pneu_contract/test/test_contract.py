"""The driver contract, ROS-free: the valve's voltage range and the fail-safe gate (every verdict,
the watchdog's timing with its 50 ms default, the held and centred voltages, restarts) and the
status a driver publishes on /diagnostics."""

import math
import struct

import numpy as np
import pytest

from pneu_contract import contract
from pneu_contract.contract import PAPER_VALVE, CommandGate, ValveRange

TEN_VOLT = ValveRange(0.0, 5.0, 10.0)
MS = 1_000_000  # [ns]


# -- ValveRange ----------------------------------------------------------------------------------

@pytest.mark.parametrize('voltage, opening', [
    pytest.param(0.0, -1.0, id='min'), pytest.param(1.25, -0.5, id='half-to-chamber-2'),
    pytest.param(2.5, 0.0, id='centre'), pytest.param(3.75, 0.5, id='half-to-chamber-1'),
    pytest.param(5.0, 1.0, id='max'), pytest.param(7.0, 1.0, id='above-clamped'),
    pytest.param(-1.0, -1.0, id='below-clamped'),
])
def test_paper_valve_opening(voltage, opening):
    assert PAPER_VALVE.opening(voltage) == opening  # exact: binary fractions


@pytest.mark.parametrize('valve', [PAPER_VALVE, TEN_VOLT, ValveRange(-10.0, 0.0, 10.0),
                                   ValveRange(0.0, 4.0, 10.0)],
                         ids=['0-5V', '0-10V', '+-10V', 'asymmetric'])
@pytest.mark.parametrize('opening', [-1.0, -0.3, 0.0, 0.25, 1.0])
def test_voltage_and_opening_are_inverse(valve, opening):
    assert valve.opening(valve.voltage(opening)) == pytest.approx(opening, abs=1e-15)


def test_convert_keeps_the_opening():
    assert PAPER_VALVE.convert(3.75, TEN_VOLT) == 7.5
    assert TEN_VOLT.convert(2.0, PAPER_VALVE) == 1.0
    assert PAPER_VALVE.convert(2.5, TEN_VOLT) == TEN_VOLT.centre


def reference_opening(valve: ValveRange, voltage):
    """ValveRange.opening as it was (each span computed from the fields)."""
    offset = min(max(voltage, valve.minimum), valve.maximum) - valve.centre
    return offset / (valve.maximum - valve.centre if offset >= 0.0
                     else valve.centre - valve.minimum)


def reference_voltage(valve: ValveRange, opening):
    """ValveRange.voltage as it was."""
    opening = min(max(opening, -1.0), 1.0)
    return valve.centre + opening * (valve.maximum - valve.centre if opening >= 0.0
                                     else valve.centre - valve.minimum)


def _edges(valve: ValveRange) -> list:
    """Voltages where a fused or precomputed map could differ: limits, centre, their
    neighbours, signed zeros, subnormals, NaN (with a payload), inf, ints, numpy floats."""
    points = [valve.minimum, valve.centre, valve.maximum]
    near = [math.nextafter(p, d) for p in points for d in (-math.inf, math.inf)]
    nan_payload = struct.unpack('<d', struct.pack('<Q', 0xfff4_0000_dead_beef))[0]
    rng = np.random.default_rng(21)
    return [*points, *near, 0.0, -0.0, 5e-324, -5e-324, 1e-300, -1e-300, math.nan, -math.nan,
            nan_payload, math.inf, -math.inf, 1e308, -1e308, 3, -2, 7, np.float64(1.1),
            *rng.uniform(valve.minimum - 1.0, valve.maximum + 1.0, 2000).tolist()]


VALVES = [pytest.param(v, id=i) for v, i in [
    (PAPER_VALVE, '0-5V'), (TEN_VOLT, '0-10V'), (ValveRange(-10.0, 0.0, 10.0), '+-10V'),
    (ValveRange(0.0, 4.0, 10.0), 'asymmetric'), (ValveRange(0, 5, 10), 'ints'),
    (ValveRange(0.3, 1.7, 4.9), 'inexact-spans'), (ValveRange(-50.0, -1e-300, 50.0), 'tiny')]]


def _bits(value) -> tuple:
    return type(value), struct.pack('<d', value)


@pytest.mark.parametrize('valve', VALVES)
@pytest.mark.parametrize('to', VALVES)
def test_convert_is_opening_then_voltage_bit_for_bit(valve, to):
    """Exact: the same float (sign of zero, NaN payload) and type for every edge voltage."""
    for voltage in _edges(valve):
        expected = reference_voltage(to, reference_opening(valve, voltage))
        assert _bits(valve.convert(voltage, to)) == _bits(expected), voltage


@pytest.mark.parametrize('valve', VALVES)
def test_opening_and_voltage_are_the_reference_bit_for_bit(valve):
    for voltage in _edges(valve):
        assert _bits(valve.opening(voltage)) == _bits(reference_opening(valve, voltage)), voltage
    for opening in _edges(ValveRange(-1.0, 0.0, 1.0)):
        assert _bits(valve.voltage(opening)) == _bits(reference_voltage(valve, opening)), opening


@pytest.mark.parametrize('values, words', [
    pytest.param((0.0, 5.0, 5.0), 'valve_min_voltage < valve_centre_voltage', id='centre-at-max'),
    pytest.param((5.0, 2.5, 0.0), 'valve_min_voltage < valve_centre_voltage', id='reversed'),
    pytest.param((0.0, math.nan, 5.0), 'valve_centre_voltage = nan', id='nan'),
    pytest.param((0.0, 2.5, 100.0), 'valve_max_voltage = 100.0', id='beyond-50V'),
    pytest.param((0.0, 2.5, True), 'valve_max_voltage = True', id='bool'),
])
def test_an_inconsistent_valve_range_is_rejected_naming_the_values(values, words):
    with pytest.raises(ValueError, match=words):
        ValveRange(*values)


# -- CommandGate ---------------------------------------------------------------------------------

def gate_with_states(valve=PAPER_VALVE, timeout=contract.DEFAULT_WATCHDOG_TIMEOUT, states=100):
    """A gate whose driver published states at 0, 1, ..., ``states - 1`` ms."""
    gate = CommandGate(valve, timeout)
    for k in range(states):
        gate.published(k * MS)
    return gate


@pytest.mark.parametrize('answered_ns, voltage, has_valve, verdict', [
    pytest.param(99 * MS, 3.0, True, contract.VALID, id='valid'),
    pytest.param(60 * MS, 3.0, True, contract.VALID, id='39-ms-old'),
    pytest.param(99 * MS, 7.0, True, contract.CLAMPED, id='too-high'),
    pytest.param(99 * MS, -1.0, True, contract.CLAMPED, id='too-low'),
    pytest.param(99 * MS, math.nan, True, contract.NOT_FINITE, id='nan'),
    pytest.param(99 * MS, math.inf, True, contract.NOT_FINITE, id='inf'),
    pytest.param(99 * MS, 3.0, False, contract.NOT_THE_VALVE, id='another-joint'),
    pytest.param(40 * MS, 3.0, True, contract.STALE, id='59-ms-old'),
    pytest.param(100 * MS, 3.0, True, contract.FROM_THE_FUTURE, id='future'),
    pytest.param(99 * MS - 500_000, 3.0, True, contract.NOT_PUBLISHED, id='between-states'),
])
def test_every_command_gets_a_verdict(answered_ns, voltage, has_valve, verdict):
    gate = gate_with_states()
    assert gate.accept(1.0, answered_ns, voltage, has_valve) == verdict
    fed = verdict in (contract.VALID, contract.CLAMPED)
    assert (gate.last_valid == 1.0) is fed
    assert gate.held == (PAPER_VALVE.clamp(voltage) if fed else PAPER_VALVE.centre)
    assert gate.take_counts() == {verdict: 1} and gate.take_counts() == {}


def test_before_any_state_every_answer_is_from_the_future():
    assert CommandGate().accept(0.0, 0, 3.0) == contract.FROM_THE_FUTURE


def test_no_command_yet_is_centred_and_no_trip():
    gate = gate_with_states()
    assert gate.output(100.0) == PAPER_VALVE.centre and not gate.tripped


@pytest.mark.parametrize('stream', [
    pytest.param(None, id='silence'),
    pytest.param((99 * MS, math.nan, True), id='nan'),
    pytest.param((99 * MS, 3.0, False), id='another-joint'),
    pytest.param((40 * MS, 3.0, True), id='stale'),
])
def test_invalid_commands_centre_the_valve_exactly_when_silence_does(stream):
    """The default 50 ms: held until 50 ms after the last valid command, centred after, on a
    1 kHz stream of invalid commands as without any command."""
    gate = gate_with_states()
    assert gate.accept(10.0, 99 * MS, 4.0) == contract.VALID
    outputs = {}
    for k in range(1, 101):  # 1 ms steps after the last valid command
        now = 10.0 + k * 1e-3
        if stream is not None:
            gate.accept(now, *stream[:2], has_valve=stream[2])
        outputs[k] = (gate.output(now), gate.tripped)
    assert all(outputs[k] == (4.0, False) for k in range(1, 50))
    assert all(outputs[k] == (PAPER_VALVE.centre, True) for k in range(51, 101))
    reason = gate.trip_reason()
    if stream is None:
        assert reason == 'no valve command for 0.05 s'
    else:
        assert reason.startswith('no valid valve command for 0.05 s (refused: 100 ')


def test_a_valid_command_after_a_trip_drives_again_and_clears_the_reason():
    gate = gate_with_states()
    gate.accept(0.0, 99 * MS, 4.0)
    gate.accept(0.01, 99 * MS, math.nan)
    assert gate.output(1.0) == PAPER_VALVE.centre and gate.tripped
    gate.published(100 * MS)
    assert gate.accept(1.001, 100 * MS, 3.0) == contract.VALID
    assert gate.output(1.002) == 3.0 and not gate.tripped
    assert gate.trip_reason() == 'no valve command for 0.05 s'


def test_restart_centres_and_counts_the_timeout_from_then():
    gate = gate_with_states()
    gate.accept(0.0, 99 * MS, 4.0)
    assert gate.output(1.0) == PAPER_VALVE.centre and gate.tripped
    gate.restart(5.0)  # e.g. released after a hold of 5 s: not 5 s without commands
    assert not gate.tripped and gate.held == PAPER_VALVE.centre
    assert gate.output(5.04) == PAPER_VALVE.centre and not gate.tripped
    assert gate.output(5.06) == PAPER_VALVE.centre and gate.tripped


def test_published_keeps_only_the_states_within_the_timeout():
    gate = gate_with_states(states=200)
    assert gate.newest_ns == 199 * MS
    assert gate.accept(0.0, 149 * MS, 3.0) == contract.VALID  # 50 ms: still answerable
    assert gate.accept(0.0, 148 * MS, 3.0) == contract.STALE
    gate.published(199 * MS)  # the same state again (lockstep re-publication)
    assert gate.newest_ns == 199 * MS
    gate.published(5 * MS)  # stamps went backwards: the older ones are forgotten
    assert gate.accept(0.0, 5 * MS, 3.0) == contract.VALID
    assert gate.accept(0.0, 199 * MS, 3.0) == contract.FROM_THE_FUTURE


def test_a_changed_timeout_sets_which_published_states_are_kept():
    gate = CommandGate(PAPER_VALVE, 0.01)
    gate.set_watchdog_timeout(0.1)
    for k in range(200):
        gate.published(k * MS)
    assert gate.accept(0.0, 120 * MS, 3.0) == contract.VALID  # 79 ms old: kept
    gate.set_watchdog_timeout(0.02)
    gate.published(200 * MS)
    assert gate.accept(0.0, 179 * MS, 3.0) == contract.STALE
    assert gate.accept(0.0, 180 * MS, 3.0) == contract.VALID
    gate.set_watchdog_timeout(0.1)  # forgotten states stay forgotten
    assert gate.accept(0.0, 179 * MS, 3.0) == contract.NOT_PUBLISHED


def test_jittered_stamps_are_answered_by_their_exact_value():
    gate = CommandGate(TEN_VOLT)
    stamps = [1_700_000_000_000_000_000 + k * MS + (k * 7919) % 200_000 for k in range(60)]
    for stamp in stamps:
        gate.published(stamp)
    assert gate.accept(0.0, stamps[-3], 6.0) == contract.VALID
    assert gate.accept(0.0, stamps[-3] + 1, 6.0) == contract.NOT_PUBLISHED


@pytest.mark.parametrize('timeout', [0.0, -1.0, math.nan, 11.0, True])
def test_a_watchdog_timeout_outside_0_to_10_s_is_rejected(timeout):
    with pytest.raises(ValueError, match='watchdog_timeout'):
        CommandGate(PAPER_VALVE, timeout)
    with pytest.raises(ValueError, match='watchdog_timeout'):
        CommandGate().set_watchdog_timeout(timeout)


# -- /diagnostics --------------------------------------------------------------------------------

def test_driver_status_levels_and_keys():
    gate = gate_with_states()
    gate.accept(0.0, 99 * MS, 4.0)
    level, summary, values = contract.driver_status(gate, gate.take_counts(), True, 1000.0, 0,
                                                    [MS, 2 * MS, 3 * MS])
    assert (level, summary) == ('ok', 'running')
    assert set(contract.DIAGNOSTIC_KEYS) <= set(values)
    assert values[contract.DIAG_LATENCY_P50] == 2.0 and values[contract.DIAG_VALID] == 1
    gate.accept(0.01, 99 * MS, 9.0)
    level, summary, values = contract.driver_status(gate, gate.take_counts(), True, 1000.0, 0,
                                                    [])
    assert (level, values[contract.DIAG_CLAMPED]) == ('warn', 1) and 'clamped' in summary
    assert contract.DIAG_LATENCY_P99 not in values
    gate.accept(0.02, 99 * MS, math.nan)
    gate.output(1.0)
    level, summary, values = contract.driver_status(gate, gate.take_counts(), True, 1000.0, 1,
                                                    [])
    assert level == 'error' and summary.endswith('valve centred') and '1 no finite' in summary
    assert values[contract.DIAG_WATCHDOG] == 'tripped' and values[contract.DIAG_TRIPS] == 1
    assert values[contract.DIAG_INVALID] == 1
