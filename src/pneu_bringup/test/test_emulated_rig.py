"""``ros2 run pneu_bringup emulated_rig``: the plant and the controller composed in one process.
Its start-up checks (a bad setting of either node, scheduling that differs between them) and its
help, as a process; and (graph) the composed rig in lockstep, seen from another process: both
nodes, both ``~/reset`` services answered, the plant's states answered; in real time, in this
process, a stall's caught-up ticks each answered before the next.

Every process runs in a ROS domain of the test's own (200-232, as the other packages' graph
tests) over UDPv4 alone, as tests/conftest.py sets up the node-graph tests (shared memory left
locks behind killed processes there)."""

import os
import random
import re
import signal
import subprocess
import time

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from pneu_bringup.emulated_rig import EmulatedRig
from pneu_contract import contract, messages
from pneu_fuzzy_controller import controller_node
from pneu_plant import plant_node
from pneu_runtime.status import ExitStatus

EXECUTABLE = ['ros2', 'run', 'pneu_bringup', 'emulated_rig']
PROCESS_TIMEOUT = 15.0  # [s] longest run of a process that must refuse to start
GRAPH_TIMEOUT = 12.0  # [s] longest wait for the composed rig's nodes, services and answers
SETPOINT = 0.1  # [m]
LOG_LINE = re.compile(r'\[(DEBUG|INFO|WARN)\] ')  # the nodes' own logging, not a refusal
PLANT_STATUS = 'pneu_plant: valve driver'


@pytest.fixture()
def own_domain(monkeypatch):
    """This test's ROS domain (returned), in the environment of the test and of the processes it
    starts, with tests/conftest.py's transport settings."""
    domain = random.Random().randrange(200, 233)
    for name, value in (('ROS_DOMAIN_ID', str(domain)), ('FASTDDS_BUILTIN_TRANSPORTS', 'UDPv4'),
                        ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'SUBNET'),
                        ('ROS_STATIC_PEERS', '127.0.0.1')):
        monkeypatch.setenv(name, value)
    return domain


def _run(*args) -> subprocess.CompletedProcess:
    return subprocess.run([*EXECUTABLE, *args], capture_output=True, text=True,
                          timeout=PROCESS_TIMEOUT, env=dict(os.environ))


@pytest.mark.parametrize('args, refusal', [
    pytest.param(['-p', 'bore:=9.0'],
                 '-p bore = 9.0 m is outside the allowed range [0.001, 0.5] m',
                 id='plant-value-out-of-range'),
    pytest.param(['-p', 'controller:error_gain:=0.0'],
                 '-p error_gain = 0.0 1/m is outside the allowed range [1e-06, 1e+06] 1/m',
                 id='controller-value-out-of-range'),
    pytest.param(['-p', 'boer:=0.05'], "-p 'boer' is not a parameter of plant or controller; "
                 "did you mean 'bore'? (see --help)", id='unknown-to-both'),
    pytest.param(['-p', 'controller:bore:=0.05'],
                 "-p 'bore' is not a parameter of controller (see --help)",
                 id='plant-name-for-the-controller'),
    pytest.param(['-p', 'plant:realtime_priority:=0', '-p', 'controller:realtime_priority:=5'],
                 'realtime_priority, cpu = (5, -1) for the controller, (0, -1) for the plant: '
                 'one process has one scheduling', id='scheduling-differs'),
])
def test_a_bad_start_exits_2_with_one_line_naming_it(own_domain, args, refusal):
    """Refused with exit status 2 and one line (besides the nodes' log lines: the scheduling is
    only known once both nodes are built) naming the setting."""
    run = _run('--ros-args', *args)
    assert run.returncode == ExitStatus.USAGE, run.stderr
    lines = [line for line in run.stderr.splitlines() if not LOG_LINE.match(line)]
    assert len(lines) == 1 and lines[0].startswith('emulated_rig: '), run.stderr
    assert refusal in lines[0]
    assert not run.stdout


def test_help_lists_both_nodes_parameters(own_domain):
    """``--help``: exit 0, a section for each node holding every one of its parameters."""
    run = _run('--help')
    assert run.returncode == 0, run.stderr
    text = run.stdout
    plant = text.index('parameters of plant (-p plant:NAME:=VALUE for it alone):')
    controller = text.index('parameters of controller (-p controller:NAME:=VALUE for it alone):')
    assert plant < controller
    sections = ((plant_node.PROGRAM.params, text[plant:controller]),
                (controller_node.PROGRAM.params, text[controller:]))
    for params, section in sections:
        missing = [param.name for param in params if param.help_line() not in section]
        assert not missing


def _spin_until(executor, done, timeout: float) -> bool:
    """Spin ``executor`` until ``done()`` or ``timeout`` [s]; returns ``done()``."""
    deadline = time.monotonic() + timeout
    while not done() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    return done()


def _reset(probe, executor, node: str, accept, timeout: float) -> str:
    """Call ``/<node>/reset`` until its reply's message passes ``accept`` (or ``timeout`` [s]);
    returns the last reply's message."""
    client = probe.create_client(Trigger, f'/{node}/reset')
    deadline = time.monotonic() + timeout
    message = None
    while time.monotonic() < deadline and not (message is not None and accept(message)):
        future = client.call_async(Trigger.Request())
        _spin_until(executor, future.done, max(deadline - time.monotonic(), 0.0))
        if future.done():
            message = future.result().message
    return message


def _answered(statuses) -> bool:
    return any(name == PLANT_STATUS and int(values.get('states answered', 0)) > 0
               and float(values['plant time [s]']) > 0.0 for name, _, _, values in statuses)


@pytest.mark.graph
def test_the_composed_rig_runs_in_lockstep(own_domain):
    """Started alone, in lockstep: /plant and /controller in the graph, both ``~/reset``
    services answered by the one loop (the controller's reply holds the setpoint published),
    the plant's /diagnostics count states answered while plant time advances; SIGINT ends it
    with status 0 and the lockstep summary."""
    process = subprocess.Popen([*EXECUTABLE, '--ros-args', '-p', 'clock_mode:=lockstep'],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                               env=dict(os.environ), start_new_session=True)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=own_domain)
    probe = rclpy.create_node('emulated_rig_probe', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(probe)
    statuses = []
    try:
        setpoint = probe.create_publisher(Float64, messages.SETPOINT_TOPIC,
                                          messages.SETPOINT_QOS)
        setpoint.publish(Float64(data=SETPOINT))  # transient local: the controller gets it
        probe.create_subscription(
            messages.DiagnosticArray, messages.DIAGNOSTICS_TOPIC,
            lambda array: statuses.extend(messages.diagnostics_values(array)), 10)
        deadline = time.monotonic() + GRAPH_TIMEOUT

        def left() -> float:
            return max(deadline - time.monotonic(), 0.0)

        def graph_ready():
            nodes = set(probe.get_node_names_and_namespaces())
            services = {name for name, _ in probe.get_service_names_and_types()}
            return ({('plant', '/'), ('controller', '/')} <= nodes
                    and {'/plant/reset', '/controller/reset'} <= services)

        assert _spin_until(executor, graph_ready, left()), process.poll()
        plant_reply = _reset(probe, executor, 'plant', lambda text: True, left())
        assert contract.reset_stamp(plant_reply) is not None, plant_reply
        controller_reply = _reset(probe, executor, 'controller',
                                  lambda text: text == contract.setpoint_reply(SETPOINT), left())
        assert controller_reply == contract.setpoint_reply(SETPOINT)
        assert _spin_until(executor, lambda: _answered(statuses), left()), statuses
    finally:
        executor.shutdown(timeout_sec=0.0)
        probe.destroy_node()
        rclpy.shutdown(context=context)
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
        try:
            output, _ = process.communicate(timeout=10.0)
        except subprocess.TimeoutExpired:
            process.kill()
            output, _ = process.communicate()
    assert process.returncode == 0, output
    assert 'lockstep: ' in output and 'ticks' in output, output


STALL_TICKS = 5  # ticks due at once after the stall the test makes


@pytest.mark.graph
def test_each_tick_of_a_catch_up_runs_on_the_answer_to_the_one_before(own_domain):
    """Real time, composed: after a stall of STALL_TICKS ticks the plant runs them back to
    back, and the controller answers each state within the process before the next tick is
    computed, so every caught-up state counts as answered in time, as in a tick without a
    stall (the answers drive the ticks as they would in lockstep)."""
    rclpy.init(args=['--ros-args', '-p', 'clock_mode:=realtime'], domain_id=own_domain)
    rig = loop = None
    try:
        rig = EmulatedRig()  # the nodes of the default context, as ros2 run starts them
        plant, loop = rig.plant, rig.make_loop()
        rig.controller.setpoint_callback(Float64(data=SETPOINT))
        deadline = time.monotonic() + GRAPH_TIMEOUT
        while plant.quality.in_time == 0 and time.monotonic() < deadline:  # discovery
            plant_node.spin_once(plant, loop, time.monotonic())
        assert plant.quality.in_time > 0, 'the composed controller answered no state'
        ticks, in_time = plant.tick_count, plant.quality.in_time
        plant.wall_start -= STALL_TICKS * plant_node.TICK  # the process stalled that long
        plant_node.spin_once(plant, loop, time.monotonic())
        caught_up = plant.tick_count - ticks
        assert caught_up >= STALL_TICKS
        assert plant.quality.in_time - in_time == caught_up
        assert plant.last_answered_ns == plant.tick_count * plant_node.TICK_NS
    finally:
        if loop is not None:
            loop.close()
        if rig is not None:
            rig.destroy_node()
        rclpy.shutdown()
