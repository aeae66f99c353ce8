"""The controller node over real topics, in-process: every state gets exactly one answer with its
stamp, whatever its layout (the raw-CDR templates or another, deserialized), bad input leads to
a centred valve or a rejected setpoint, the FIS output is mapped onto the valve's own voltage
range, /diagnostics carry the CPU time per answered state, and best-effort (sensor-data)
publishers of the rig's streams are matched by every subscriber of the controller and the
plant."""

import math
import time

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSCompatibility, ReliabilityPolicy, qos_check_compatible
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Float64

from pneu_contract import contract, messages
from pneu_contract.contract import ValveRange
from pneu_fuzzy_controller.controller_node import ControllerNode
from pneu_fuzzy_controller.fuzzy_pd import FuzzyPD
from pneu_plant.plant_node import PlantNode

# A domain of each test's own: one test here makes an in-process 'plant' (PlantNode), whose
# participant can outlive the test in its domain; in the session's domain the next graph tests
# then saw two plants and refused to run (one rig per graph).
pytestmark = [pytest.mark.graph, pytest.mark.usefixtures('own_ros_domain')]

TEN_VOLT_VALVE = ('valve_min_voltage:=0.0', 'valve_centre_voltage:=5.0',
                  'valve_max_voltage:=10.0')


class Loop:
    """A controller and a probe that plays the driver, on one executor."""

    def __init__(self, state_qos):
        self.controller = ControllerNode()
        self.probe = rclpy.create_node('controller_probe')
        self.answers = []
        self.probe.create_subscription(JointState, messages.COMMAND_TOPIC,
                                       lambda m: self.answers.append(messages.command_values(m)),
                                       messages.STREAM_QOS)
        self.state = self.probe.create_publisher(JointState, messages.STATE_TOPIC, state_qos)
        self.setpoint = self.probe.create_publisher(Float64, messages.SETPOINT_TOPIC,
                                                    messages.SETPOINT_QOS)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.controller)
        self.executor.add_node(self.probe)
        assert self.spin_until(lambda: self.state.get_subscription_count() > 0
                               and self.setpoint.get_subscription_count() > 0)

    def spin_until(self, condition, timeout=10.0):
        deadline = time.monotonic() + timeout
        while not condition() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)
        return condition()

    def send_state(self, stamp_ns, position, joint=contract.JOINT_NAME):
        """Publish a state; return the (stamp, voltage, names the valve) that answers it."""
        message, _, _ = messages.state_messages(stamp_ns, position, 0.0, 1e5, 1e5, 0.0)
        message.name = [joint]
        count = len(self.answers)
        self.state.publish(message)
        assert self.spin_until(lambda: len(self.answers) > count)
        return self.answers[-1]

    def set_point(self, value):
        self.setpoint.publish(messages.setpoint_message(value))

    def close(self):
        self.executor.shutdown()
        self.controller.destroy_node()
        self.probe.destroy_node()


@pytest.fixture()
def loop(request):
    """A controller; indirect parameters: ``params`` (-p overrides), ``state_qos``."""
    options = getattr(request, 'param', {})
    args = ['--ros-args']
    for param in options.get('params', ()):
        args += ['-p', param]
    rclpy.init(args=args)
    loop = Loop(options.get('state_qos', messages.STREAM_QOS))
    yield loop
    loop.close()
    rclpy.shutdown()


def test_answers_with_the_state_stamp_and_centres_on_bad_input(loop, capfd):
    assert loop.send_state(1_000_000, 0.0) == (1_000_000, 2.5, True)  # no setpoint: centred
    loop.set_point(0.1)
    assert loop.spin_until(lambda: loop.controller.setpoint == 0.1)
    stamp, voltage, _ = loop.send_state(2_000_000, 0.0)
    assert stamp == 2_000_000 and voltage > 2.5
    assert loop.send_state(3_000_000, math.nan)[:2] == (3_000_000, 2.5)  # NaN position
    assert loop.send_state(3_000_000, 0.0)[1] == 2.5  # the same state again: the same answer
    # A state without the piston joint is not answered (there is nothing to answer).
    count = len(loop.answers)
    message, _, _ = messages.state_messages(4_000_000, 0.0, 0.0, 1e5, 1e5, 0.0)
    message.name = ['elbow']
    loop.state.publish(message)
    loop.spin_until(lambda: False, timeout=0.3)
    assert len(loop.answers) == count
    assert "no 'piston' joint" in capfd.readouterr().err
    assert loop.send_state(5_000_000, 0.05)[0] == 5_000_000
    # A non-finite setpoint centres the valve until a valid one arrives.
    loop.set_point(math.nan)
    assert loop.spin_until(lambda: loop.controller.setpoint is None)
    assert loop.send_state(6_000_000, 0.0)[1] == 2.5


def _state(stamp_ns, position, layout):
    message, _, _ = messages.state_messages(stamp_ns, position, 0.0, 1e5, 1e5, 0.0)
    if layout == 'no-velocity':  # the driver double's, a template too
        message.velocity = []
    elif layout == 'second-joint':  # no template: deserialized
        message.name = ['rod', contract.JOINT_NAME]
        message.position = [0.3, position]
        message.velocity = message.effort = []
    return message


@pytest.mark.parametrize('layout', ['plant', 'no-velocity', 'second-joint'])
def test_every_state_layout_gets_the_same_answer(loop, layout):
    loop.set_point(0.1)
    assert loop.spin_until(lambda: loop.controller.setpoint == 0.1)
    count = len(loop.answers)
    loop.state.publish(_state(2_000_000, 0.04, layout))
    assert loop.spin_until(lambda: len(loop.answers) > count)
    expected = FuzzyPD.default().step(0.04, 0.1, math.nan)  # the default valve is the FIS's
    assert loop.answers[-1][:2] == (2_000_000, pytest.approx(expected, abs=1e-12))


def test_diagnostics_carry_the_cpu_per_answered_state(loop):
    statuses = []
    loop.probe.create_subscription(
        messages.DiagnosticArray, messages.DIAGNOSTICS_TOPIC,
        lambda m: statuses.extend(messages.diagnostics_values(m)), 10)
    for k in range(1, 21):
        loop.send_state(k * 1_000_000, 0.0)
    assert loop.spin_until(lambda: any(s[3].get('states answered', '0') != '0'
                                       for s in statuses), timeout=5.0)
    name, level, _, values = next(s for s in statuses if s[3]['states answered'] != '0')
    assert name == 'pneu_fuzzy_controller: controller' and level == 'ok'
    assert float(values[contract.DIAG_CPU_PER_TICK]) > 0.0


@pytest.mark.parametrize('outside', [0.5, -0.01], ids=['beyond-the-stroke', 'negative'])
def test_setpoint_outside_the_stroke_is_rejected(loop, capfd, outside):
    loop.set_point(0.05)
    assert loop.spin_until(lambda: loop.controller.setpoint == 0.05)
    log = []
    loop.set_point(outside)
    assert loop.spin_until(lambda: log.append(capfd.readouterr().err)
                           or 'outside the stroke' in ''.join(log))
    assert loop.controller.setpoint == 0.05


@pytest.mark.parametrize('loop', [{'params': TEN_VOLT_VALVE}], indirect=True,
                         ids=['0-10V-valve'])
@pytest.mark.parametrize('position', [0.0, 0.09, 0.1, 0.11, 0.2])
def test_the_fis_output_is_mapped_onto_a_0_to_10_volt_valve(loop, position):
    assert loop.send_state(1_000_000, 0.0)[1] == 5.0  # no setpoint: this valve's centre
    loop.set_point(0.1)
    assert loop.spin_until(lambda: loop.controller.setpoint == 0.1)
    # The first command of a step has no derivative term: the FIS output of e alone, on the
    # paper's 0-5 V scale, is the reference.
    paper = FuzzyPD.default().step(position, 0.1, math.nan)
    expected = contract.PAPER_VALVE.convert(paper, ValveRange(0.0, 5.0, 10.0))
    assert expected == pytest.approx(2.0 * paper, abs=1e-12)  # same opening, twice the volts
    assert loop.send_state(2_000_000, position)[1] == pytest.approx(expected, abs=1e-9)


@pytest.mark.parametrize('loop', [{'state_qos': messages.SENSOR_DATA_QOS}], indirect=True,
                         ids=['sensor-data-qos'])
def test_a_best_effort_state_publisher_is_answered(loop):
    assert loop.state.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
    assert loop.send_state(7_000_000, 0.0)[:2] == (7_000_000, 2.5)


# -- QoS of the rig's subscribers ----------------------------------------------------------------

STREAMS = [(JointState, messages.STATE_TOPIC), (FluidPressure, messages.PRESSURE_TOPICS[0]),
           (FluidPressure, messages.PRESSURE_TOPICS[1]), (JointState, messages.COMMAND_TOPIC)]


@pytest.mark.parametrize('subscriber_qos', [
    pytest.param(messages.SENSOR_QOS, id='sensor'),
    pytest.param(messages.LATEST_QOS, id='latest'),
    pytest.param(messages.recording_qos([messages.SENSOR_DATA_QOS]), id='recorder-best-effort'),
    pytest.param(messages.recording_qos([messages.STREAM_QOS, messages.SENSOR_DATA_QOS]),
                 id='recorder-mixed'),
])
def test_every_stream_subscriber_qos_accepts_a_sensor_data_publisher(subscriber_qos):
    compatibility, reason = qos_check_compatible(messages.SENSOR_DATA_QOS, subscriber_qos)
    assert compatibility != QoSCompatibility.ERROR, reason
    compatibility, reason = qos_check_compatible(messages.STREAM_QOS, subscriber_qos)
    assert compatibility != QoSCompatibility.ERROR, reason


def test_a_sensor_data_publisher_is_matched_by_every_subscriber_of_the_rig_nodes():
    """Every subscription the controller and the plant make on a stream (found from the graph,
    not from a list) is matched by a best-effort publisher."""
    rclpy.init(args=['--ros-args', '-p', 'autostart:=false'])
    nodes = [ControllerNode(), PlantNode()]
    probe = rclpy.create_node('qos_probe')
    publishers = {topic: probe.create_publisher(message_type, topic, messages.SENSOR_DATA_QOS)
                  for message_type, topic in STREAMS}
    executor = SingleThreadedExecutor()
    for node in (*nodes, probe):
        executor.add_node(node)
    try:
        def subscribers():
            return {topic: [info for info in probe.get_subscriptions_info_by_topic(
                        probe.resolve_topic_name(topic)) if info.node_name != 'qos_probe']
                    for topic in publishers}

        def nodes_found():
            return {info.node_name for infos in subscribers().values() for info in infos}

        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and nodes_found() != {'controller', 'plant'}:
            executor.spin_once(timeout_sec=0.05)
        found = subscribers()
        assert {info.node_name for infos in found.values() for info in infos} == {
            'controller', 'plant'}
        for topic, publisher in publishers.items():
            deadline = time.monotonic() + 10.0
            while (publisher.get_subscription_count() < len(found[topic])
                   and time.monotonic() < deadline):
                executor.spin_once(timeout_sec=0.05)
            assert publisher.get_subscription_count() == len(found[topic]), topic
            # (as the graph reports both ends: what a checker of a running driver sees)
            offered, = [info.qos_profile for info in probe.get_publishers_info_by_topic(
                probe.resolve_topic_name(topic)) if info.node_name == 'qos_probe']
            for info in found[topic]:
                compatibility, reason = qos_check_compatible(offered, info.qos_profile)
                assert compatibility != QoSCompatibility.ERROR, (topic, info.node_name, reason)
    finally:
        executor.shutdown()
        for node in (*nodes, probe):
            node.destroy_node()
        rclpy.shutdown()
