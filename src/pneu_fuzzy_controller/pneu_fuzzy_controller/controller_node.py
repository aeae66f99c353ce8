"""``ros2 run pneu_fuzzy_controller controller``: the fuzzy PD position controller.

Answers every piston state message with one valve command stamped like that state (the driver
contract, ``pneu_contract.contract``), with dt taken from consecutive state stamps. A state seen
again (same stamp) gets the same command again; a stamp going backwards resets the derivative
term. A new setpoint starts a new step: its first command has no derivative term. The FIS output
(the paper's 0-5 V, 2.5 V centre) is mapped onto the valve's own voltage range. ``~/reset``
(std_srvs/Trigger) clears the derivative memory and reports the active setpoint.

The states are taken raw and read at fixed offsets, the commands published as raw CDR
(``pneu_contract.cdr``: no message objects in the loop; a state of another layout is
deserialized), without an executor pass each (``StreamLoop``); ``realtime_priority`` and ``cpu``
ask for SCHED_FIFO and a core as the plant does (``apply_scheduling``). /diagnostics at 1 Hz:
the states answered and the process's CPU time per answered state over the period.
"""

from __future__ import annotations

import math
import time

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from pneu_contract import cdr, contract, messages
from pneu_contract.contract import ValveRange
from pneu_contract.parameters import valve_params, valve_range
from pneu_fuzzy_controller.fuzzy_pd import (
    DEFAULT_DERIVATIVE_GAIN,
    DEFAULT_ERROR_GAIN,
    FuzzyPD,
    check_gain,
)
from pneu_runtime.params import Param, check_changes, declare, rejected
from pneu_runtime.program import NodeProgram, settle_memory, spin
from pneu_runtime.scheduling import apply_scheduling, scheduling_params

PARAMS = (
    Param('error_gain', DEFAULT_ERROR_GAIN, 'Ke: FIS input e = Ke * (setpoint - position)',
          1e-6, 1e6, unit='1/m'),
    Param('derivative_gain', DEFAULT_DERIVATIVE_GAIN,
          'Kde: FIS input De = Kde * d(setpoint - position)/dt', 1e-6, 1e6, unit='s/m'),
    Param('fis_file', '', 'MATLAB .fis file of the fuzzy system; empty = the packaged default'),
    Param('stroke', 0.2, 'Stroke of the cylinder: setpoints must lie in [0, stroke]', 1e-3, 5.0,
          unit='m'),
    *valve_params('Valve coil voltage'),
    *scheduling_params(),
)
PROGRAM = NodeProgram(
    executable='pneu_fuzzy_controller controller', node_name='controller',
    summary=__doc__.split('\n\n')[0].replace('``', ''), params=PARAMS,
    examples=('ros2 run pneu_fuzzy_controller controller --ros-args -p error_gain:=50.0',
              'ros2 run pneu_fuzzy_controller controller --ros-args -p valve_min_voltage:=0.0 '
              '-p valve_centre_voltage:=5.0 -p valve_max_voltage:=10.0'))


class ControllerNode(Node):
    """Fuzzy PD controller node."""

    def __init__(self):
        super().__init__('controller')
        values = declare(self, PARAMS)
        self.valve = valve_range(values)
        self.fis_file = values['fis_file']
        self.controller = self._build(self.fis_file, values['error_gain'],
                                      values['derivative_gain'])
        self.fis_valve = self._fis_valve(self.controller)
        self.stroke = values['stroke']
        self.scheduling = (values['realtime_priority'], values['cpu'])
        # Load the compiled inference now: on the first state of the first step it would stall
        # a realtime loop for a third of a second.
        self.controller.infer_scalar(0.0, 0.0)
        self.add_on_set_parameters_callback(self.parameters_callback)
        self.setpoint = None
        self.last_stamp_ns = None
        self.last_voltage = self.valve.centre
        self.last_warning = (None, 0.0)  # (text, time.monotonic()) of the latest warn_throttled
        self.answered = 0  # states answered in this diagnostics period
        self.period_cpu = time.process_time()  # [s] the process's CPU time at its start

        self.command_publisher = self.create_publisher(JointState, messages.COMMAND_TOPIC,
                                                       messages.STREAM_QOS)
        self.state_subscription = self.create_subscription(
            JointState, messages.STATE_TOPIC, self.state_callback, messages.LATEST_QOS, raw=True)
        self.diagnostics_publisher = self.create_publisher(
            messages.DiagnosticArray, messages.DIAGNOSTICS_TOPIC, 10)
        self.create_timer(contract.DIAGNOSTICS_PERIOD, self.diagnostics_callback)
        self.create_subscription(Float64, messages.SETPOINT_TOPIC, self.setpoint_callback,
                                 messages.SETPOINT_QOS)
        self.create_service(Trigger, '~/reset', self.reset_callback)
        self.get_logger().info(f'controller up: Ke = {self.controller.error_gain:g} 1/m, '
                               f'Kde = {self.controller.derivative_gain:g} s/m, valve '
                               f'{self.valve.minimum:g}-{self.valve.maximum:g} V')

    @staticmethod
    def _build(fis_file: str, error_gain: float, derivative_gain: float) -> FuzzyPD:
        """The controller of ``fis_file`` (ValueError naming the parameter and the file)."""
        if not fis_file:
            return FuzzyPD(FuzzyPD.default().fis, error_gain, derivative_gain)
        try:
            return FuzzyPD.from_fis(fis_file, error_gain, derivative_gain)
        except OSError as error:
            raise ValueError(f'fis_file = {fis_file!r}: {error.strerror or error}') from None

    @staticmethod
    def _fis_valve(controller: FuzzyPD) -> ValveRange:
        """The FIS's output range as a valve (the paper's 0-5 V, 2.5 V centre): the FIS speaks
        it, the valve may take another. Kept with the controller, not made per state (a
        ValveRange checks itself when made)."""
        low, high = controller.fis.output.range
        return ValveRange(low, (low + high) / 2.0, high)

    def parameters_callback(self, parameters) -> SetParametersResult:
        """Validate gains, FIS file and stroke together; apply all or nothing."""
        problems = check_changes(PARAMS, parameters)
        if problems:
            return rejected(problems)
        values = {'fis_file': self.fis_file,
                  'error_gain': self.controller.error_gain,
                  'derivative_gain': self.controller.derivative_gain,
                  'stroke': self.stroke}
        values.update({p.name: p.value for p in parameters if p.name in values})
        try:
            check_gain('error_gain', values['error_gain'], '1/m')
            check_gain('derivative_gain', values['derivative_gain'], 's/m')
            controller = self._build(values['fis_file'], values['error_gain'],
                                     values['derivative_gain'])
        except ValueError as error:
            return rejected([str(error)])
        if self.setpoint is not None and not 0.0 <= self.setpoint <= values['stroke']:
            return rejected([f"stroke = {values['stroke']!r} m would leave the active "
                                     f'setpoint {self.setpoint} m outside [0, stroke]'])
        self.controller = controller
        self.fis_valve = self._fis_valve(controller)
        self.fis_file = values['fis_file']
        self.stroke = values['stroke']
        return rejected([])

    def setpoint_callback(self, message: Float64):
        value = float(message.data)
        if not math.isfinite(value):
            self.get_logger().warn(f'setpoint {value} m is not finite: valve centred until a '
                                   'valid setpoint arrives')
            self.setpoint = None
            return
        if not 0.0 <= value <= self.stroke:
            self.get_logger().error(f'setpoint {value} m rejected: outside the stroke '
                                    f'[0, {self.stroke}] m; keeping {self.setpoint} m')
            return
        if value != self.setpoint:
            self.controller.reset()
        self.setpoint = value

    def reset_callback(self, request, response):
        settle_memory()  # between trials: no full garbage collection in the next one
        self.controller.reset()
        self.last_stamp_ns = None
        response.success = True
        response.message = contract.setpoint_reply(self.setpoint)
        return response

    def warn_throttled(self, text: str) -> None:
        """A warning at most once a second (another text at once). rclpy's own
        ``throttle_duration_sec`` costs about 0.6 ms a call even when it logs nothing (it
        inspects the caller's frame): on every state that stalls a 1 kHz loop."""
        now = time.monotonic()
        if text != self.last_warning[0] or now - self.last_warning[1] >= 1.0:
            self.last_warning = (text, now)
            self.get_logger().warn(text)

    def diagnostics_callback(self):
        """The period's states answered and CPU time per answered state [us]."""
        cpu = time.process_time()
        values = {'states answered': self.answered}
        if self.answered:
            values[contract.DIAG_CPU_PER_TICK] = (cpu - self.period_cpu) / self.answered * 1e6
        self.diagnostics_publisher.publish(messages.diagnostics_message(
            self.get_clock().now().to_msg(), 'pneu_fuzzy_controller: controller', 'controller',
            'ok', 'answering' if self.answered else 'no states', values))
        self.answered, self.period_cpu = 0, cpu

    def state_callback(self, data: bytes):
        try:
            stamp_ns, position, _, _ = cdr.state_values(data)
        except ValueError as error:
            self.warn_throttled(str(error))
            return
        self.answered += 1
        if stamp_ns == self.last_stamp_ns:  # the same state again: the same answer again
            self.command_publisher.publish(cdr.COMMAND.pack(stamp_ns, self.last_voltage))
            return
        dt = math.nan
        if self.last_stamp_ns is not None:
            if stamp_ns < self.last_stamp_ns:
                self.get_logger().warn('state stamps went backwards: derivative term reset')
                self.controller.reset()
            else:
                dt = (stamp_ns - self.last_stamp_ns) * 1e-9
        self.last_stamp_ns = stamp_ns
        if self.setpoint is None or not math.isfinite(position):
            reason = 'no setpoint yet' if self.setpoint is None else f'position {position} m'
            self.warn_throttled(f'{reason}: valve centred')
            self.controller.reset()
            voltage = self.valve.centre
        else:
            voltage = self.fis_valve.convert(self.controller.step(position, self.setpoint, dt),
                                             self.valve)
        self.last_voltage = voltage
        self.command_publisher.publish(cdr.COMMAND.pack(stamp_ns, voltage))


def run(node: ControllerNode) -> int:
    """Answer the states as they come: taken directly, not one executor pass each
    (``StreamLoop``)."""
    apply_scheduling(node, *node.scheduling)
    return spin(node, [node.state_subscription])


def main(args=None):
    return PROGRAM.main(ControllerNode, args, run)


if __name__ == '__main__':
    raise SystemExit(main())
