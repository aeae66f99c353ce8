"""StreamLoop: the streams' own wait set per pass, the rest polled within POLL_INTERVAL, batches.

In-process nodes on a ROS domain of the test's own (200-232, as the other packages' graph tests).
"""

import random
import struct
import threading
import time
import types

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from pneu_runtime import loop as loop_module
from pneu_runtime.loop import StreamLoop

pytestmark = pytest.mark.graph
DISCOVERY = 10.0  # [s] longest wait for the endpoints to match
# [s] slack on top of POLL_INTERVAL for a loaded machine (2 cores shared with other test runs)
SLACK = 0.2
# The 1 kHz streams' QoS (a deep best-effort reader of a reliable writer), without the contract:
# the runtime is below it.
READER_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
WRITER_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def _state(stamp: int) -> bytes:
    """A serialized JointState with ``stamp`` [ns] (the bytes a raw stream carries)."""
    message = JointState(name=['piston'], position=[0.1], velocity=[0.0], effort=[1.0])
    message.header.stamp.sec, message.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
    return serialize_message(message)


@pytest.fixture()
def rig():
    """(node with a stream, a service and parameter services; publisher; client; their
    executor) in a context of their own."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=random.Random().randrange(200, 233))
    node = rclpy.create_node('loop_node', context=context)
    peer = rclpy.create_node('loop_peer', context=context, start_parameter_services=False)
    rig = types.SimpleNamespace(node=node, peer=peer, received=[])
    rig.subscription = node.create_subscription(
        JointState, 'loop_stream', lambda data, info: rig.received.append((data, info)),
        READER_QOS, raw=True)
    node.create_service(Trigger, 'loop_service', _answer)
    rig.publisher = peer.create_publisher(JointState, 'loop_stream', WRITER_QOS)
    rig.client = peer.create_client(Trigger, 'loop_service')
    rig.executor = SingleThreadedExecutor(context=context)
    rig.executor.add_node(peer)
    try:
        yield rig
    finally:
        rig.executor.shutdown(timeout_sec=0.0)
        peer.destroy_node()
        node.destroy_node()
        rclpy.shutdown(context=context)


def _answer(request, response):
    response.success = True
    return response


def _discovered(rig, loop):
    deadline = time.monotonic() + DISCOVERY
    while time.monotonic() < deadline and not (
            rig.publisher.get_subscription_count() and rig.client.service_is_ready()):
        loop.spin_once(0.01)
        rig.executor.spin_once(timeout_sec=0.0)
    assert rig.publisher.get_subscription_count() and rig.client.service_is_ready()


def _call(rig, loop, timeout: float) -> float:
    """Call the node's service, spinning ``loop`` with ``timeout`` [s] a pass; the wall time
    [s] to the reply."""
    start = time.monotonic()
    future = rig.client.call_async(Trigger.Request())
    while not future.done() and time.monotonic() - start < DISCOVERY:
        rig.executor.spin_once(timeout_sec=0.0)
        loop.spin_once(timeout)
        rig.executor.spin_once(timeout_sec=0.0)
    assert future.done() and future.result().success
    return time.monotonic() - start


class _CountingImplementation:
    """rclpy_implementation whose wait sets count their add_* calls by kind."""

    def __init__(self, implementation, counts):
        self.implementation, self.counts = implementation, counts

    def WaitSet(self, *args):  # noqa: N802 (the name rclpy's implementation uses)
        wait_set = self.implementation.WaitSet(*args)
        counts = self.counts

        class Counted:
            def __getattr__(self, name):
                attribute = getattr(wait_set, name)
                if name.startswith('add_'):
                    def add(handle):
                        counts[name] = counts.get(name, 0) + 1
                        return attribute(handle)
                    return add
                return attribute

        return Counted()


def test_a_pass_adds_the_streams_alone(rig, monkeypatch):
    """Between two polls a pass re-adds only the stream subscriptions, not the node's services
    (six parameter services and one of its own)."""
    loop = StreamLoop(rig.node, [rig.subscription])
    _discovered(rig, loop)
    loop.close()
    counts = {}
    monkeypatch.setattr(loop_module, 'rclpy_implementation', _CountingImplementation(
        loop_module.rclpy_implementation, counts))
    loop = StreamLoop(rig.node, [rig.subscription])
    loop.POLL_INTERVAL = 60.0  # one poll (the first pass), then none in this test
    passes = 50
    for _ in range(passes):
        loop.spin_once(0.0)
    services = len(list(rig.node.services))
    assert counts['add_service'] == services  # the first pass's poll alone
    assert counts['add_subscription'] == passes + 1  # each pass's stream, and the poll's
    loop.close()


@pytest.mark.parametrize('form', ['per message', 'batch'])
def test_stream_messages_reach_their_callback(rig, form):
    """Every message published is handed over once, with its receive timestamp [ns]: one call
    a message, or (batch) lists of (message, info) pairs."""
    loop = StreamLoop(rig.node)
    batches = []
    loop.add_stream(rig.subscription, batches.append if form == 'batch' else None)
    _discovered(rig, loop)
    _every_message_once(loop, rig.publisher, rig.received, batches, form)
    if form == 'batch':
        assert len(batches) < 20  # batches, not a message each
    loop.close()


def _every_message_once(loop, publisher, received, batches, form):
    """Publish 20 states; spinning ``loop``, each reaches the stream's callback (``received``)
    or its batch callback (``batches``) once, in order, with its receive timestamp [ns]; in
    batch form never the per-message callback."""
    sent = [_state(stamp) for stamp in range(1, 21)]
    for data in sent:
        publisher.publish(data)
    deadline = time.monotonic() + DISCOVERY
    taken = received if form == 'per message' else []
    while len(taken) < len(sent) and time.monotonic() < deadline:
        loop.spin_once(0.01)
        if form == 'batch':
            taken = [item for batch in batches for item in batch]
    assert [data for data, _ in taken] == sent
    assert all(info['received_timestamp'] > 0 for _, info in taken)
    if form == 'batch':
        assert not received


def test_a_silent_stream_holds_a_pass_no_longer_than_the_poll_interval(rig):
    """With streams the wait is cut at the next poll: a long timeout does not hold the
    services off."""
    loop = StreamLoop(rig.node, [rig.subscription])
    _discovered(rig, loop)
    start = time.monotonic()
    loop.spin_once(2.0)
    loop.spin_once(2.0)
    assert time.monotonic() - start < 2 * loop.POLL_INTERVAL + SLACK
    assert _call(rig, loop, 2.0) < 2 * loop.POLL_INTERVAL + SLACK
    loop.close()


def test_without_streams_a_request_wakes_the_wait(rig):
    """A node without streams waits on everything: a request ends a long wait at once."""
    loop = StreamLoop(rig.node)
    _discovered(rig, loop)
    assert _call(rig, loop, 5.0) < SLACK + 0.5
    loop.close()


def test_batch_mode_does_not_wake_per_message(rig):
    """With batch_period no message wakes the loop: a pass sleeps to the next poll and takes
    all that came meanwhile, in one call of the batch callback (a loop woken per message
    would return with the first)."""
    loop = StreamLoop(rig.node)
    batches = []
    loop.add_stream(rig.subscription, batches.append)
    _discovered(rig, loop)
    loop.batch_period = 0.5
    loop.spin_once(0.0)  # a poll now: the next is due batch_period later

    def publish():
        for stamp in range(1, 11):
            rig.publisher.publish(_state(stamp))
            time.sleep(0.005)

    publisher = threading.Thread(target=publish)
    start = time.monotonic()
    publisher.start()
    loop.spin_once(2.0)
    elapsed = time.monotonic() - start
    publisher.join()
    assert elapsed >= 0.4  # (the poll, not the first message, ended the pass)
    assert len(batches) == 1 and len(batches[0]) >= 2, [len(batch) for batch in batches]
    loop.close()


# -- several nodes of one process in one loop (the emulator's plant and controller) ------------

OTHER_TIMER_PERIOD = 0.02  # [s]


@pytest.fixture()
def composed(rig):
    """``rig`` and another node of its context (as the controller beside the plant): a service,
    a timer and a stream of its own, with the peer's client and publisher for them."""
    other = rclpy.create_node('loop_other', context=rig.node.context)
    rig.other, rig.other_received, rig.ticks = other, [], []
    rig.other_subscription = other.create_subscription(
        JointState, 'other_stream', lambda data, info: rig.other_received.append((data, info)),
        READER_QOS, raw=True)
    other.create_service(Trigger, 'other_service', _answer)
    other.create_timer(OTHER_TIMER_PERIOD, lambda: rig.ticks.append(time.monotonic()))
    rig.other_publisher = rig.peer.create_publisher(JointState, 'other_stream', WRITER_QOS)
    rig.other_client = rig.peer.create_client(Trigger, 'other_service')
    try:
        yield rig
    finally:
        other.destroy_node()


def _other_discovered(rig, loop):
    deadline = time.monotonic() + DISCOVERY
    while time.monotonic() < deadline and not (
            rig.other_publisher.get_subscription_count() and rig.other_client.service_is_ready()):
        loop.spin_once(0.01)
        rig.executor.spin_once(timeout_sec=0.0)
    assert rig.other_publisher.get_subscription_count() and rig.other_client.service_is_ready()


@pytest.mark.parametrize('streams', ['of the node', 'none'])
def test_the_other_nodes_service_is_served_within_a_poll(composed, streams):
    """A request to a node composed with the loop's own is answered within the poll interval
    (plus SLACK), as one to the node itself: its service is in the poll and the executor."""
    rig = composed
    loop = StreamLoop(rig.node, [rig.subscription] if streams == 'of the node' else [],
                      others=[rig.other])
    _other_discovered(rig, loop)
    other = types.SimpleNamespace(client=rig.other_client, executor=rig.executor)
    assert _call(other, loop, 2.0) < 2 * loop.POLL_INTERVAL + SLACK
    loop.close()


def test_the_other_nodes_timer_runs_in_the_loops_polls(composed):
    """The other node's timer (the controller's 1 Hz /diagnostics, here every 20 ms) runs from
    the polls between the streams' waits: at least half its ticks (the rest: a loaded
    machine) in 0.5 s of passes."""
    rig = composed
    loop = StreamLoop(rig.node, [rig.subscription], others=[rig.other])
    _other_discovered(rig, loop)
    rig.ticks.clear()
    start = time.monotonic()
    while time.monotonic() - start < 0.5:
        loop.spin_once(0.1)
    assert len(rig.ticks) >= 0.5 * 0.5 / OTHER_TIMER_PERIOD, len(rig.ticks)
    loop.close()


def test_timers_run_without_an_executor_pass_one_a_poll(composed, monkeypatch):
    """Ready timers (the plant's and the controller's 1 Hz /diagnostics) run from the poll
    directly, not in an executor pass (about 0.8 ms on top of the callback here), and one a
    poll: two due together run in two polls, the second due at once."""
    rig = composed
    loop = StreamLoop(rig.node, [rig.subscription], others=[rig.other])
    _other_discovered(rig, loop)
    node_ticks = []
    rig.node.create_timer(OTHER_TIMER_PERIOD, lambda: node_ticks.append(time.monotonic()))
    passes = []
    monkeypatch.setattr(loop.executor, 'spin_once', lambda timeout_sec=None: passes.append(1))
    loop._housekept = float('inf')  # no housekeeping pass in this test
    time.sleep(2 * OTHER_TIMER_PERIOD)  # both timers are due now
    rig.ticks.clear()
    loop._poll_due = 0.0
    assert loop.poll_when_due() is True
    assert len(rig.ticks) + len(node_ticks) == 1
    assert loop._poll_due <= time.monotonic()  # the other one: due at once
    deadline = time.monotonic() + 1.0
    while not (rig.ticks and node_ticks) and time.monotonic() < deadline:
        ran = len(rig.ticks) + len(node_ticks)
        loop.poll_when_due()
        assert len(rig.ticks) + len(node_ticks) - ran <= 1  # one a poll
    assert rig.ticks and node_ticks
    assert passes == []
    loop.close()


def test_after_a_timer_the_executor_pass_waits_for_the_next_poll(composed, monkeypatch):
    """A timer and the housekeeping pass due together (the 1 Hz /diagnostics and the 1 s
    housekeeping): the poll runs the timer alone and is due again at once; the next one runs
    the executor pass. Each alone is shorter than the slack of a 1 kHz tick, both are not."""
    rig = composed
    loop = StreamLoop(rig.node, [rig.subscription], others=[rig.other])
    _other_discovered(rig, loop)
    passes = []
    monkeypatch.setattr(loop.executor, 'spin_once', lambda timeout_sec=None: passes.append(1))
    time.sleep(2 * OTHER_TIMER_PERIOD)  # the other node's timer is due
    rig.ticks.clear()
    loop._housekept, loop._poll_due = 0.0, 0.0  # housekeeping is due too
    assert loop.poll_when_due() is True
    assert (len(rig.ticks), passes) == (1, [])
    assert loop._poll_due <= time.monotonic()
    for timer in rig.other.timers:  # (a stall of a period must not make it due again)
        timer.cancel()
    loop.poll_when_due()
    assert passes == [1]
    loop.close()


@pytest.mark.parametrize('form', ['per message', 'batch'])
def test_the_other_nodes_stream_is_taken_by_the_loop(composed, form):
    """A stream of the other node (the controller's states) is taken as the node's own are:
    every message once, with its receive timestamp [ns], and (batch) never by an executor
    pass, though the other node is in the loop's executor."""
    rig = composed
    loop = StreamLoop(rig.node, [rig.subscription], others=[rig.other])
    batches = []
    loop.add_stream(rig.other_subscription, batches.append if form == 'batch' else None)
    _other_discovered(rig, loop)
    _every_message_once(loop, rig.other_publisher, rig.other_received, batches, form)
    loop.close()


def test_take_local_answers_a_state_within_the_process_in_one_call(rig):
    """Composed nodes (pneu_bringup.emulated_rig): the peer's answer, published inside its
    callback, is delivered within the process in the publishing call, so one take_local after
    the publish takes the state, runs the answer, and takes the answer, with no wait; it takes
    one message a stream, and what is left comes with the next call."""
    node, peer = rig.node, rig.peer
    answers = []
    answer_publisher = peer.create_publisher(JointState, 'loop_answer', WRITER_QOS)
    state_publisher = node.create_publisher(JointState, 'loop_state', WRITER_QOS)
    states = peer.create_subscription(JointState, 'loop_state',
                                      lambda data: answer_publisher.publish(data), READER_QOS,
                                      raw=True)
    answered = node.create_subscription(JointState, 'loop_answer', answers.append, READER_QOS,
                                        raw=True)
    rig.executor.remove_node(peer)  # the loop serves it now
    loop = StreamLoop(node, [states, answered], others=[peer])
    alone = StreamLoop(node, [answered])  # a loop of one node: its peers are processes apart
    try:
        deadline = time.monotonic() + DISCOVERY
        while time.monotonic() < deadline and not (state_publisher.get_subscription_count()
                                                   and answer_publisher.get_subscription_count()):
            time.sleep(0.01)
        assert alone.take_local() is False
        for stamp in (1, 2, 3):
            state_publisher.publish(_state(stamp))
            assert loop.take_local() is True
            # this one, at once (its stamp: sec, nanosec after the 4-byte CDR header)
            assert [struct.unpack_from('<iI', data, 4)[1] for data in answers] == \
                list(range(1, stamp + 1))
        assert loop.take_local() is False  # nothing left
        # Two states at once (a burst): one a call, the other at the next, none lost.
        state_publisher.publish(_state(4))
        state_publisher.publish(_state(5))
        assert loop.take_local() is True
        assert len(answers) == 4
        assert loop.take_local() is True
        assert [struct.unpack_from('<iI', data, 4)[1] for data in answers[3:]] == [4, 5]
        assert loop.take_local() is False
    finally:
        alone.close()
        loop.close()
        rig.executor.add_node(peer)
