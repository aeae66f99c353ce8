"""``ros2 run pneu_plant plant``: the simulated rig, a stand-in for the valve driver and the
position and pressure transducers.

Publishes every 1 ms tick the piston's JointState and both chambers' FluidPressure (same stamp:
the plant's time, 0 at start) and takes valve commands (see ``pneu_plant.messages``).

Clock modes (parameter ``clock_mode``):

* ``realtime``: a wall-clock 1 kHz loop; it catches up on missed deadlines (a late timer runs
  the ticks that are due, so the average rate stays 1000 Hz) and uses the latest command (zero-
  order hold). No command for ``watchdog_timeout`` -> valve centred, as a real driver fails safe.
* ``lockstep``: a tick runs only when the command answering the last published state has come;
  publishes ``/clock``; as fast as the loop allows and deterministic.

Services: ``~/reset`` (std_srvs/Trigger) puts the piston at rest at x = 0 with the chambers at
their initial pressures, valve centred, and publishes that state with a stamp of its own (its
reply names it); commands answering earlier states are ignored from then on. ``~/enable``
(std_srvs/SetBool) stops or restarts the ticking (the experiment holds the rig while it changes
parameters).
"""

from __future__ import annotations

import collections
import dataclasses
import math
import sys
import time

import rclpy
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, JointState
from std_srvs.srv import SetBool, Trigger

from pneu_plant import messages, ros_runtime
from pneu_plant.model import PARAMETER_SPECS, TICK, Plant, PlantParams, validate
from pneu_plant.params import INITIAL_STATES

CLOCK_MODES = ('realtime', 'lockstep')
VOLTAGE_RANGE = (0.0, 5.0)  # [V]
MAX_CATCH_UP_TICKS = 200  # a stall longer than this (200 ms) is skipped, not replayed
# Lockstep: a state unanswered for LOCKSTEP_RESEND_TIMEOUT is published again (a controller
# started late or restarted); a round trip normally takes about 1 ms, 99 % within a few.
LOCKSTEP_RESEND_TIMEOUT = 0.05  # [s]
LOCKSTEP_RESEND_CHECK = 0.01  # [s] how often the wait is checked
TICK_NS = int(round(TICK * 1e9))
LATENCY_WINDOW = 60_000  # commands (one minute at 1 kHz)


class PlantNode(Node):
    """The simulated servo-pneumatic rig."""

    def __init__(self):
        super().__init__('plant')
        defaults = PlantParams.default()
        for name, value in dataclasses.asdict(defaults).items():
            self.declare_parameter(name, value, _descriptor(name))
        self.declare_parameter('clock_mode', 'realtime', ParameterDescriptor(
            description=f'Clock mode, one of {list(CLOCK_MODES)}'))
        self.declare_parameter('watchdog_timeout', 0.05, ParameterDescriptor(
            description='Realtime mode: centre the valve when no command came for this long [s]',
            floating_point_range=[FloatingPointRange(from_value=0.002, to_value=10.0)]))
        self.plant = Plant(self._params_from_node())
        self.plant.step(self.plant.initial_state(), 2.5)  # load the compiled kernel now, not
        # in the first tick (that would be a 0.3 s stall of the realtime clock)
        self.clock_mode = self.get_parameter('clock_mode').value
        self.watchdog_timeout = self.get_parameter('watchdog_timeout').value
        _check_mode(self.clock_mode)
        self.add_on_set_parameters_callback(self.parameters_callback)
        self.state = self.plant.initial_state()
        self.tick_count = 0  # plant time = tick_count * 1 ms
        self.reset_ns = 0  # stamp of the state the last reset published
        self.voltage = 2.5  # [V] last valid command, held between commands
        self.enabled = True
        self.answered = True
        self.last_command_wall = None
        self.watchdog_tripped = False
        # Realtime: loop latencies of the last LATENCY_WINDOW commands (bounded: the node may
        # run for days).
        self.latencies_ns = collections.deque(maxlen=LATENCY_WINDOW)
        self.resends = 0  # lockstep: unanswered states published again
        self.published_wall = time.monotonic()  # when the last state went out

        self.joint_publisher = self.create_publisher(JointState, messages.STATE_TOPIC,
                                                     messages.STREAM_QOS)
        self.pressure_publishers = [self.create_publisher(FluidPressure, topic,
                                                          messages.STREAM_QOS)
                                    for topic in messages.PRESSURE_TOPICS]
        self.clock_publisher = self.create_publisher(Clock, messages.CLOCK_TOPIC, 10)
        self.create_subscription(JointState, messages.COMMAND_TOPIC, self.command_callback,
                                 messages.STREAM_QOS)
        self.create_service(Trigger, '~/reset', self.reset_callback)
        self.create_service(SetBool, '~/enable', self.enable_callback)

        self.wall_start = None  # realtime: wall time of plant time 0; set when the ticking starts
        if self.clock_mode == 'realtime':
            self.create_timer(TICK, self.realtime_callback)
        else:
            self.create_timer(LOCKSTEP_RESEND_CHECK, self.resend_callback)
        self.publish_state()  # the state at t = 0: the first one to be answered
        self.get_logger().info(
            f'plant up: {self.clock_mode} clock, d = {self.plant.params.bore * 1e3:g} mm, '
            f'Ps = {self.plant.params.supply_pressure / 1e6:g} MPa, '
            f'm = {self.plant.params.load_mass:g} kg')

    # -- parameters ---------------------------------------------------------------------------
    def _params_from_node(self) -> PlantParams:
        names = [f.name for f in dataclasses.fields(PlantParams)]
        return PlantParams(**{n: self.get_parameter(n).value for n in names})

    def parameters_callback(self, parameters) -> SetParametersResult:
        """Validate a change as a whole; apply it at once or reject all of it with a reason."""
        values = dataclasses.asdict(self.plant.params)
        watchdog_timeout = self.watchdog_timeout
        problems = []
        for parameter in parameters:
            if parameter.name in values:
                values[parameter.name] = parameter.value
            elif parameter.name == 'clock_mode':
                problems.append(f'clock_mode = {parameter.value!r}: the clock mode is fixed at '
                                'start (restart the node to change it)')
            elif parameter.name == 'watchdog_timeout':
                watchdog_timeout = parameter.value
        problems += validate(values)
        if problems:
            return SetParametersResult(successful=False, reason='; '.join(problems))
        self.plant = Plant(PlantParams(**values))
        self.watchdog_timeout = watchdog_timeout
        return SetParametersResult(successful=True)

    # -- services -----------------------------------------------------------------------------
    def reset_callback(self, request, response):
        self.state = self.plant.initial_state()
        self.voltage = 2.5
        self.latencies_ns.clear()
        # Plant time only moves forward, and the reset state gets a stamp of its own, so a late
        # answer to the state before the reset cannot pass for an answer to this one.
        self.tick_count += 1
        self.reset_ns = self.tick_count * TICK_NS
        response.success = True
        response.message = f'reset at stamp_ns={self.reset_ns}'
        if self.enabled:
            self.publish_state()
        return response

    def enable_callback(self, request, response):
        if request.data and not self.enabled:
            self.wall_start = None  # realtime: the wall clock restarts from here, not from before
        self.enabled = bool(request.data)
        response.success = True
        response.message = 'ticking' if self.enabled else 'held'
        if self.enabled:  # the state the loop goes on from (a reset one has no other chance)
            self.publish_state()
        return response

    # -- commands -----------------------------------------------------------------------------
    def command_callback(self, message: JointState):
        answered_ns, voltage = messages.command_values(message)
        if answered_ns < self.reset_ns:
            return  # answers a state from before the last reset: it must not drive this one
        if not math.isfinite(voltage):
            self.get_logger().warn(f'ignored a non-finite valve command ({voltage}); holding '
                                   f'{self.voltage:.3f} V', throttle_duration_sec=1.0)
        else:
            if not VOLTAGE_RANGE[0] <= voltage <= VOLTAGE_RANGE[1]:
                self.get_logger().warn(f'valve command {voltage:.3f} V outside {VOLTAGE_RANGE} '
                                       'V: clamped', throttle_duration_sec=1.0)
                voltage = min(max(voltage, VOLTAGE_RANGE[0]), VOLTAGE_RANGE[1])
            self.voltage = voltage
        self.last_command_wall = time.monotonic()
        if self.watchdog_tripped:
            self.watchdog_tripped = False
            self.get_logger().info('valve commands are back')
        now_ns = self.tick_count * TICK_NS
        if self.clock_mode == 'realtime':
            self.latencies_ns.append(now_ns - answered_ns)
            return
        if answered_ns == now_ns and not self.answered and self.enabled:
            self.answered = True
            self.advance()
            self.publish_state()

    # -- ticking ------------------------------------------------------------------------------
    def advance(self):
        self.state = self.plant.step(self.state, self.voltage)
        self.tick_count += 1

    def publish_state(self):
        stamp_ns = self.tick_count * TICK_NS
        y = self.state
        joint, chamber_1, chamber_2 = messages.state_messages(
            stamp_ns, y[0], y[1], y[2], y[3], self.plant.pneumatic_force(y))
        if self.clock_mode == 'lockstep':
            self.clock_publisher.publish(messages.clock_message(stamp_ns))
        self.joint_publisher.publish(joint)
        self.pressure_publishers[0].publish(chamber_1)
        self.pressure_publishers[1].publish(chamber_2)
        self.answered = False
        self.published_wall = time.monotonic()

    def realtime_callback(self):
        if not self.enabled:
            return
        now = time.monotonic()
        if self.wall_start is None:  # start, or released after a hold: neither is a stall
            self.wall_start = now - self.tick_count * TICK
            if self.last_command_wall is not None:  # the watchdog counts running time only
                self.last_command_wall = now
        due = int((now - self.wall_start) / TICK) - self.tick_count
        if due > MAX_CATCH_UP_TICKS:
            self.get_logger().warn(f'{due} ticks behind the wall clock: skipping '
                                   f'{due - 1} ticks of simulated time')
            self.wall_start = now - (self.tick_count + 1) * TICK
            due = 1
        if (self.last_command_wall is None
                or now - self.last_command_wall > self.watchdog_timeout):
            if not self.watchdog_tripped and self.last_command_wall is not None:
                self.get_logger().error(f'no valve command for {self.watchdog_timeout:g} s: '
                                        'valve centred (fail-safe)')
            self.watchdog_tripped = self.last_command_wall is not None
            self.voltage = 2.5
        for _ in range(due):
            self.advance()
            self.publish_state()

    def resend_callback(self):
        waited = time.monotonic() - self.published_wall
        if self.enabled and not self.answered and waited >= LOCKSTEP_RESEND_TIMEOUT:
            self.resends += 1
            self.get_logger().warn(f'waiting for a valve command answering t = '
                                   f'{self.tick_count * TICK:.3f} s; re-publishing the state',
                                   throttle_duration_sec=5.0)
            self.publish_state()

    def latency_summary(self) -> str:
        if self.clock_mode == 'lockstep':
            return (f'lockstep: {self.tick_count} ticks, {self.resends} unanswered states '
                    're-published')
        if not self.latencies_ns:
            return 'no commands answered'
        ordered = sorted(self.latencies_ns)
        median = ordered[len(ordered) // 2] / 1e6
        p99 = ordered[int(0.99 * (len(ordered) - 1))] / 1e6
        return (f'loop latency over the last {len(ordered)} commands: median {median:.3f} ms, '
                f'p99 {p99:.3f} ms')


def _descriptor(name: str) -> ParameterDescriptor:
    if name == 'initial_state':
        return ParameterDescriptor(description='Chamber pressures at reset, one of '
                                               f'{list(INITIAL_STATES)}')
    spec = PARAMETER_SPECS[name]
    descriptor = ParameterDescriptor(description=f'{spec.description} [{spec.unit}]')
    if spec.integer:
        descriptor.integer_range = [IntegerRange(from_value=int(spec.low),
                                                 to_value=int(spec.high))]
    else:
        descriptor.floating_point_range = [FloatingPointRange(from_value=float(spec.low),
                                                              to_value=float(spec.high))]
    return descriptor


def _check_mode(mode: str) -> None:
    if mode not in CLOCK_MODES:
        raise ValueError(f'clock_mode = {mode!r} must be one of {list(CLOCK_MODES)}')


def main(args=None):
    ros_runtime.init(args)
    node = None
    try:
        node = PlantNode()
        ros_runtime.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as error:  # invalid parameters at start: say which, exit non-zero
        print(f'plant: {error}', file=sys.stderr)
        raise SystemExit(2) from None
    finally:
        if node is not None:
            node.get_logger().info(node.latency_summary())
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
