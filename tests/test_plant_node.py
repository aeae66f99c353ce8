"""The plant node over real topics, in-process (one executor runs the plant and a probe that
plays the controller).

Realtime: catch-up on missed deadlines, the contract's fail-safe (silence and every kind of
invalid command centre the valve alike, and the log says which), clamping, reset, a hold through
the lifecycle services, cleanup/configure, autostart off, /diagnostics. Lockstep: one tick per
valid answer, re-publication of an unanswered state, one stamp for all state messages and /clock.

The stalls are made on purpose (the test stops spinning for a while), so every check is a bound
the node must meet however loaded the machine is, never a measured rate.
"""

import math
import time

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.executors import SingleThreadedExecutor
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, JointState
from std_srvs.srv import Trigger

from pneu_contract import contract, messages
from pneu_plant.plant_node import (
    LOCKSTEP_RESEND_TIMEOUT,
    MAX_CATCH_UP_TICKS,
    TICK_NS,
    PlantNode,
    latency_summary,
    make_loop,
    spin_once,
)

# Each test in a ROS domain of its own: no 'plant' of another test shares its service names.
pytestmark = [pytest.mark.graph, pytest.mark.usefixtures('own_ros_domain')]

# [s] Long enough that a loaded machine's stalls of the test's single thread (tens of ms) do
# not trip the watchdog or make answers stale; the contract's 50 ms default is exercised on
# CommandGate itself (src/pneu_contract/test).
WATCHDOG_TIMEOUT = 0.5
WATCHDOG_TICKS = int(WATCHDOG_TIMEOUT * 1e3)
CENTRE = contract.PAPER_VALVE.centre


class Rig:
    """A plant node and a probe that plays the controller.

    The plant runs in its own loop (``spin_once``: the plant's loop pass, in realtime the ticks
    due, then its commands and callbacks), an executor runs the probe's service clients and
    /diagnostics after each pass. The 1 kHz streams go
    through a tap node outside the executor whose subscription is read directly after each pass:
    rclpy's executor takes one message per pass, far too slow (hundreds of us a pass on a loaded
    machine) to keep up with a 1 kHz stream on top of the plant's own work.
    """

    def __init__(self, wait_for_state=True):
        self.plant = PlantNode()
        self.probe = rclpy.create_node('plant_probe')
        self.tap = rclpy.create_node('plant_tap', start_parameter_services=False)
        self.stamps, self.positions, self.forces = [], [], []
        self.statuses = []  # (wall time of receipt, name, level, message, values)
        self.clients = {}  # service name -> client of the probe
        self.states = self.tap.create_subscription(JointState, messages.STATE_TOPIC,
                                                   self.state_callback, messages.STREAM_QOS)
        self.taps = [self.states]
        self.probe.create_subscription(DiagnosticArray, messages.DIAGNOSTICS_TOPIC,
                                       self.diagnostics_callback, 10)
        self.command = self.tap.create_publisher(JointState, messages.COMMAND_TOPIC,
                                                 messages.STREAM_QOS)
        self.loop = make_loop(self.plant)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.probe)
        self.deadline = time.monotonic()
        assert self.spin_until(lambda: self.command.get_subscription_count() > 0
                               and (self.stamps or not wait_for_state))

    def tap_subscription(self, message_type, topic, callback):
        """Another stream read through the tap."""
        self.taps.append(self.tap.create_subscription(message_type, topic, callback,
                                                      messages.STREAM_QOS))

    def read_taps(self):
        for subscription in self.taps:
            while True:
                with subscription.handle:
                    taken = subscription.handle.take_message(subscription.msg_type, False)
                if taken is None:
                    break
                subscription.callback(taken[0])

    def state_callback(self, message):
        stamp, position, _, force = messages.joint_state_values(message)
        self.stamps.append(stamp)
        self.positions.append(position)
        self.forces.append(force)

    def diagnostics_callback(self, message):
        for status in messages.diagnostics_values(message):
            self.statuses.append((time.monotonic(), *status))

    def spin_once(self, timeout):
        self.deadline = spin_once(self.plant, self.loop, self.deadline, timeout)
        self.executor.spin_once(timeout_sec=0.0)
        self.read_taps()

    def spin_until(self, condition, timeout=5.0):
        deadline = time.monotonic() + timeout
        while not condition() and time.monotonic() < deadline:
            self.spin_once(0.005)
        return condition()

    def spin_for(self, seconds):
        self.spin_until(lambda: False, timeout=seconds)

    def call(self, service_type, name, request):
        # One client per service, kept, and spun while it waits (the plant of this process
        # answers only while spun). The services that stayed unready for 20 s most likely met a
        # 'plant' of an earlier test in the same domain (hence own_ros_domain, conftest.py).
        client = self.clients.get(name)
        if client is None:
            client = self.clients[name] = self.probe.create_client(service_type, name)
        assert self.spin_until(client.service_is_ready, timeout=20.0)
        future = client.call_async(request)
        assert self.spin_until(future.done)
        return future.result()

    def transition(self, transition_id):
        request = ChangeState.Request(transition=Transition(id=transition_id))
        assert self.call(ChangeState, 'plant/change_state', request).success

    def lifecycle_state(self):
        return self.call(GetState, 'plant/get_state', GetState.Request()).current_state.id

    def send(self, voltage):
        self.command.publish(messages.command_message(self.stamps[-1], voltage))

    def drive(self, voltage, seconds, until=lambda: True, timeout=5.0, message=None):
        """Answer each new state, as a controller does, for ``seconds``, and on until
        ``until()`` holds (at most ``timeout``); return ``until()``. ``message(stamp)`` makes
        the command (default: ``voltage`` answering the latest state)."""
        start = time.monotonic()
        answered = None
        while time.monotonic() - start < timeout:
            if self.stamps and self.stamps[-1] != answered:
                answered = self.stamps[-1]
                if message is None:
                    self.send(voltage)
                else:
                    self.command.publish(message(answered))
            self.spin_once(0.001)
            if time.monotonic() - start >= seconds and until():
                break
        return until()

    def close(self):
        self.loop.close()
        self.executor.shutdown()
        self.plant.destroy_node()
        self.probe.destroy_node()
        self.tap.destroy_node()


def make_rig(*params, wait_for_state=True):
    args = ['--ros-args', '-p', f'watchdog_timeout:={WATCHDOG_TIMEOUT}']
    for param in params:
        args += ['-p', param]
    rclpy.init(args=args)
    rig = Rig(wait_for_state)
    yield rig
    rig.close()
    rclpy.shutdown()


@pytest.fixture()
def rig(request, monkeypatch):
    """A realtime rig; indirect parameters: ``params`` (more -p overrides), ``wait_for_state``,
    ``diagnostics_period`` [s]."""
    options = getattr(request, 'param', {})
    if 'diagnostics_period' in options:
        monkeypatch.setattr(contract, 'DIAGNOSTICS_PERIOD', options['diagnostics_period'])
    yield from make_rig('clock_mode:=realtime', *options.get('params', ()),
                        wait_for_state=options.get('wait_for_state', True))


@pytest.fixture()
def lockstep():
    yield from make_rig('clock_mode:=lockstep')


def assert_consecutive(stamps):
    """Plant time advances exactly one tick per published state: no gap, never backwards (a
    state published again after a hold has the stamp it had)."""
    steps = {b - a for a, b in zip(stamps, stamps[1:], strict=False)}
    assert steps <= {0, TICK_NS} and TICK_NS in steps, f'stamp steps seen: {sorted(steps)[:5]} ns'


# -- realtime: the clock ---------------------------------------------------------------------------

def test_a_missed_deadline_is_caught_up_and_every_tick_published(rig):
    rig.spin_for(0.05)
    before = rig.plant.tick_count
    stall_start = time.monotonic()
    time.sleep(0.1)  # nothing runs: 100 deadlines pass
    due = int((time.monotonic() - stall_start) / 1e-3)
    assert rig.spin_until(lambda: rig.plant.tick_count > before)
    # One late step runs every tick that is due, not just one ...
    assert rig.plant.tick_count - before >= due - 1
    rig.spin_for(0.05)
    # ... and publishes each of them: a record needs every sample.
    assert_consecutive(rig.stamps)
    # Plant time never runs ahead of the wall clock.
    assert rig.plant.tick_count * 1e-3 <= time.monotonic() - rig.plant.wall_start + 1e-3


def test_a_long_stall_is_skipped_with_a_warning(rig, capfd):
    rig.spin_for(0.05)
    before = rig.plant.tick_count
    time.sleep(2.0 * MAX_CATCH_UP_TICKS * 1e-3)
    assert rig.spin_until(lambda: rig.plant.tick_count > before)
    assert rig.plant.tick_count - before == 1  # not replayed: simulated time is not rushed
    rig.spin_for(0.05)
    assert_consecutive(rig.stamps)
    assert rig.plant.skipped_ticks >= 2 * MAX_CATCH_UP_TICKS - 1
    assert 'ticks behind the wall clock' in capfd.readouterr().err


def test_a_loop_that_cannot_keep_up_still_reads_commands_and_answers_services(rig, monkeypatch):
    advance = rig.plant.advance

    def slow_advance(voltage):  # 1.5 ms a tick: the loop falls behind for good
        time.sleep(1.5e-3)
        advance(voltage)

    monkeypatch.setattr(rig.plant, 'advance', slow_advance)
    rig.spin_for(0.1)
    assert rig.lifecycle_state() == State.PRIMARY_STATE_ACTIVE
    assert rig.drive(3.0, 0.2, lambda: rig.plant.voltage == 3.0)


# -- realtime: the fail-safe -----------------------------------------------------------------------

def test_watchdog_centres_the_valve_and_recovers(rig, capfd):
    assert rig.plant.voltage == CENTRE  # no command yet: centred, and no trip
    assert rig.drive(4.0, 0.1, lambda: rig.plant.voltage == 4.0 and rig.positions[-1] > 0.0)
    # (the command, held between ticks, moves the piston)
    assert rig.plant.trips == 0
    assert rig.spin_until(lambda: rig.plant.gate.tripped, timeout=2.0)
    assert rig.plant.voltage == CENTRE and rig.plant.trips == 1
    assert 'no valve command for 0.5 s: valve centred (fail-safe)' in capfd.readouterr().err
    assert rig.drive(3.0, 0.05, lambda: rig.plant.voltage == 3.0 and not rig.plant.gate.tripped)
    assert 'valid valve commands are back' in capfd.readouterr().err
    # Latency is measured from the stamp each command answers.
    assert 'commands' in latency_summary(rig.plant)


def _answering(voltage, name=contract.VALVE_NAME, offset_ns=0):
    """A command factory: ``voltage`` for joint ``name`` answering the latest state shifted by
    ``offset_ns`` (None: no effort at all)."""
    def message(stamp_ns):
        command = messages.command_message(stamp_ns + offset_ns, 0.0)
        command.name = [name]
        command.effort = [] if voltage is None else [voltage]
        return command
    return message


STALE_NS = 2 * WATCHDOG_TICKS * TICK_NS
INVALID_STREAMS = [  # (command factory, what the trip's log line says, plant time to drive first)
    pytest.param(None, 'no valve command for 0.5 s', id='silence'),
    pytest.param(_answering(math.nan), contract.NOT_FINITE, id='nan'),
    pytest.param(_answering(math.inf), contract.NOT_FINITE, id='inf'),
    pytest.param(_answering(-math.inf), contract.NOT_FINITE, id='minus-inf'),
    pytest.param(_answering(None), contract.NOT_FINITE, id='no-effort'),
    pytest.param(_answering(4.0, name=contract.JOINT_NAME), contract.NOT_THE_VALVE,
                 id='another-joint'),
    pytest.param(_answering(4.0, offset_ns=-STALE_NS), contract.STALE, id='stale'),
    pytest.param(_answering(4.0, offset_ns=STALE_NS), contract.FROM_THE_FUTURE, id='future'),
    pytest.param(_answering(4.0, offset_ns=-TICK_NS // 2), contract.NOT_PUBLISHED,
                 id='unpublished-stamp'),
]


@pytest.mark.parametrize('invalid, reason', INVALID_STREAMS)
def test_a_stream_of_invalid_commands_centres_the_valve_as_silence_does(rig, capfd, invalid,
                                                                        reason):
    # (long enough for the stale stamp to be one the plant published)
    assert rig.drive(4.0, 0.1, lambda: rig.plant.voltage == 4.0 and rig.stamps[-1] > STALE_NS,
                     timeout=10.0)
    capfd.readouterr()
    trips = rig.plant.trips
    tripped_at = []

    def tripped():
        if rig.plant.gate.tripped and not tripped_at:
            tripped_at.append(time.monotonic())
        return bool(tripped_at)

    if invalid is None:
        assert rig.spin_until(tripped, timeout=2.0)
    else:  # an invalid answer to each state: none of them may feed the watchdog
        assert rig.drive(None, 0.0, tripped, timeout=2.0, message=invalid)
    # Not before the timeout after the last valid command (answers to the last states driven
    # may still have been on their way): a bound that holds however loaded the machine is.
    assert tripped_at[0] - rig.plant.gate.last_valid >= WATCHDOG_TIMEOUT
    assert rig.plant.voltage == CENTRE and rig.plant.trips == trips + 1
    # The plant ticked on through the timeout (plant time runs with the wall clock; the last
    # valid answer may have been taken before the last tick the drive saw).
    last_valid_plant_time = rig.plant.gate.last_valid - rig.plant.wall_start
    assert rig.plant.tick_count * 1e-3 > last_valid_plant_time + WATCHDOG_TIMEOUT
    rig.drive(None, 0.1, message=invalid) if invalid else rig.spin_for(0.1)
    assert rig.plant.voltage == CENTRE  # and it stays centred
    log = capfd.readouterr().err
    assert 'valve centred (fail-safe)' in log
    trip_line = next(line for line in log.splitlines() if 'fail-safe' in line)
    assert reason in trip_line  # the log says why: silence, or which commands were refused
    if invalid is not None:
        assert log.count('refused valve commands') == 1  # one warning for the whole stream


@pytest.mark.parametrize('command, clamped', [
    pytest.param(7.0, 5.0, id='high'),
    pytest.param(-1.0, 0.0, id='low'),
])
def test_out_of_range_commands_are_clamped_with_one_warning_per_burst(rig, capfd, command,
                                                                      clamped):
    assert rig.drive(3.0, 0.05, lambda: rig.plant.voltage == 3.0)
    capfd.readouterr()
    # A burst of out-of-range answers, longer than a second, gives one warning, not one a
    # second or one a command.
    assert rig.drive(command, 1.2, lambda: rig.plant.voltage == clamped, timeout=5.0)
    assert rig.drive(3.3, 0.0, lambda: rig.plant.voltage == 3.3, timeout=5.0)
    assert all(math.isfinite(x) for x in rig.positions)
    assert capfd.readouterr().err.count('clamped') == 1


def test_reset_puts_the_piston_back_and_time_goes_on(rig):
    assert rig.drive(4.5, 0.1, lambda: rig.positions[-1] > 0.0)
    stale_ns = rig.stamps[-1]
    response = rig.call(Trigger, 'plant/reset', Trigger.Request())
    assert response.success
    reset_ns = int(response.message.split('=')[1])
    # A late answer to a state from before the reset must not drive the reset piston.
    rig.command.publish(messages.command_message(stale_ns, 4.5))
    assert rig.spin_until(lambda: rig.stamps[-1] > reset_ns + 20 * TICK_NS)
    index = rig.stamps.index(reset_ns)  # the reset state is published with its own stamp
    assert rig.positions[index] == 0.0
    assert rig.plant.voltage == CENTRE and max(rig.positions[index:]) == 0.0
    assert rig.stamps == sorted(rig.stamps)


# -- lifecycle -----------------------------------------------------------------------------------

def test_a_hold_is_neither_a_stall_nor_a_dead_controller(rig, capfd):
    assert rig.drive(3.0, 0.05, lambda: rig.plant.voltage == 3.0)
    rig.transition(Transition.TRANSITION_DEACTIVATE)
    assert rig.lifecycle_state() == State.PRIMARY_STATE_INACTIVE
    held_at = rig.plant.tick_count
    assert rig.plant.voltage == CENTRE  # a held driver centres the valve
    # Held longer than any catch-up and than the watchdog, still answered as a controller would.
    rig.drive(3.0, 2.0 * max(WATCHDOG_TIMEOUT, MAX_CATCH_UP_TICKS * 1e-3))
    assert rig.plant.tick_count == held_at and rig.plant.voltage == CENTRE
    rig.transition(Transition.TRANSITION_ACTIVATE)
    assert rig.lifecycle_state() == State.PRIMARY_STATE_ACTIVE
    assert rig.drive(3.0, 0.1, lambda: rig.plant.tick_count > held_at + 20)
    log = capfd.readouterr().err
    assert 'ticks behind' not in log and 'fail-safe' not in log
    assert rig.plant.trips == 0 and rig.plant.skipped_ticks == 0
    assert rig.plant.voltage == 3.0
    assert_consecutive(rig.stamps)  # the release re-publishes the held state, then goes on


def test_cleanup_drops_the_model_and_configure_builds_it_again(rig):
    assert rig.drive(4.5, 0.1, lambda: rig.positions[-1] > 0.0)
    rig.transition(Transition.TRANSITION_DEACTIVATE)
    rig.transition(Transition.TRANSITION_CLEANUP)
    assert rig.lifecycle_state() == State.PRIMARY_STATE_UNCONFIGURED
    assert rig.plant.plant is None
    response = rig.call(Trigger, 'plant/reset', Trigger.Request())
    assert not response.success and 'configure' in response.message
    last = rig.stamps[-1]
    rig.transition(Transition.TRANSITION_CONFIGURE)
    rig.transition(Transition.TRANSITION_ACTIVATE)
    assert rig.spin_until(lambda: rig.stamps[-1] > last + 10 * TICK_NS)
    # A new model at rest, published with a stamp of its own; plant time goes on.
    resumed = rig.stamps.index(last + TICK_NS)
    assert rig.positions[resumed - 1] > 0.0 and rig.positions[resumed] == 0.0
    assert rig.stamps == sorted(rig.stamps)


@pytest.mark.parametrize('rig', [{'params': ['autostart:=false'], 'wait_for_state': False}],
                         indirect=True, ids=['autostart-false'])
def test_without_autostart_the_plant_waits_unconfigured(rig):
    assert rig.lifecycle_state() == State.PRIMARY_STATE_UNCONFIGURED
    rig.spin_for(0.2)
    assert not rig.stamps and rig.plant.tick_count == 0
    rig.transition(Transition.TRANSITION_CONFIGURE)
    rig.spin_for(0.1)
    assert not rig.stamps  # configured is not active
    rig.transition(Transition.TRANSITION_ACTIVATE)
    assert rig.spin_until(lambda: len(rig.stamps) > 10)


# -- /diagnostics --------------------------------------------------------------------------------

def test_diagnostics_at_1_hz_with_rate_watchdog_latency_and_command_counts(rig):
    assert rig.drive(3.0, 0.1)
    rig.statuses.clear()
    for _ in range(20):
        rig.send(7.0)
    rig.drive(3.0, 0.05)
    for _ in range(10):
        rig.send(math.nan)
    assert rig.drive(3.0, 2.2, lambda: len(rig.statuses) >= 3, timeout=6.0)
    times = [status[0] for status in rig.statuses]  # about 1 Hz (a late callback is no error)
    assert 0.5 < (len(times) - 1) / (times[-1] - times[0]) < 2.0
    for _, name, _, _, values in rig.statuses:
        assert name == 'pneu_plant: valve driver'
        assert set(contract.DIAGNOSTIC_KEYS) <= set(values)
        assert float(values[contract.DIAG_RATE]) > 0.0
        assert values[contract.DIAG_WATCHDOG] == 'ok' and values[contract.DIAG_TRIPS] == '0'
        assert float(values[contract.DIAG_CPU_PER_TICK]) > 0.0  # this process's, per tick
    assert any(contract.DIAG_LATENCY_P99 in status[4] for status in rig.statuses)
    total = {key: sum(int(status[4][key]) for status in rig.statuses)
             for key in (contract.DIAG_CLAMPED, contract.DIAG_INVALID)}
    assert total == {contract.DIAG_CLAMPED: 20, contract.DIAG_INVALID: 10}
    assert any(status[2] == 'warn' and 'refused' in status[3] for status in rig.statuses)


# No periodic status in the way: any status is the one the trip published.
@pytest.mark.parametrize('rig', [{'diagnostics_period': 60.0}], indirect=True,
                         ids=['no-periodic-status'])
def test_a_watchdog_trip_is_on_diagnostics_at_once(rig):
    assert rig.drive(4.0, 0.1, lambda: rig.plant.voltage == 4.0)
    assert not rig.statuses
    assert rig.spin_until(lambda: rig.plant.gate.tripped, timeout=2.0)
    assert rig.spin_until(lambda: rig.statuses, timeout=1.0)
    _, _, level, summary, values = rig.statuses[0]
    assert level == 'error' and 'valve centred' in summary
    assert values[contract.DIAG_TRIPS] == '1' and values[contract.DIAG_WATCHDOG] == 'tripped'


# -- lockstep ------------------------------------------------------------------------------------

def test_lockstep_ticks_once_per_valid_answer_with_one_stamp_everywhere(lockstep):
    rig = lockstep
    pressures, clocks = ({}, {}), []
    for i, topic in enumerate(messages.PRESSURE_TOPICS):
        rig.tap_subscription(FluidPressure, topic,
                             lambda m, i=i: pressures[i].__setitem__(*messages.pressure_value(m)))
    rig.tap_subscription(Clock, messages.CLOCK_TOPIC,
                         lambda m: clocks.append(messages.stamp_to_ns(m.clock)))
    # Unanswered, the plant does not tick; after LOCKSTEP_RESEND_TIMEOUT it publishes the same
    # state again (for a controller that came late), and not sooner.
    rig.spin_until(lambda: len(rig.stamps) >= 3, timeout=10 * LOCKSTEP_RESEND_TIMEOUT)
    assert rig.plant.tick_count == 0 and set(rig.stamps) == {0} and len(rig.stamps) >= 3
    assert rig.plant.resends >= 2
    # An answer to another stamp, or an invalid answer to this one, is not an answer.
    for command in (messages.command_message(TICK_NS, 4.0), messages.command_message(0, math.nan),
                    _answering(4.0, name=contract.JOINT_NAME)(0)):
        rig.command.publish(command)
    rig.spin_for(0.02)
    assert rig.plant.tick_count == 0
    for tick in range(1, 51):
        rig.send(4.0)
        assert rig.spin_until(lambda tick=tick: rig.stamps[-1] == tick * TICK_NS)
    rig.spin_for(0.02)
    assert rig.plant.tick_count == 50
    assert sorted(set(rig.stamps)) == [k * TICK_NS for k in range(51)]
    assert rig.positions[-1] > 0.0
    area = rig.plant.plant.params.piston_area
    for stamp in range(TICK_NS, 51 * TICK_NS, TICK_NS):  # the three messages share the stamp
        assert stamp in pressures[0] and stamp in pressures[1]
        assert stamp in clocks
    y = rig.plant.state
    assert pressures[0][50 * TICK_NS] == y[2] and pressures[1][50 * TICK_NS] == y[3]
    last = rig.stamps.index(50 * TICK_NS)  # effort = the pneumatic force A (P1 - P2)
    assert rig.forces[last] == pytest.approx(area * (y[2] - y[3]), rel=1e-12)
    assert rig.forces[last] > 0.0
    assert 'lockstep: 50 ticks' in latency_summary(rig.plant)


def test_lockstep_republishes_an_unanswered_state_after_the_timeout(lockstep):
    rig = lockstep
    for tick in range(1, 4):
        answered_at = time.monotonic()  # state 3 is published after its answer
        rig.send(3.0)
        assert rig.spin_until(lambda tick=tick: rig.stamps[-1] == tick * TICK_NS)
    count = len(rig.stamps)
    assert rig.spin_until(lambda: len(rig.stamps) > count, timeout=2.0)
    assert time.monotonic() - answered_at >= LOCKSTEP_RESEND_TIMEOUT
    assert rig.stamps[-1] == 3 * TICK_NS and rig.plant.tick_count == 3
    rig.send(3.0)  # answering the re-published state goes on
    assert rig.spin_until(lambda: rig.stamps[-1] == 4 * TICK_NS)
