"""The controller node over real topics, in-process: bad input leads to a centred valve or a
rejected setpoint, and every state gets exactly one answer with its stamp."""

import math

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from pneu_fuzzy_controller.controller_node import ControllerNode
from pneu_plant import messages

pytestmark = pytest.mark.graph


@pytest.fixture()
def loop():
    rclpy.init()
    controller = ControllerNode()
    probe = rclpy.create_node('controller_probe')
    answers = []
    probe.create_subscription(JointState, messages.COMMAND_TOPIC,
                              lambda m: answers.append(messages.command_values(m)),
                              messages.STREAM_QOS)
    state = probe.create_publisher(JointState, messages.STATE_TOPIC, messages.STREAM_QOS)
    setpoint = probe.create_publisher(Float64, messages.SETPOINT_TOPIC, messages.SETPOINT_QOS)
    executor = SingleThreadedExecutor()
    executor.add_node(controller)
    executor.add_node(probe)

    def spin_until(condition, timeout=5.0):
        import time
        deadline = time.monotonic() + timeout
        while not condition() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        return condition()

    def send_state(stamp_ns, position):
        joint, _, _ = messages.state_messages(stamp_ns, position, 0.0, 1e5, 1e5, 0.0)
        count = len(answers)
        state.publish(joint)
        assert spin_until(lambda: len(answers) > count)
        return answers[-1]

    spin_until(lambda: state.get_subscription_count() > 0 and
               setpoint.get_subscription_count() > 0)
    yield controller, setpoint, send_state, spin_until
    executor.shutdown()
    controller.destroy_node()
    probe.destroy_node()
    rclpy.shutdown()


def test_answers_with_the_state_stamp_and_centres_on_bad_input(loop):
    controller, setpoint, send_state, spin_until = loop
    assert send_state(1_000_000, 0.0) == (1_000_000, 2.5)  # no setpoint yet: centred
    setpoint.publish(Float64(data=0.1))
    assert spin_until(lambda: controller.setpoint == 0.1)
    stamp, voltage = send_state(2_000_000, 0.0)
    assert stamp == 2_000_000 and voltage > 2.5
    assert send_state(3_000_000, math.nan) == (3_000_000, 2.5)  # NaN position: centred
    assert send_state(3_000_000, 0.0)[1] == 2.5  # the same state again: the same answer


def test_setpoint_outside_the_stroke_is_rejected(loop):
    controller, setpoint, _, spin_until = loop
    setpoint.publish(Float64(data=0.05))
    assert spin_until(lambda: controller.setpoint == 0.05)
    setpoint.publish(Float64(data=0.5))
    spin_until(lambda: False, timeout=0.5)
    assert controller.setpoint == 0.05

