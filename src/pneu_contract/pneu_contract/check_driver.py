"""``ros2 run pneu_contract check_driver``: checks that a running valve driver (the plant
emulator, or the driver of a physical valve and its transducers) follows the driver contract
(``pneu_contract.contract``), and prints a pass/fail table.

The checker drives the valve itself, so the controller must not be running (the experiment may
not either). It never drives blind: it first reads the driver's declared valve range
(``valve_*_voltage``) and refuses to drive when it differs from its own or cannot be read;
where a realtime driver declares none, its first commands are brief pulses of its centre
voltage, and a piston that moves stops it (the driver's fail-safe then centres the valve).
Readings in the wrong units (``units``: ``pneu_contract.plausibility``) stop it before it
drives, too. It checks the topics,
their types and QoS (what the driver offers against what
the rig's subscribers ask), the state rate and jitter, monotonic stamps, the optional chamber
pressures, /diagnostics, the response to a small opening and the return to centre, and the
fail-safe: the valve is centred within ``watchdog_timeout`` + ``fail_safe_margin`` after the
commands stop, and when they turn invalid (NaN). A lockstep driver (it publishes /clock, or
re-publishes an unanswered state) is answered state by state; its fail-safe is that it does not
advance without a valid answer. The judgements and their thresholds are in
``pneu_contract.driver_checks``. Exit status: 0 if every check passed, 1 if any failed (the
failed ones are named), 2 for bad parameters.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, JointState

from pneu_contract import contract, messages, plausibility
from pneu_contract import driver_checks as checks
from pneu_contract.driver_checks import Check
from pneu_contract.driver_graph import DriverGraph, ParameterSilenceError
from pneu_contract.parameters import valve_params, valve_range
from pneu_runtime.loop import take_messages
from pneu_runtime.params import Param, declare
from pneu_runtime.program import NodeProgram, stop_requested
from pneu_runtime.status import ExitStatus

POLL = 5e-4  # [s] between polls of the streams (each answers the newest state)
LISTEN = 0.5  # [s] unanswered at first: tells lockstep from realtime
SETTLE = 0.4  # [s] of centred valve before each drive (driver time)
RESPONSE_DRIVE = 0.3  # [s] longest response probe
DRIVE = 0.15  # [s] each fail-safe drive before its stop time
WINDOW = 0.05  # [s] over which speeds are fitted (50 samples)
LOCKSTEP_WAIT = 0.3  # [s] of wall time a lockstep driver must stay put without valid answers
RETURN_TOLERANCE = 0.02  # of the stroke: how near the start each fail-safe drive begins
RETURN_TIMEOUT = 3.0  # [s] of driver time to get there
PULSES = (0.005, 0.01, 0.02)  # [s] of the centre voltage, shortest first (undeclared range)
PULSE_WATCH = 0.15  # [s] of silence after each: the driver's watchdog centres the valve
# A realtime fail-safe test is run again when inconclusive: on a loaded machine the checker's
# own answers can come late (stale) and the driver's watchdog spoil a reference drive.
FAIL_SAFE_ATTEMPTS = 3

PARAMS = (
    Param('probe_opening', 0.04, 'Valve opening of the small test command (fraction of full '
          'opening); the fail-safe drives use at most this', 0.005, 0.5, unit='1'),
    Param('watchdog_timeout', contract.DEFAULT_WATCHDOG_TIMEOUT,
          "The driver's fail-safe timeout", 0.002, 10.0, unit='s'),
    Param('fail_safe_margin', 0.1, 'Time after the watchdog timeout by which the valve must be '
          'centred (the piston is then watched for a window of 50 ms)', 0.0, 5.0, unit='s'),
    Param('rate_tolerance', checks.RATE_TOLERANCE, 'Allowed relative error of the state rate',
          0.001, 1.0, unit='1'),
    Param('stroke', 0.2, 'Stroke of the cylinder (the drives keep off its ends)', 1e-3, 5.0,
          unit='m'),
    Param('supply_pressure', plausibility.UNKNOWN_SUPPLY, 'Supply pressure of the rig, gauge '
          '(no chamber may read more than 10 % above it); the default is the highest the '
          'contract allows, so any shop air passes: give the rig\'s own for a tighter check',
          1e4, plausibility.UNKNOWN_SUPPLY, unit='Pa'),
    Param('discovery_timeout', 10.0, 'How long to wait for the driver to appear', 0.1, 600.0,
          unit='s'),
    *valve_params("Coil voltage of the driver's valve"),
)
PROGRAM = NodeProgram(
    executable='pneu_contract check_driver', node_name='check_driver',
    summary='\n\n'.join(__doc__.split('\n\n')[:2]).replace('``', ''),
    params=PARAMS, interrupted_status=ExitStatus.INTERRUPTED,
    examples=('ros2 run pneu_contract check_driver',
              'ros2 run pneu_contract check_driver --ros-args -p valve_min_voltage:=0.0 '
              '-p valve_centre_voltage:=5.0 -p valve_max_voltage:=10.0',
              'ros2 run pneu_contract check_driver --ros-args -r __ns:=/rig2'))


class StreamStoppedError(RuntimeError):
    """The driver stopped publishing states."""


class DriverChecker(Node):
    """Talks to the driver: reads its streams without an executor (``take_messages``:
    a 1 kHz stream outpaces an executor's passes) and answers its states."""

    def __init__(self):
        super().__init__('check_driver')
        values = declare(self, PARAMS)
        self.valve = valve_range(values)
        self.opening = values['probe_opening']
        self.watchdog_timeout = values['watchdog_timeout']
        self.margin = values['fail_safe_margin']
        self.rate_tolerance = values['rate_tolerance']
        self.stroke = values['stroke']
        self.limits = plausibility.Limits(self.stroke, values['supply_pressure'])
        self.discovery_timeout = values['discovery_timeout']
        self.stamps, self.positions, self.velocities, self.received = [], [], [], []
        self.pressures = ({}, {})  # stamp [ns] -> pressure [Pa]
        self.statuses = []  # (name, level, message, values) of /diagnostics
        self.clock_messages = 0
        self.malformed = []

        def ignore(message):
            pass  # the streams are taken in poll(), never by an executor

        self.state_subscription = self.create_subscription(
            JointState, contract.STATE_TOPIC, ignore, messages.SENSOR_QOS)
        self.pressure_subscriptions = [
            self.create_subscription(FluidPressure, topic, ignore, messages.SENSOR_QOS)
            for topic in contract.PRESSURE_TOPICS]
        self.diagnostics_subscription = self.create_subscription(
            DiagnosticArray, contract.DIAGNOSTICS_TOPIC, ignore, messages.SENSOR_QOS)
        self.clock_subscription = self.create_subscription(
            Clock, contract.CLOCK_TOPIC, ignore, messages.SENSOR_QOS)
        self.command_publisher = self.create_publisher(JointState, contract.COMMAND_TOPIC,
                                                       messages.STREAM_QOS)

    # -- talking to the driver ----------------------------------------------------------------
    def poll(self, voltage: float | None) -> int:
        """Take what the driver published; answer the newest state with ``voltage`` [V] (NaN:
        an invalid command; None: no answer). Returns the number of states taken."""
        if stop_requested():
            raise KeyboardInterrupt
        now = time.monotonic()
        taken = take_messages(self.state_subscription)
        newest = None
        for message in taken:
            try:
                stamp, position, velocity, _ = messages.joint_state_values(message)
            except ValueError as error:
                self.malformed.append(str(error))
                continue
            self.stamps.append(stamp)
            self.positions.append(position)
            self.velocities.append(velocity)
            self.received.append(now)
            newest = stamp
        for chamber, subscription in zip(self.pressures, self.pressure_subscriptions,
                                         strict=True):
            for message in take_messages(subscription):
                stamp, pressure = messages.pressure_value(message)
                chamber[stamp] = pressure
        for message in take_messages(self.diagnostics_subscription):
            self.statuses += messages.diagnostics_values(message)
        self.clock_messages += len(take_messages(self.clock_subscription))
        if newest is not None and voltage is not None:
            self.command_publisher.publish(messages.command_message(newest, voltage))
        return len(taken)

    def newest(self) -> int:
        return self.stamps[-1]

    def run_for(self, seconds: float, command) -> None:
        """Poll for ``seconds`` of driver time (its stamps), answering each poll's newest state
        with ``command(stamp_ns)`` [V] (or None). StreamStoppedError if no state comes for 2 s."""
        start = self.newest()
        last_state = time.monotonic()
        while self.newest() < start + int(seconds * 1e9):
            if self.poll(command(self.newest())):
                last_state = time.monotonic()
            elif time.monotonic() - last_state > 2.0:
                raise StreamStoppedError('no state for 2 s')
            time.sleep(POLL)

    def run_wall(self, seconds: float, voltage: float | None) -> None:
        """Poll for ``seconds`` of wall time, answering with ``voltage`` (or not at all)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.poll(voltage)
            time.sleep(POLL)

    def volts(self, opening: float) -> float:
        return self.valve.voltage(opening)

    def centred(self, stamp_ns):
        return self.valve.centre

    # -- the checks ---------------------------------------------------------------------------
    def check(self) -> list[Check]:
        graph = DriverGraph(self)
        if not graph.discover(self.discovery_timeout, lambda: self.poll(None)):
            return [Check('topics', False, f'no node publishes {contract.STATE_TOPIC} and takes '
                          f'{contract.COMMAND_TOPIC} within {self.discovery_timeout:g} s')]
        result, drivers = graph.checks()
        if result[0].passed is False:
            return result
        try:
            declared = graph.declared_range(drivers)
        except ParameterSilenceError as error:
            return [*result, Check('valve range', False, str(error))]
        clock_published = any(n in drivers for n in graph.publishers(contract.CLOCK_TOPIC))
        listen_from = len(self.stamps)
        self.run_wall(LISTEN, None)
        if len(self.stamps) == listen_from:  # a lockstep driver that published before we came
            self.run_wall(0.1, None)
        if not self.stamps:
            return [*result, Check('state rate', False, f'no state in {LISTEN:g} s')]
        clock_published = clock_published or self.clock_messages > 0
        mode = checks.clock_mode(self.stamps[listen_from:], clock_published)
        result.append(Check('clock mode', None, mode + (' (/clock published)'
                                                         if clock_published else '')))
        before = [units_check(self), checks.declared_range(declared, self.valve)]
        try:
            if before[0].passed is not False and declared is None and mode == 'realtime':
                before.append(centre_pulses(self))
            if any(c.passed is False for c in before):  # not driven: still hear a status
                listen_for_diagnostics(self)
                return [*result, *before, *self.stream_checks(mode, driven=False)]
            motion = self.motion_checks(mode)
        except StreamStoppedError as error:
            motion = [Check('states', False, f'the driver stopped publishing: {error}')]
        return [*result, *not_blamed(units_check(self),
                                     [*before[1:], *self.stream_checks(mode), *motion])]

    def stream_checks(self, mode: str, driven: bool = True) -> list[Check]:
        result = []
        if not driven:  # a second or two of stream: too short to time it
            result += [Check(name, None, 'not judged: the check stopped before driving')
                       for name in ('state rate', 'jitter', 'clock pace')]
        elif mode == 'realtime':
            result += [checks.state_rate(self.stamps, contract.NOMINAL_STATE_RATE,
                                         self.rate_tolerance),
                       checks.jitter(self.stamps, contract.NOMINAL_STATE_RATE),
                       checks.clock_pace(self.stamps, self.received)]
        else:
            result += [Check(name, None, 'paced by the answers (lockstep)')
                       for name in ('state rate', 'jitter', 'clock pace')]
        result.append(checks.monotonic(self.stamps, repeats_allowed=mode == 'lockstep'))
        if self.malformed:
            result.append(Check('state content', False, f'{len(self.malformed)} states refused: '
                                + self.malformed[0]))
        for topic, chamber in zip(contract.PRESSURE_TOPICS, self.pressures, strict=True):
            if not chamber:
                result.append(Check(topic, None, 'absent (optional)'))
                continue
            shared = checks.shared_stamps(self.stamps, list(chamber))
            result.append(Check(topic, shared >= 0.95,
                                f'{len(chamber)} samples, {shared:.1%} stamped like a state '
                                '(at least 95 %)'))
        result.append(checks.diagnostics(self.statuses, contract.DIAGNOSTIC_KEYS))
        return result

    def pressure_difference(self) -> np.ndarray:
        """P1 - P2 [Pa] at each state (NaN where a pressure is missing)."""
        first, second = self.pressures
        return np.array([first.get(s, math.nan) - second.get(s, math.nan) for s in self.stamps])

    def direction(self) -> int:
        """Toward the larger room: +1 (chamber 1 to supply, x grows) or -1."""
        return 1 if self.position() < self.stroke / 2.0 else -1

    def motion_checks(self, mode: str) -> list[Check]:
        result = []
        self.run_for(SETTLE, self.centred)
        direction = self.direction()
        opening = direction * self.opening
        start = self.newest()
        start_x = self.position()

        def probe(stamp_ns):
            return self.volts(opening)

        end = start + int(RESPONSE_DRIVE * 1e9)
        while self.newest() < end and abs(self.positions[-1] - start_x) < 0.1 * self.stroke:
            self.run_for(0.01, probe)
        stop = self.newest()
        window = int(WINDOW * 1e9)
        dp = self.pressure_difference()
        travel = checks.mean_over(self.stamps, self.positions, stop - window // 2, stop + 1) \
            - checks.mean_over(self.stamps, self.positions, start - window, start + 1)
        pressed = checks.mean_over(self.stamps, dp, stop - window // 2, stop + 1) \
            - checks.mean_over(self.stamps, dp, start - window, start + 1)
        result.append(checks.response(direction, travel, pressed, opening))
        driven = checks.rate_of_change(self.stamps, self.positions, stop - window, stop + 1)
        self.run_for(2 * SETTLE, self.centred)
        settled = checks.rate_of_change(self.stamps, self.positions, self.newest() - window,
                                        self.newest() + 1)
        result.append(checks.back_to_centre(driven, settled))
        if mode == 'lockstep':
            return result + [self.lockstep_fail_safe('fail-safe: silence', None),
                             self.lockstep_fail_safe('fail-safe: NaN stream', math.nan)]
        attempt = 1
        fail_safe = self.realtime_fail_safe(abs(driven))
        while (attempt < FAIL_SAFE_ATTEMPTS
               and any(c.detail.startswith('inconclusive') for c in fail_safe)):
            attempt += 1
            fail_safe = self.realtime_fail_safe(abs(driven))
        if attempt > 1:
            fail_safe = [Check(c.name, c.passed, f'{c.detail} (attempt {attempt})')
                         for c in fail_safe]
        return result + fail_safe

    def lockstep_fail_safe(self, name: str, voltage: float | None) -> Check:
        self.run_for(0.05, self.centred)
        self.run_wall(0.1, voltage)  # the answer in flight may still tick once
        stop = self.newest()
        count = len(self.stamps)
        self.run_wall(LOCKSTEP_WAIT, voltage)
        check = checks.lockstep_fail_safe(name, self.stamps[count:], stop)
        self.run_wall(0.2, self.valve.centre)  # answer the re-published state: it goes on
        return check

    def position(self) -> float:
        """The piston's position [m]: the mean of the last 20 samples (noise)."""
        return float(np.nanmean(self.positions[-20:]))

    def return_to(self, target: float) -> None:
        """Drive the piston back near ``target`` [m] (a proportional move at most the probe
        opening), then settle with the valve centred."""
        end = self.newest() + int(RETURN_TIMEOUT * 1e9)
        full_opening_error = 0.05 * self.stroke  # [m]: saturate beyond 5 % of the stroke

        def move(stamp_ns):
            error = target - self.positions[-1]
            return self.volts(max(-1.0, min(1.0, error / full_opening_error)) * self.opening)

        while (abs(self.position() - target) > RETURN_TOLERANCE * self.stroke
               and self.newest() < end):
            self.run_for(0.02, move)
        self.run_for(SETTLE, self.centred)

    def realtime_fail_safe(self, response_speed: float) -> list[Check]:
        """Four drives with the same opening from the same start (see ``driver_checks``): held,
        centred, silence, NaN stream."""
        after = self.watchdog_timeout + self.margin
        span = DRIVE + after + WINDOW
        target = 0.4 * (self.stroke / 2.0) / span  # [m/s]: 40 % of the room
        opening = self.opening
        if response_speed > target:
            opening = max(self.opening * target / response_speed, self.opening / 8.0)
        self.run_for(SETTLE, self.centred)
        home = self.position()
        direction = self.direction()
        volts = self.volts(direction * opening)
        drives = {}
        for variant in ('held', 'centred', 'silence', 'nan'):
            self.return_to(home)
            self.run_for(DRIVE, lambda stamp_ns, v=volts: v)
            stop = self.newest()
            commands = {
                'held': lambda stamp_ns, v=volts: v,
                'centred': lambda stamp_ns, v=volts, s=stop: (
                    v if stamp_ns < s + int(self.watchdog_timeout * 1e9) else self.valve.centre),
                'silence': lambda stamp_ns: None,
                'nan': lambda stamp_ns: math.nan}
            self.run_for(span - DRIVE, commands[variant])
            drives[variant] = (direction, stop)
        self.return_to(home)
        return self.judge_drives(drives, opening)

    def judge_drives(self, drives: dict, opening: float) -> list[Check]:
        window = int(WINDOW * 1e9)
        after = int((self.watchdog_timeout + self.margin) * 1e9)
        dp = self.pressure_difference()

        def drive(variant, values):
            direction, stop = drives[variant]
            return checks.drive_rates(self.stamps, values, direction, stop, after, window)

        names = ('fail-safe: silence', 'fail-safe: NaN stream')
        if abs(drive('held', self.positions).before) >= checks.MIN_SPEED:
            values, signal = self.positions, 'piston speed'
        elif abs(drive('held', dp).before) >= checks.MIN_PRESSURE_RATE:
            values, signal = dp, 'P1 - P2 rate'
        else:
            return [Check(name, False, f'inconclusive: a {opening:.1%} opening moved neither '
                          'the piston nor the pressures') for name in names]
        result = []
        _, stop = drives['held']
        x = np.array(checks.window(self.stamps, self.positions, stop, stop + after + window)[1])
        if x.size and (x.min() <= 0.005 * self.stroke or x.max() >= 0.995 * self.stroke):
            return [Check(name, False, 'inconclusive: the held drive reached an end stop; '
                          'lower probe_opening') for name in names]
        references = (drive('held', values), drive('centred', values))
        note = f' at {opening:.1%} opening'
        for name, variant in zip(names, ('silence', 'nan'), strict=True):
            check = checks.fail_safe(name, drive(variant, values), *references, signal)
            result.append(Check(check.name, check.passed, check.detail + note))
        return result


def listen_for_diagnostics(checker: DriverChecker) -> None:
    """Listen (answering nothing) until a /diagnostics status came, at most two periods."""
    deadline = time.monotonic() + 2.0 * contract.DIAGNOSTICS_PERIOD
    while not checker.statuses and time.monotonic() < deadline:
        checker.run_wall(0.05, None)


def units_check(checker: DriverChecker) -> Check:
    """The plausibility rules on everything the driver published so far."""
    pressures = [np.array(list(chamber.values())) if chamber else None
                 for chamber in checker.pressures]
    problems = plausibility.stream_problems(checker.limits, checker.stamps, checker.positions,
                                            checker.velocities, pressures)
    return Check('units', not problems, '; '.join(problems) or
                 f'{len(checker.stamps)} states within the {checker.stroke:g} m stroke'
                 + (', pressures absolute, at most the supply' if pressures[0] is not None
                    else ''))


def not_blamed(units: Check, motion: list[Check]) -> list[Check]:
    """The units row (first) and the motion rows, whose hints to change ``probe_opening`` give
    way to the units when those are wrong."""
    if units.passed is not False:
        return [units, *motion]
    return [units, *(Check(c.name, c.passed, c.detail.rsplit('; ', 1)[0]
                           + '; the readings are implausible (see units)')
                     if c.passed is False and 'probe_opening' in c.detail else c
                     for c in motion)]


def centre_pulses(checker: DriverChecker) -> Check:
    """Undeclared valve range: brief pulses of the checker's centre voltage, each followed by
    silence, the piston watched; the first that moves it ends the commands. Each pulse is
    measured from where the piston was when it began, so a valve's slow creep over the
    pulses adds nothing."""
    for length in PULSES:
        home, first = checker.position(), len(checker.positions)
        checker.run_for(length, checker.centred)
        checker.run_for(PULSE_WATCH, lambda stamp_ns: None)
        moved = float(np.nanmax(np.abs(np.asarray(checker.positions[first:]) - home)))
        check = checks.centre_pulse(checker.valve.centre, length, moved)
        if check.passed is False:
            break
    return check


def run(checker: DriverChecker) -> int:
    result = checker.check()
    print(checks.report(result))
    failed = checks.failures(result)
    if failed:
        print(f'check_driver: FAILED: {", ".join(failed)}', file=sys.stderr)
        return ExitStatus.CHECKS_FAILED
    print('check_driver: the driver follows the contract')
    return ExitStatus.OK


def main(args=None):
    return PROGRAM.main(DriverChecker, args, run)


if __name__ == '__main__':
    raise SystemExit(main())
