"""The judge of a trial's record, pure and ROS-free: from the record (``TrialRecord``) and what
the driver reported, the row of ``trials.csv``: the metrics, the loop's quality and the status.

The metrics come from the recorded arrays, through the functions the batch path and the MCAP
replay use (``pneu_analysis.metrics.step_metrics``), relative to the step actually made: from the
position at the window's first state to the setpoint. A record whose readings are implausible
(``pneu_contract.plausibility``: a position in mm, gauge pressures, ...) fails with the reason
and has no metrics: they would be of numbers in the wrong units.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pneu_analysis.metrics import step_metrics
from pneu_analysis.trials import trial_status
from pneu_contract import contract, plausibility
from pneu_experiment.trial_record import (
    LoopLimits,
    RecordRules,
    TrialRecord,
    answer_quality,
    grid_problems,
    loop_problems,
    rate_problems,
    stream_quality,
)

STATE, COMMAND = contract.STATE_TOPIC, contract.COMMAND_TOPIC
PRESSURES = contract.PRESSURE_TOPICS


@dataclass(frozen=True)
class Rules:
    """How a rig's records are judged.

    Parameters
    ----------
    grid : bool
        The emulator's 1 ms grid: every tick must be present (else a rate and gap rule).
    answered_grid : bool
        Lockstep: every tick must also be answered by a command.
    loop_checked : bool
        Realtime and physical rigs: the loop's limits apply.
    limits : LoopLimits
    record : RecordRules
    optional_streams : tuple of str
        The optional streams the driver publishes (judged like the state when present).
    vented_start : bool
        The window's first sample is a rest reading: valve centred, chambers vented (the
        emulator's vented reset state).
    """

    grid: bool
    answered_grid: bool
    loop_checked: bool
    limits: LoopLimits
    record: RecordRules
    optional_streams: tuple = ()
    vented_start: bool = False


def judge(record: TrialRecord, row: dict, rules: Rules, setpoint: float, trips: float,
          driver_latencies: list, decode_state: Callable[[bytes], tuple],
          units: plausibility.Limits | None = None,
          decode_pressure: Callable[[bytes], tuple] | None = None) -> dict:
    """Metrics, loop quality and status of a recorded trial.

    Parameters
    ----------
    record : TrialRecord
        The trial's messages.
    row : dict
        The trial's number and factors (copied into the result).
    rules : Rules
        How this rig's records are judged.
    setpoint : float
        The step's target [m].
    trips : float
        The driver's watchdog trips during the trial (NaN: unknown).
    driver_latencies : list of (float, float)
        The (p50, p99) loop latency [ms] the driver reported in each diagnostics period.
    decode_state : callable
        Serialized JointState -> (stamp [ns], position [m], velocity [m/s], force [N]).
    units : plausibility.Limits or None
        The rig's stroke and the trial's supply the readings must fit (None: not judged).
    decode_pressure : callable or None
        Serialized FluidPressure -> (stamp [ns], pressure [Pa]); needed with ``units``.

    Returns
    -------
    dict
        ``row`` plus ``answered``, ``latency_p50`` [s], ``latency_p99`` [s], ``state_rate``
        [Hz], ``max_gap`` [s], ``gaps``, ``skipped_ticks``, ``watchdog_trips``, the metrics
        ``Ts`` [s], ``OS`` [%], ``ITAE`` [m s^2], ``Fmax`` [N] where they exist (not for
        implausible readings), ``status``, and ``_gap`` (why the record is incomplete) when
        it is.
    """
    states = record.in_window(STATE)
    stamps = np.array([s for _, s, _ in states], dtype=np.int64)
    order = np.argsort(stamps)
    states = [states[i] for i in order]
    stamps = stamps[order]
    quality = {**answer_quality(states, record.in_window(COMMAND)),
               **stream_quality(stamps, record.start_ns, record.end_ns)}
    quality['watchdog_trips'] = trips if math.isfinite(trips) else math.nan
    if driver_latencies:
        # The driver's own figure is the loop latency the contract means (its time at receipt
        # minus the answered stamp); the recorder's receipts only bound it from below (it may
        # take a state and its answer in one batch). The worst period's p99.
        quality['latency_p50'] = statistics.median(p50 for p50, _ in driver_latencies) * 1e-3
        quality['latency_p99'] = max(p99 for _, p99 in driver_latencies) * 1e-3
    result = {**row, **quality}
    problems = record_problems(record, rules)
    if problems:
        result['_gap'] = 'record incomplete: ' + ', '.join(problems)
    if len(states) < 2:
        result['status'] = 'failed: fewer than 2 states recorded'
        return result
    try:
        values = [decode_state(data) for _, _, data in states]
        time_axis = (stamps - record.start_ns) * 1e-9
        position = np.array([v[1] for v in values])
        force = np.array([v[3] for v in values])
        if units is not None:
            implausible = unit_problems(record, rules, units, stamps, position,
                                        np.array([v[2] for v in values]), decode_pressure)
            if implausible:
                result['status'] = 'failed: ' + '; '.join(implausible)
                return result
        metrics = step_metrics(time_axis, position, np.nan_to_num(force), setpoint, position[0])
    except ValueError as error:  # e.g. a driver that sent a NaN position
        result['status'] = f'failed: the recorded states give no metrics: {error}'
        return result
    if not np.all(np.isfinite(force)):  # a driver without the force: Fmax is unknown
        metrics['Fmax'] = math.nan
    result.update(metrics)
    result['status'] = trial_status(metrics)
    if rules.loop_checked:
        broken = loop_problems(quality, rules.limits, len(time_axis))
        if not math.isfinite(quality['watchdog_trips']):
            broken.append(f'watchdog trips unknown (no {contract.DIAGNOSTICS_TOPIC} from the '
                          'driver, which the contract requires)')
        if broken:
            result['status'] = 'failed: loop ' + ', '.join(broken)
    return result


def record_problems(record: TrialRecord, rules: Rules) -> list[str]:
    """Why a record is incomplete: ticks missing from the grid, or a stream's rate or gaps."""
    if rules.grid:
        topics = [STATE, *PRESSURES] + ([COMMAND] if rules.answered_grid else [])
        return grid_problems(record, topics, contract.NOMINAL_PERIOD_NS)
    return rate_problems(record, [*contract.REQUIRED_STREAMS, *rules.optional_streams],
                         rules.record)


def unit_problems(record: TrialRecord, rules: Rules, units: plausibility.Limits, stamps,
                  position, velocity, decode_pressure) -> list[str]:
    """The plausibility rules on the record's states and pressures (and, for a vented start,
    its first pressures as a rest reading)."""
    pressures, first = [], []
    for topic in PRESSURES:
        samples = sorted(decode_pressure(data) for _, _, data in record.in_window(topic))
        pressures.append(np.array([p for _, p in samples]) if samples else None)
        first.append(samples[0][1] if samples and samples[0][0] == record.start_ns
                     else math.nan)
    problems = plausibility.stream_problems(units, stamps, position, velocity, pressures)
    if rules.vented_start and not problems:  # (gauge readings fail the bounds already)
        problems += plausibility.rest_problems(units, *first)
    return problems
