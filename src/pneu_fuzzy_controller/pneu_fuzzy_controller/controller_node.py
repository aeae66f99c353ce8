"""``ros2 run pneu_fuzzy_controller controller``: the fuzzy PD position controller.

Answers every piston state message with one valve command stamped like that state (see
``pneu_plant.messages``), with dt taken from consecutive state stamps. A state seen again (same
stamp) gets the same command again; a stamp going backwards resets the derivative term.
A new setpoint starts a new step: its first command has no derivative term. ``~/reset``
(std_srvs/Trigger) clears the derivative memory and reports the active setpoint.
"""

from __future__ import annotations

import math

import rclpy
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from pneu_fuzzy_controller.fuzzy_pd import (
    DEFAULT_DERIVATIVE_GAIN,
    DEFAULT_ERROR_GAIN,
    FuzzyPD,
    check_gain,
)
from pneu_plant import messages, ros_runtime

VALVE_CENTRE = 2.5  # [V]


class ControllerNode(Node):
    """Fuzzy PD controller node."""

    def __init__(self):
        super().__init__('controller')
        gain_range = [FloatingPointRange(from_value=1e-6, to_value=1e6)]
        self.declare_parameter('error_gain', DEFAULT_ERROR_GAIN, ParameterDescriptor(
            description='Ke: FIS input e = Ke * (setpoint - position) [1/m]',
            floating_point_range=gain_range))
        self.declare_parameter('derivative_gain', DEFAULT_DERIVATIVE_GAIN, ParameterDescriptor(
            description='Kde: FIS input De = Kde * d(setpoint - position)/dt [s/m]',
            floating_point_range=gain_range))
        self.declare_parameter('fis_file', '', ParameterDescriptor(
            description='MATLAB .fis file of the fuzzy system; empty = the packaged default'))
        self.declare_parameter('stroke', 0.2, ParameterDescriptor(
            description='Stroke of the cylinder: setpoints must lie in [0, stroke] [m]',
            floating_point_range=[FloatingPointRange(from_value=1e-3, to_value=5.0)]))
        self.controller = self._build(self.get_parameter('fis_file').value,
                                      self.get_parameter('error_gain').value,
                                      self.get_parameter('derivative_gain').value)
        self.stroke = self.get_parameter('stroke').value
        # Load the compiled inference now: on the first state of the first step it would stall
        # a realtime loop for a third of a second.
        self.controller.infer_scalar(0.0, 0.0)
        self.add_on_set_parameters_callback(self.parameters_callback)
        self.setpoint = None
        self.last_stamp_ns = None
        self.last_voltage = VALVE_CENTRE

        self.command_publisher = self.create_publisher(JointState, messages.COMMAND_TOPIC,
                                                       messages.STREAM_QOS)
        self.create_subscription(JointState, messages.STATE_TOPIC, self.state_callback,
                                 messages.LATEST_QOS)
        self.create_subscription(Float64, messages.SETPOINT_TOPIC, self.setpoint_callback,
                                 messages.SETPOINT_QOS)
        self.create_service(Trigger, '~/reset', self.reset_callback)
        self.get_logger().info(f'controller up: Ke = {self.controller.error_gain:g} 1/m, '
                               f'Kde = {self.controller.derivative_gain:g} s/m')

    @staticmethod
    def _build(fis_file: str, error_gain: float, derivative_gain: float) -> FuzzyPD:
        if fis_file:
            return FuzzyPD.from_fis(fis_file, error_gain, derivative_gain)
        default = FuzzyPD.default()
        return FuzzyPD(default.fis, error_gain, derivative_gain)

    def parameters_callback(self, parameters) -> SetParametersResult:
        """Validate gains, FIS file and stroke together; apply all or nothing."""
        values = {'fis_file': self.get_parameter('fis_file').value,
                  'error_gain': self.controller.error_gain,
                  'derivative_gain': self.controller.derivative_gain,
                  'stroke': self.stroke}
        values.update({p.name: p.value for p in parameters if p.name in values})
        try:
            check_gain('error_gain', values['error_gain'], '1/m')
            check_gain('derivative_gain', values['derivative_gain'], 's/m')
            controller = self._build(values['fis_file'], values['error_gain'],
                                     values['derivative_gain'])
        except (ValueError, OSError) as error:
            return SetParametersResult(successful=False, reason=str(error))
        if self.setpoint is not None and not 0.0 <= self.setpoint <= values['stroke']:
            return SetParametersResult(successful=False, reason=(
                f"stroke = {values['stroke']!r} m would leave the active setpoint "
                f'{self.setpoint} m outside [0, stroke]'))
        self.controller = controller
        self.stroke = values['stroke']
        return SetParametersResult(successful=True)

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
        self.controller.reset()
        self.last_stamp_ns = None
        response.success = True
        response.message = f'setpoint={self.setpoint}'
        return response

    def state_callback(self, message: JointState):
        try:
            stamp_ns, position, _, _ = messages.joint_state_values(message)
        except ValueError as error:
            self.get_logger().warn(str(error), throttle_duration_sec=1.0)
            return
        if stamp_ns == self.last_stamp_ns:  # the same state again: the same answer again
            self.command_publisher.publish(messages.command_message(stamp_ns, self.last_voltage))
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
            self.get_logger().warn(f'{reason}: valve centred', throttle_duration_sec=1.0)
            self.controller.reset()
            voltage = VALVE_CENTRE
        else:
            voltage = self.controller.step(position, self.setpoint, dt)
        self.last_voltage = voltage
        self.command_publisher.publish(messages.command_message(stamp_ns, voltage))


def main(args=None):
    ros_runtime.init(args)
    node = None
    try:
        node = ControllerNode()
        ros_runtime.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
