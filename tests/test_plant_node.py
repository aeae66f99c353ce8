"""The plant node over real topics, in-process. Realtime mode: catch-up on missed deadlines, the
watchdog's fail-safe, what happens to NaN and out-of-range commands, reset. Lockstep mode: one
tick per answered state, one stamp for the three state messages and /clock.

The stalls are made on purpose (the test stops spinning for a while), so every check is a bound
the node must meet however loaded the machine is, never a measured rate.
"""

import math
import time

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, JointState
from std_srvs.srv import SetBool, Trigger

from pneu_plant import messages
from pneu_plant.plant_node import LOCKSTEP_RESEND_TIMEOUT, MAX_CATCH_UP_TICKS, TICK_NS, PlantNode

pytestmark = pytest.mark.graph


class Rig:
    """A realtime plant node and a probe that plays the controller, on one executor."""

    def __init__(self):
        self.plant = PlantNode()
        self.probe = rclpy.create_node('plant_probe')
        self.stamps, self.positions, self.forces = [], [], []
        self.probe.create_subscription(JointState, messages.STATE_TOPIC, self.state_callback,
                                       messages.STREAM_QOS)
        self.command = self.probe.create_publisher(JointState, messages.COMMAND_TOPIC,
                                                   messages.STREAM_QOS)
        self.reset = self.probe.create_client(Trigger, 'plant/reset')
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.plant)
        self.executor.add_node(self.probe)
        assert self.spin_until(lambda: self.command.get_subscription_count() > 0
                               and self.stamps)

    def state_callback(self, message):
        stamp, position, _, force = messages.joint_state_values(message)
        self.stamps.append(stamp)
        self.positions.append(position)
        self.forces.append(force)

    def spin_until(self, condition, timeout=5.0):
        deadline = time.monotonic() + timeout
        while not condition() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.005)
        return condition()

    def spin_for(self, seconds):
        self.spin_until(lambda: False, timeout=seconds)

    def send(self, voltage):
        self.command.publish(messages.command_message(self.stamps[-1], voltage))

    def drive(self, voltage, seconds, until=lambda: True, timeout=5.0):
        """Answer the latest state with ``voltage`` about every millisecond for ``seconds``,
        and on until ``until()`` holds (at most ``timeout``); return ``until()``."""
        start = time.monotonic()
        while time.monotonic() - start < timeout:
            self.send(voltage)
            self.executor.spin_once(timeout_sec=0.001)
            if time.monotonic() - start >= seconds and until():
                break
        return until()

    def close(self):
        self.executor.shutdown()
        self.plant.destroy_node()
        self.probe.destroy_node()


def make_rig(clock_mode):
    rclpy.init(args=['--ros-args', '-p', f'clock_mode:={clock_mode}',
                     '-p', 'watchdog_timeout:=0.05'])
    rig = Rig()
    yield rig
    rig.close()
    rclpy.shutdown()


@pytest.fixture()
def rig():
    yield from make_rig('realtime')


@pytest.fixture()
def lockstep():
    yield from make_rig('lockstep')


def assert_consecutive(stamps):
    """Plant time advances exactly one tick per published state: no gap, never backwards (a
    state published again after a hold or a reset has the stamp it had)."""
    steps = {b - a for a, b in zip(stamps, stamps[1:], strict=False)}
    assert steps <= {0, TICK_NS} and TICK_NS in steps, f'stamp steps seen: {sorted(steps)[:5]} ns'


def test_a_missed_deadline_is_caught_up(rig):
    rig.spin_for(0.05)
    before = rig.plant.tick_count
    stall_start = time.monotonic()
    time.sleep(0.1)  # nothing runs: 100 deadlines pass
    due = int((time.monotonic() - stall_start) / 1e-3)
    assert rig.spin_until(lambda: rig.plant.tick_count > before)
    # One late timer callback runs every tick that is due, not just one.
    assert rig.plant.tick_count - before >= due - 1
    rig.spin_for(0.05)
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
    assert 'ticks behind the wall clock' in capfd.readouterr().err


def test_watchdog_centres_the_valve_and_recovers(rig, capfd):
    assert rig.plant.voltage == 2.5  # no command yet: centred
    assert rig.drive(4.0, 0.3, lambda: rig.plant.voltage == 4.0
                     and not rig.plant.watchdog_tripped and rig.positions[-1] > 0.0)
    # (the command, held between ticks, moves the piston)
    assert rig.spin_until(lambda: rig.plant.watchdog_tripped, timeout=2.0)
    assert rig.plant.voltage == 2.5
    assert 'valve centred (fail-safe)' in capfd.readouterr().err
    assert rig.drive(3.0, 0.05, lambda: rig.plant.voltage == 3.0
                     and not rig.plant.watchdog_tripped)
    assert 'valve commands are back' in capfd.readouterr().err
    # Latency is measured from the stamp each command answers.
    assert 'commands' in rig.plant.latency_summary()


@pytest.mark.parametrize('command, held', [
    pytest.param(math.nan, 3.0, id='nan-ignored'),
    pytest.param(math.inf, 3.0, id='inf-ignored'),
    pytest.param(7.0, 5.0, id='high-clamped'),
    pytest.param(-1.0, 0.0, id='low-clamped'),
])
def test_bad_commands_never_reach_the_physics(rig, capfd, command, held):
    assert rig.drive(3.0, 0.05, lambda: rig.plant.voltage == 3.0)
    capfd.readouterr()
    for _ in range(20):  # a burst of bad commands gives one warning, not twenty
        rig.send(command)
    assert rig.spin_until(lambda: rig.plant.voltage == held, timeout=2.0)
    # Commands are taken in order: once this one is in, so is every bad one before it. (A NaN
    # reaching the physics would raise out of the plant's tick, here in spin_once.)
    rig.send(3.3)
    assert rig.spin_until(lambda: rig.plant.voltage == 3.3, timeout=5.0)
    assert all(math.isfinite(x) for x in rig.positions)
    warning = 'non-finite' if not math.isfinite(command) else 'clamped'
    assert capfd.readouterr().err.count(warning) == 1


def test_reset_puts_the_piston_back_and_time_goes_on(rig):
    assert rig.drive(4.5, 0.3, lambda: rig.positions[-1] > 0.0)
    stale_ns = rig.stamps[-1]
    assert rig.reset.wait_for_service(timeout_sec=5.0)
    future = rig.reset.call_async(Trigger.Request())
    assert rig.spin_until(future.done)
    reset_ns = int(future.result().message.split('=')[1])
    # A late answer to a state from before the reset must not drive the reset piston.
    rig.command.publish(messages.command_message(stale_ns, 4.5))
    assert rig.spin_until(lambda: rig.stamps[-1] > reset_ns + 20 * TICK_NS)
    index = rig.stamps.index(reset_ns)  # the reset state is published with its own stamp
    assert rig.positions[index] == 0.0
    assert rig.plant.voltage == 2.5 and max(rig.positions[index:]) == 0.0
    assert_consecutive(rig.stamps)


def test_lockstep_ticks_once_per_answer_with_one_stamp_everywhere(lockstep):
    rig = lockstep
    pressures, clocks = ({}, {}), []
    for i, topic in enumerate(messages.PRESSURE_TOPICS):
        rig.probe.create_subscription(
            FluidPressure, topic,
            lambda m, i=i: pressures[i].__setitem__(*messages.pressure_value(m)),
            messages.STREAM_QOS)
    rig.probe.create_subscription(Clock, messages.CLOCK_TOPIC,
                                  lambda m: clocks.append(messages.stamp_to_ns(m.clock)), 10)
    # Unanswered, the plant does not tick; after LOCKSTEP_RESEND_TIMEOUT it publishes the same
    # state again (for a controller that came late).
    rig.spin_for(3 * LOCKSTEP_RESEND_TIMEOUT)
    assert rig.plant.tick_count == 0 and set(rig.stamps) == {0} and len(rig.stamps) >= 2
    # A command answering another stamp is not an answer.
    rig.command.publish(messages.command_message(TICK_NS, 4.0))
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
    assert 'lockstep: 50 ticks' in rig.plant.latency_summary()


def test_a_hold_is_neither_a_stall_nor_a_dead_controller(rig, capfd):
    assert rig.drive(3.0, 0.05, lambda: rig.plant.voltage == 3.0)
    hold = rig.probe.create_client(SetBool, 'plant/enable')
    assert hold.wait_for_service(timeout_sec=5.0)

    def enable(value):
        future = hold.call_async(SetBool.Request(data=value))
        assert rig.spin_until(future.done)

    enable(False)
    held_at = rig.plant.tick_count
    rig.spin_for(3.0 * MAX_CATCH_UP_TICKS * 1e-3)  # held longer than any catch-up
    assert rig.plant.tick_count == held_at
    enable(True)
    assert rig.drive(3.0, 0.1, lambda: rig.plant.tick_count > held_at + 20)
    log = capfd.readouterr().err
    assert 'ticks behind' not in log and 'fail-safe' not in log
    assert rig.plant.voltage == 3.0
    assert_consecutive(rig.stamps)  # the release re-publishes the held state, then goes on

