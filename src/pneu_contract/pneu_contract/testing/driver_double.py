"""A hardware-like valve driver for tests: what the driver of a physical proportional valve and
its transducers looks like to the rig, with none of the emulator's extras.

    python tests/driver_double.py [options] [--ros-args ...]

Like a real driver it runs in real time (no lockstep, no /clock), publishes its sensor streams
best effort (the sensor-data QoS), stamps each sample with its own clock (the system clock, at
the sample's jittered time), adds sensor noise and quantisation, has no reset, enable or
parameter services, applies the contract's fail-safe (``pneu_contract.contract.CommandGate``)
and publishes /diagnostics at 1 Hz (with its CPU time per sample). Its streams are raw CDR
(``pneu_contract.cdr``), as a driver in C would send them. It never imports ``pneu_plant``: its
physics is its own, a few lines of plain Python stepped at 1 kHz (0.1 ms substeps):

* a piston of given bore, moving mass and stroke, with end stops;
* two isothermal chambers (dead length at each end) filled and exhausted through a 5/3
  closed-centre valve with a first-order (linear) flow law, mass flow = G |opening| (p_up -
  p_down), G chosen so a dead volume fills with time constant ``--fill-time`` at full opening;
* viscous + Coulomb friction, sticking below a small speed while the air force is below the
  Coulomb force.

Options (the defaults are the emulator's rig: 25 mm bore, 5.5 kg, 200 mm, 0.4 MPa gauge):

  --name NAME              node name (default valve_driver)
  --valve-range MIN CENTRE MAX
                           coil voltages [V] (default 0 2.5 5; a 5/3 spool valve: 0 5 10)
  --rate HZ                sample rate [Hz] (default 1000; the contract asks 1000)
  --jitter S               standard deviation of the sample times [s] (default 1e-4, clipped
                           at 4 sigma and never beyond a third of the period)
  --position-noise M       position noise, standard deviation [m] (default 20e-6)
  --pressure-noise PA      pressure noise, standard deviation [Pa] (default 1000)
  --no-pressures           publish no chamber pressures (they are optional)
  --watchdog-timeout S     fail-safe timeout [s] (default 0.05)
  --bore M, --mass KG, --stroke M, --supply-pressure PA (gauge), --fill-time S,
  --viscous-friction N*s/m, --coulomb-friction N, --dead-length M
  --seed N                 noise seed (default 1)
  --start-position M       the piston's position at start [m] (default 0, the chamber-1 end)
  --declare-valve-range    declare valve_min/centre/max_voltage (read-only parameters, with
                           parameter services) as the contract asks; by default the double
                           declares none, like a driver in C
Deliberately broken doubles (each fails one check of ``check_driver``):
  --ignore-commands        the valve stays centred whatever is commanded (a dead amplifier)
  --no-fail-safe           holds the last finite command forever, answers to any state or joint
                           (the bug of issue #9: NaN commands kept the valve open)
  --rate 500               samples at 500 Hz
Faults a lab makes (issue #17; the experiment and ``check_driver`` must name them):
  --position-scale K       positions published K times too large (1000: in mm)
  --gauge-pressures        pressures published gauge (absolute - 101.325 kPa), not absolute
  --clock-step S AFTER     the stamps jump by S seconds (negative: back), once, AFTER seconds
                           after the first non-zero setpoint on ``setpoint`` (a trial's step)

It starts in well under 2 s (rclpy and pneu_contract only) and stops cleanly on SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import math
import random
import sys
import time
from dataclasses import dataclass

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import ParameterDescriptor
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Float64

from pneu_contract import cdr, contract, messages
from pneu_contract.contract import CommandGate, ValveRange
from pneu_runtime.loop import take_messages
from pneu_runtime.program import init, stop_requested

ATMOSPHERE = 101_325.0  # [Pa]
GAS_CONSTANT_TIMES_TEMPERATURE = 287.0 * 293.0  # R T of air at 20 C [J/kg]
SUBSTEPS = 10
STICK_SPEED = 1e-4  # [m/s]


@dataclass
class Piston:
    """The double's physics (SI; pressures absolute). State: position x [m] from the chamber-1
    end, velocity v [m/s], chamber pressures p1, p2 [Pa]."""

    bore: float = 0.025
    mass: float = 5.5
    stroke: float = 0.2
    supply_pressure: float = 0.4e6  # gauge
    dead_length: float = 0.02
    fill_time: float = 0.005
    viscous_friction: float = 250.0
    coulomb_friction: float = 4.0
    x: float = 0.0
    v: float = 0.0
    p1: float = ATMOSPHERE
    p2: float = ATMOSPHERE

    def __post_init__(self):
        self.area = math.pi * self.bore ** 2 / 4.0
        self.supply = self.supply_pressure + ATMOSPHERE
        # Mass flow per Pa of pressure difference at full opening [kg/(s Pa)].
        self.conductance = (self.area * self.dead_length
                            / (GAS_CONSTANT_TIMES_TEMPERATURE * self.fill_time))

    def step(self, opening: float, dt: float) -> None:
        """Advance ``dt`` [s] with the valve at ``opening`` in [-1, 1] (+1: chamber 1 to supply,
        chamber 2 to exhaust)."""
        h = dt / SUBSTEPS
        g = self.conductance * abs(opening)
        for _ in range(SUBSTEPS):
            if opening >= 0.0:
                flow_1, flow_2 = g * (self.supply - self.p1), -g * (self.p2 - ATMOSPHERE)
            else:
                flow_1, flow_2 = -g * (self.p1 - ATMOSPHERE), g * (self.supply - self.p2)
            volume_1 = self.area * (self.dead_length + self.x)
            volume_2 = self.area * (self.dead_length + self.stroke - self.x)
            self.p1 += h * (GAS_CONSTANT_TIMES_TEMPERATURE * flow_1
                            - self.p1 * self.area * self.v) / volume_1
            self.p2 += h * (GAS_CONSTANT_TIMES_TEMPERATURE * flow_2
                            + self.p2 * self.area * self.v) / volume_2
            force = self.area * (self.p1 - self.p2)
            if abs(self.v) < STICK_SPEED and abs(force) <= self.coulomb_friction:
                self.v = 0.0  # stuck
            else:
                direction = math.copysign(1.0, self.v if self.v != 0.0 else force)
                friction = self.viscous_friction * self.v + self.coulomb_friction * direction
                self.v += h * (force - friction) / self.mass
            self.x += h * self.v
            if self.x <= 0.0 or self.x >= self.stroke:  # end stops take the slide's momentum
                self.x = min(max(self.x, 0.0), self.stroke)
                self.v = 0.0


def quantise(value: float, full_scale: float, bits: int) -> float:
    """``value`` on an ADC of ``bits`` bits over [0, full_scale] (clipped to it)."""
    step = full_scale / (2 ** bits - 1)
    return round(min(max(value, 0.0), full_scale) / step) * step


def parse_options(argv):
    parser = argparse.ArgumentParser(
        prog='driver_double.py', description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--name', default='valve_driver')
    parser.add_argument('--valve-range', type=float, nargs=3, default=(0.0, 2.5, 5.0),
                        metavar=('MIN', 'CENTRE', 'MAX'))
    parser.add_argument('--rate', type=float, default=contract.NOMINAL_STATE_RATE)
    parser.add_argument('--jitter', type=float, default=1e-4)
    parser.add_argument('--position-noise', type=float, default=20e-6)
    parser.add_argument('--pressure-noise', type=float, default=1000.0)
    parser.add_argument('--no-pressures', action='store_true')
    parser.add_argument('--watchdog-timeout', type=float,
                        default=contract.DEFAULT_WATCHDOG_TIMEOUT)
    parser.add_argument('--bore', type=float, default=0.025)
    parser.add_argument('--mass', type=float, default=5.5)
    parser.add_argument('--stroke', type=float, default=0.2)
    parser.add_argument('--supply-pressure', type=float, default=0.4e6)
    parser.add_argument('--fill-time', type=float, default=0.005)
    parser.add_argument('--viscous-friction', type=float, default=250.0)
    parser.add_argument('--coulomb-friction', type=float, default=4.0)
    parser.add_argument('--dead-length', type=float, default=0.02)
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--ignore-commands', action='store_true')
    parser.add_argument('--no-fail-safe', action='store_true')
    parser.add_argument('--start-position', type=float, default=0.0)
    parser.add_argument('--declare-valve-range', action='store_true')
    parser.add_argument('--position-scale', type=float, default=1.0)
    parser.add_argument('--gauge-pressures', action='store_true')
    parser.add_argument('--clock-step', type=float, nargs=2, default=None,
                        metavar=('S', 'AFTER'))
    options = parser.parse_args(argv)
    if not 1.0 <= options.rate <= 10_000.0:
        parser.error(f'--rate {options.rate:g} Hz must be in [1, 10000] Hz')
    if not 0.0 <= options.jitter < 1.0 / options.rate:
        parser.error(f'--jitter {options.jitter:g} s must be in [0, one period)')
    try:
        options.valve = ValveRange(*options.valve_range)
        contract.check_watchdog_timeout(options.watchdog_timeout)
        options.piston = Piston(options.bore, options.mass, options.stroke,
                                options.supply_pressure, options.dead_length, options.fill_time,
                                options.viscous_friction, options.coulomb_friction)
    except ValueError as error:
        parser.error(str(error))
    if not 0.0 <= options.start_position <= options.stroke:
        parser.error(f'--start-position {options.start_position:g} m must be in [0, '
                     f'{options.stroke:g}] m')
    if not (math.isfinite(options.position_scale) and options.position_scale > 0.0):
        parser.error(f'--position-scale {options.position_scale:g} must be a positive factor')
    if options.clock_step and not (math.isfinite(sum(options.clock_step))
                                   and options.clock_step[1] >= 0.0):
        parser.error(f'--clock-step {options.clock_step[0]:g} {options.clock_step[1]:g}: S must '
                     'be finite and AFTER in [0, inf) s')
    options.piston.x = options.start_position
    return options


class DriverDouble:
    """The driver: a plain node (no parameter services), no executor: every pass of its loop
    takes the commands waiting, steps the physics to the next sample time, publishes it."""

    def __init__(self, options):
        self.options = options
        self.node = rclpy.create_node(options.name,
                                      start_parameter_services=options.declare_valve_range)
        if options.declare_valve_range:
            for name, value in (('valve_min_voltage', options.valve.minimum),
                                ('valve_centre_voltage', options.valve.centre),
                                ('valve_max_voltage', options.valve.maximum)):
                self.node.declare_parameter(name, value, ParameterDescriptor(read_only=True))
        self.piston = options.piston
        self.valve = options.valve
        self.gate = CommandGate(self.valve, options.watchdog_timeout)
        self.held = self.valve.centre  # --no-fail-safe: the last finite command
        self.random = random.Random(options.seed)
        self.period_ns = int(round(1e9 / options.rate))
        self.jitter_limit_ns = min(4.0 * options.jitter * 1e9, self.period_ns / 3.0)
        # Stamps: the system clock at each sample's time (samples are scheduled on the
        # monotonic clock, so a stepped system clock cannot disorder them).
        self.epoch_ns = time.time_ns() - time.monotonic_ns()
        self.trips = 0
        self.samples = 0
        self.period_cpu = time.process_time()  # [s] the process's CPU time at the period start
        self.pressure_layout = cdr.pressure_layout(options.pressure_noise ** 2)
        self.latencies_ns = []
        self.log = self.node.get_logger()

        self.joint_publisher = self.node.create_publisher(
            JointState, messages.STATE_TOPIC, messages.SENSOR_DATA_QOS)
        self.pressure_publishers = [] if options.no_pressures else [
            self.node.create_publisher(FluidPressure, topic, messages.SENSOR_DATA_QOS)
            for topic in messages.PRESSURE_TOPICS]
        self.diagnostics_publisher = self.node.create_publisher(
            DiagnosticArray, messages.DIAGNOSTICS_TOPIC, 10)
        self.commands = self.node.create_subscription(
            JointState, messages.COMMAND_TOPIC, lambda data: None, messages.SENSOR_QOS, raw=True)
        self.step_at_ns = None  # --clock-step: when the stamps jump (monotonic clock)
        self.setpoints = self.node.create_subscription(
            Float64, messages.SETPOINT_TOPIC, lambda message: None, messages.SETPOINT_QOS) \
            if options.clock_step else None

    def serve_parameters(self) -> None:
        """--declare-valve-range: answer the parameter services' requests waiting (the double
        runs no executor: its streams are taken in its own loop)."""
        for service in self.node.services:
            while True:
                with service.handle:
                    request, header = service.handle.service_take_request(
                        service.srv_type.Request)
                if header is None:
                    break
                service.send_response(service.callback(request, service.srv_type.Response()),
                                      header)

    def clock_step(self, now_ns: int) -> None:
        """--clock-step: arm on the first non-zero setpoint, then step the epoch once."""
        if self.step_at_ns is None:
            if any(message.data != 0.0 for message in take_messages(self.setpoints)):
                self.step_at_ns = now_ns + int(self.options.clock_step[1] * 1e9)
        elif self.step_at_ns > 0 and now_ns >= self.step_at_ns:
            self.epoch_ns += int(self.options.clock_step[0] * 1e9)
            self.step_at_ns = 0  # (done: once)
            self.log.warn(f'clock stepped by {self.options.clock_step[0]:+g} s (--clock-step)')

    # -- commands -----------------------------------------------------------------------------
    def take_commands(self, now: float) -> None:
        for data in take_messages(self.commands):
            answered_ns, voltage, has_valve = cdr.command_values(data)
            if self.options.no_fail_safe:
                if math.isfinite(voltage):
                    self.held = self.valve.clamp(voltage)
                continue
            verdict = self.gate.accept(now, answered_ns, voltage, has_valve)
            if verdict not in contract.INVALID:
                self.latencies_ns.append(self.stamp_now() - answered_ns)

    def valve_voltage(self, now: float) -> float:
        if self.options.ignore_commands:
            return self.valve.centre
        if self.options.no_fail_safe:
            return self.held
        was_tripped = self.gate.tripped
        voltage = self.gate.output(now)
        if self.gate.tripped and not was_tripped:
            self.trips += 1
            self.log.error(f'{self.gate.trip_reason()}: valve centred (fail-safe)')
        elif was_tripped and not self.gate.tripped:
            self.log.info('valid valve commands are back')
        return voltage

    # -- samples ------------------------------------------------------------------------------
    def stamp_now(self) -> int:
        return self.epoch_ns + time.monotonic_ns()

    def publish_sample(self, sample_ns: int) -> None:
        """The transducers' readings of the piston now, stamped ``sample_ns`` (system clock)."""
        piston, rng, options = self.piston, self.random, self.options
        position = options.position_scale * quantise(
            piston.x + rng.gauss(0.0, options.position_noise), piston.stroke, 16)
        offset = ATMOSPHERE if options.gauge_pressures else 0.0
        pressures = [quantise(p - offset + rng.gauss(0.0, options.pressure_noise), 1.0e6, 12)
                     for p in (piston.p1, piston.p2)]
        # No velocity transducer: velocity is left out.
        self.joint_publisher.publish(cdr.SENSOR_STATE.pack(
            sample_ns, position, piston.area * (pressures[0] - pressures[1])))
        for publisher, pressure in zip(self.pressure_publishers, pressures, strict=False):
            publisher.publish(self.pressure_layout.pack(sample_ns, pressure))
        self.gate.published(sample_ns)
        self.samples += 1

    def publish_diagnostics(self, elapsed: float) -> None:
        level, summary, values = contract.driver_status(
            self.gate, self.gate.take_counts(), True, self.samples / elapsed, self.trips,
            self.latencies_ns)
        cpu = time.process_time()
        if self.samples:
            values[contract.DIAG_CPU_PER_TICK] = (cpu - self.period_cpu) / self.samples * 1e6
        self.period_cpu = cpu
        if self.options.no_fail_safe:
            level, summary = 'warn', 'no fail-safe (a deliberately broken double)'
        self.diagnostics_publisher.publish(messages.diagnostics_message(
            self.node.get_clock().now().to_msg(), f'{self.options.name}: valve driver',
            'driver double', level, summary, values))
        self.samples = 0
        self.latencies_ns = []

    def run(self) -> None:
        """Sample on a monotonic 1/rate grid (each sample at its jittered time) until stopped;
        a stall of more than 0.1 s is skipped, not replayed."""
        self.log.info(f'driver double up: {self.options.rate:g} Hz, valve '
                      f'{self.valve.minimum:g}-{self.valve.maximum:g} V (centre '
                      f'{self.valve.centre:g} V)' + ''.join(
                          f', {flag}' for flag in ('ignore_commands', 'no_fail_safe',
                                                   'declare_valve_range', 'gauge_pressures',
                                                   'position_scale', 'clock_step')
                          if getattr(self.options, flag) is True
                          or getattr(self.options, flag) not in (False, None, 1.0)))
        period = self.period_ns
        next_ns = time.monotonic_ns()
        diagnostics_ns = next_ns + int(contract.DIAGNOSTICS_PERIOD * 1e9)
        diagnostics_start = next_ns
        while not stop_requested():
            jitter = int(max(-self.jitter_limit_ns, min(self.jitter_limit_ns, self.random.gauss(
                0.0, self.options.jitter * 1e9))))
            sample_ns = next_ns + jitter
            wait = (sample_ns - time.monotonic_ns()) * 1e-9
            if wait > 0.0:
                time.sleep(wait)
            now_ns = time.monotonic_ns()
            if now_ns - sample_ns > 100_000_000:  # a stall: start the grid again from now
                self.log.warn(f'{(now_ns - sample_ns) * 1e-9:.3f} s behind: skipped')
                next_ns = now_ns
                continue
            now = now_ns * 1e-9
            if self.setpoints is not None:
                self.clock_step(now_ns)
            self.take_commands(now)
            opening = self.valve.opening(self.valve_voltage(now))
            self.piston.step(opening, period * 1e-9)
            self.publish_sample(self.epoch_ns + sample_ns)
            next_ns += period
            if self.options.declare_valve_range and self.samples % 10 == 0:
                self.serve_parameters()  # every 10 ms
            if now_ns >= diagnostics_ns:
                self.publish_diagnostics((now_ns - diagnostics_start) * 1e-9)
                diagnostics_start = now_ns
                diagnostics_ns += int(contract.DIAGNOSTICS_PERIOD * 1e9)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args = argv[argv.index('--ros-args'):] if '--ros-args' in argv else []
    options = parse_options(argv[:len(argv) - len(ros_args)])
    init(['driver_double', *ros_args])
    driver = DriverDouble(options)
    try:
        driver.run()
    except KeyboardInterrupt:
        pass
    finally:
        driver.node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
