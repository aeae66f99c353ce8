"""``ros2 run pneu_plant plant``: the simulated rig, a stand-in for the valve driver and the
position and pressure transducers. It follows the driver contract (``pneu_contract.contract``)
exactly as a physical driver must, and adds what only an emulator can have.

A managed (lifecycle) node: ``configure`` builds the model from the parameters, ``activate``
starts the ticking, ``deactivate`` holds it with the valve centred, ``cleanup`` drops the model.
With ``autostart`` (the default) it configures and activates itself, so ``ros2 run`` alone gives
a running rig.

While active it publishes every 1 ms tick the piston's JointState and both chambers'
FluidPressure (one stamp: the plant's time, 0 at start, monotonic) and takes valve commands,
both as raw CDR from the contract's templates (``pneu_contract.cdr``): no message objects in the
loop (a command of another layout is deserialized, and the gate judges it).

Clock modes (parameter ``clock_mode``, fixed at start):

* ``realtime``: a 1 kHz loop on absolute wall-clock deadlines; it catches up on missed
  deadlines, publishing every tick it runs (up to ``MAX_CATCH_UP_TICKS``; a longer stall is
  skipped, warned and counted; a composed controller answers each before the next), and holds
  the latest valid command. The contract's fail-safe applies: no valid command for
  ``watchdog_timeout`` -> valve centred (each caught-up tick: as the watchdog was at its time).
* ``lockstep``: a tick runs only when a valid command answering the last published state has
  come; publishes ``/clock``; as fast as the round trip allows and deterministic. A state left
  unanswered for ``LOCKSTEP_RESEND_TIMEOUT`` is published again. A recorder that acknowledges
  what it holds (``recorder/recorded``) keeps the plant at most ``record_window`` ahead of it
  (``RecorderWindow``): a lockstep record loses nothing, whatever the load.

The loop (``run``): a ``StreamLoop`` takes the commands without an executor pass each and
waits for them until the next deadline (once the state is answered it sleeps until then);
services, parameters and the 1 Hz /diagnostics are polled every ``StreamLoop.POLL_INTERVAL``.
``realtime_priority`` > 0 runs every thread of the process under SCHED_FIFO at that priority
and ``cpu`` pins it to a core, where the system permits (else one log line says why not; see
``apply_scheduling``).

/diagnostics, besides the contract's keys, reports the loop's quality over each period
(``LoopQuality``: states published, answered, answered before the next tick, the tick period
error, the longest garbage-collection pause, CPU time per tick, ticks skipped).

Emulator-only extras: the physics parameters (the trial's factors among them) and ``~/reset``
(std_srvs/Trigger): piston at rest at x = 0, chambers at their initial pressures, valve centred;
the reset state is published with a stamp of its own, which the reply names (``stamp_ns=N``), and
commands answering earlier states are ignored from then on.
"""

from __future__ import annotations

import dataclasses
import time

from builtin_interfaces.msg import Time
from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from pneu_contract import cdr, contract, messages
from pneu_contract.contract import CommandGate
from pneu_contract.parameters import valve_params, valve_range
from pneu_plant.loop_quality import (
    LIFECYCLE_LABELS,
    LoopQuality,
    StatePublishers,
    verdict_warning,
)
from pneu_plant.model import PARAMETER_SPECS, TICK, Plant, PlantParams, validate
from pneu_plant.recorder_window import RecorderWindow
from pneu_runtime.loop import StreamLoop
from pneu_runtime.params import Param, check_changes, declare, rejected
from pneu_runtime.program import POLL_PERIOD, NodeProgram, settle_memory, stop_requested
from pneu_runtime.scheduling import apply_scheduling, scheduling_params

CLOCK_MODES = ('realtime', 'lockstep')
MAX_CATCH_UP_TICKS = 200  # a stall longer than this (200 ms) is skipped, not replayed
# Lockstep: a state unanswered for LOCKSTEP_RESEND_TIMEOUT is published again (a controller
# started late or restarted, or a best-effort sample lost); a round trip takes about 1 ms.
LOCKSTEP_RESEND_TIMEOUT = 0.05  # [s]
TICK_NS = int(round(TICK * 1e9))
# Realtime: the wait for commands ends this long before a deadline, and a plain sleep (precise:
# init sets a 1 ns timer slack) covers the rest; waking from the wait set itself costs
# about 100 us more than that (its set-up, the wake-up, the readiness checks).
WAKE_EARLY = 150e-6  # [s]
DIAG_SKIPPED = 'skipped ticks'
DIAG_INTERIM = 'interim'  # a status published at once (a trip), not at the end of a period
PAPER_VALVE = contract.PAPER_VALVE


def _physics_param(name: str, default) -> Param:
    """The ROS parameter of one PlantParams field, from its ParameterSpec."""
    spec = PARAMETER_SPECS[name]
    if spec.choices:  # a choice between models (e.g. the initial chamber state)
        return Param(name, default, spec.description, choices=tuple(spec.choices))
    return Param(name, int(default) if spec.integer else float(default), spec.description,
                 spec.low, spec.high, unit=spec.unit)


def node_params() -> list[Param]:
    """The plant node's parameters: every PlantParams field, then the node's own."""
    defaults = dataclasses.asdict(PlantParams.default())
    return [_physics_param(name, value) for name, value in defaults.items()] + [
        Param('clock_mode', 'realtime', 'Clock mode', choices=CLOCK_MODES, read_only=True),
        Param('watchdog_timeout', contract.DEFAULT_WATCHDOG_TIMEOUT,
              'Realtime: centre the valve when no valid command came for this long',
              0.002, 10.0, unit='s'),
        Param('record_window', 0.1, 'Lockstep: run at most this far ahead of what the recorder '
              'acknowledged (recorder/recorded)', 0.002, 10.0, unit='s', read_only=True),
        Param('record_timeout', 1.0, 'Lockstep: a recorder that acknowledged nothing new for '
              'this long is no longer waited for', 0.01, 600.0, unit='s', read_only=True),
        *valve_params('Coil voltage of the emulated valve'),
        Param('autostart', True, 'Configure and activate at start (else wait for a lifecycle '
              'manager)', read_only=True),
        *scheduling_params(),
    ]


PROGRAM = NodeProgram(
    executable='pneu_plant plant', node_name='plant',
    summary=__doc__.split('\n\n')[0].replace('``', ''),
    params=node_params(),
    examples=('ros2 run pneu_plant plant --ros-args -p clock_mode:=lockstep -p bore:=0.05',
              'ros2 run pneu_plant plant --ros-args --params-file '
              'src/pneu_plant/config/default.yaml'))


class PlantNode(LifecycleNode):
    """The simulated servo-pneumatic rig (a managed node)."""

    def __init__(self):
        super().__init__('plant')
        self.params_table = PROGRAM.params
        values = declare(self, self.params_table)
        physics = {f.name: values[f.name] for f in dataclasses.fields(PlantParams)}
        self.model_params = PlantParams(**physics)  # ValueError: a start-up error
        self.clock_mode = values['clock_mode']
        self.scheduling = (values['realtime_priority'], values['cpu'])
        self.valve = valve_range(values)
        self.gate = CommandGate(self.valve, values['watchdog_timeout'])
        self.window = RecorderWindow(int(round(values['record_window'] * 1e9)),
                                     values['record_timeout'])
        self.held_for_recorder = False  # lockstep: answered, the tick waits for the recorder
        self.recorder_checked = 0.0  # [s] monotonic, when the recorder's presence was checked
        self.plant = None  # built by configure
        self.state = None
        self.tick_count = 0  # plant time = tick_count * 1 ms, never reset
        self.reset_ns = 0  # stamp of the state the last reset (or re-configure) published
        self.active = False
        self.voltage = self.valve.centre  # [V] on the valve in the latest tick
        self.last_verdict = contract.VALID  # of the latest command: a burst warns once
        self.answered = True
        self.wall_start = None  # realtime: wall time of plant time 0 of the current run
        self.trips = 0  # watchdog trips while active
        self.skipped_ticks = 0  # realtime: ticks of a stall skipped, not simulated
        self.resends = 0  # lockstep: unanswered states published again
        self.published_wall = time.monotonic()
        self.quality = LoopQuality()  # the loop's quality since the last diagnostics
        self.last_tick_wall = None  # [s] monotonic, of the latest realtime tick
        self.last_answered_ns = -1
        # Load the compiled kernel now, not in the first tick (a 0.3 s stall of the clock).
        Plant(self.model_params).step(Plant(self.model_params).initial_state(), 2.5)
        self.add_on_set_parameters_callback(self.parameters_callback)

        self.streams = StatePublishers(self, clock=self.clock_mode == 'lockstep')
        self.diagnostics_publisher = self.create_publisher(
            messages.DiagnosticArray, messages.DIAGNOSTICS_TOPIC, 10)
        self.command_subscription = self.create_subscription(
            JointState, messages.COMMAND_TOPIC, self.command_callback, messages.SENSOR_QOS,
            raw=True)
        self.recorded_subscription = self.create_subscription(
            Time, messages.RECORDED_TOPIC, self.recorded_callback, messages.RECORDED_QOS)
        self.create_service(Trigger, '~/reset', self.reset_callback)
        self.create_timer(contract.DIAGNOSTICS_PERIOD, self.diagnostics_callback)
        if values['autostart']:
            self.trigger_configure()
            self.trigger_activate()
        self.get_logger().info(
            f'plant up: {self.clock_mode} clock, d = {self.model_params.bore * 1e3:g} mm, '
            f'Ps = {self.model_params.supply_pressure / 1e6:g} MPa, '
            f'm = {self.model_params.load_mass:g} kg, valve {self.valve.minimum:g}-'
            f'{self.valve.maximum:g} V (centre {self.valve.centre:g} V)')

    # -- lifecycle ----------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.plant = Plant(self.model_params)
        self.state = self.plant.initial_state()
        self.centre_valve()
        if self.gate.newest_ns is not None:  # configured again: a new state, a new stamp
            self.new_stamp()
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        # A full garbage collection now, while the plant is held, not in the loop: what the
        # services and parameter changes between trials left would otherwise be scanned by an
        # automatic full pass in the middle of a trial (measured: 39 ms, 39 ticks late).
        settle_memory()
        self.quality.gc_pauses.longest(reset=True)  # that collection stopped no tick
        self.active = True
        self.wall_start = None  # the wall clock restarts from here: a hold is not a stall
        self.last_tick_wall = None
        self.centre_valve()
        self.publish_state()  # the state the loop goes on from
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        self.held_for_recorder = False
        self.centre_valve()  # a held driver centres the valve
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.plant = None
        self.state = None
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        self.centre_valve()
        return TransitionCallbackReturn.SUCCESS

    def centre_valve(self):
        """Valve centred, watchdog restarted: time the loop did not run is not time without
        commands (configure, a hold, a reset)."""
        self.gate.restart(time.monotonic())
        self.voltage = self.valve.centre

    def lifecycle_label(self) -> str:
        return LIFECYCLE_LABELS.get(self._state_machine.current_state[0], 'transitioning')

    # -- parameters ---------------------------------------------------------------------------
    def parameters_callback(self, parameters) -> SetParametersResult:
        """Validate a change as a whole; apply it at once or reject all of it with a reason."""
        problems = check_changes(self.params_table, parameters)
        values = dataclasses.asdict(self.model_params)
        watchdog_timeout = self.gate.watchdog_timeout
        for parameter in parameters:
            if parameter.name in values:
                values[parameter.name] = parameter.value
            elif parameter.name == 'watchdog_timeout':
                watchdog_timeout = parameter.value
        if not problems:
            problems = validate(values)
        if problems:
            return rejected(problems)
        self.model_params = PlantParams(**values)
        if self.plant is not None:
            self.plant = Plant(self.model_params)
        self.gate.set_watchdog_timeout(watchdog_timeout)
        return rejected([])

    # -- services -----------------------------------------------------------------------------
    def reset_callback(self, request, response):
        if self.plant is None:
            response.success = False
            response.message = 'not configured: configure the plant first'
            return response
        self.state = self.plant.initial_state()
        self.centre_valve()
        self.held_for_recorder = False
        self.quality.latencies_ns.clear()
        self.new_stamp()
        response.success = True
        response.message = contract.reset_reply(self.reset_ns)
        if self.active:
            self.publish_state()
        return response

    def new_stamp(self):
        """Plant time only moves forward, and a reset state gets a stamp of its own, so a late
        answer to a state before the reset cannot pass for an answer to this one."""
        self.tick_count += 1
        self.reset_ns = self.tick_count * TICK_NS

    # -- commands -----------------------------------------------------------------------------
    def command_callback(self, data: bytes):
        answered_ns, voltage, has_valve = cdr.command_values(data)
        if answered_ns < self.reset_ns:
            return  # answers a state from before the last reset: it must not drive this one
        now = time.monotonic()
        verdict = self.gate.accept(now, answered_ns, voltage, has_valve)
        self.log_verdict(verdict, voltage, answered_ns)
        if verdict in contract.INVALID:
            return
        now_ns = self.tick_count * TICK_NS
        if answered_ns > self.last_answered_ns:  # the first answer to this state
            self.last_answered_ns = answered_ns
            self.quality.answer(answered_ns == now_ns)
        if self.clock_mode == 'realtime':
            # Plant time at receipt (the wall clock since plant time 0, not the last tick's
            # stamp: a 1 ms resolution would hide the loop's latency) minus the answered stamp.
            if self.wall_start is not None:
                self.quality.latency(int((now - self.wall_start) * 1e9) - answered_ns)
            return
        if answered_ns == now_ns and not self.answered and self.active:
            self.answered = True
            self.voltage = self.gate.held
            self.held_for_recorder = True
            self.tick_when_recorded()

    # -- the recorder window (lockstep) -------------------------------------------------------
    def recorded_callback(self, message: Time):
        self.window.acknowledged(messages.stamp_to_ns(message))
        self.tick_when_recorded()

    def tick_when_recorded(self):
        """Lockstep: run the answered tick once the recorder window lets it."""
        if not self.held_for_recorder:
            return
        now = time.monotonic()
        allowed = self.window.allows((self.tick_count + 1) * TICK_NS, now)
        if not allowed and now - self.recorder_checked > 0.1:
            self.recorder_checked = now  # a recorder that left the graph is not waited for
            if self.recorded_subscription.get_publisher_count() == 0:
                self.window.recorder_gone()
                allowed = True
        if not allowed:
            return
        timeouts = self.window.timeouts
        self.held_for_recorder = False
        self.advance(self.voltage)
        self.publish_state()
        if self.window.timeouts > timeouts:
            self.get_logger().warn(
                f'the recorder acknowledged nothing for {self.window.timeout:g} s (last: t = '
                f'{self.window.acked_ns * 1e-9:.3f} s): going on without it')

    def log_verdict(self, verdict: str, voltage: float, answered_ns: int):
        """One warning per burst of refused or clamped commands (and at most one a second)."""
        previous, self.last_verdict = self.last_verdict, verdict
        if verdict != previous and verdict != contract.VALID:
            self.get_logger().warn(verdict_warning(verdict, voltage, answered_ns, self.valve),
                                   throttle_duration_sec=1.0)

    # -- ticking ------------------------------------------------------------------------------
    def advance(self, voltage: float):
        self.state = self.plant.step(self.state, self.valve.convert(voltage, PAPER_VALVE))
        self.tick_count += 1
        self.quality.ticks += 1

    def publish_state(self):
        stamp_ns = self.tick_count * TICK_NS
        self.gate.published(stamp_ns)
        self.quality.publish(stamp_ns)
        y = self.state.tolist()  # Python floats: one conversion, not one per entry
        self.streams.publish(stamp_ns, y[0], y[1], y[2], y[3], self.plant.pneumatic_force(y))
        self.answered = False
        self.published_wall = time.monotonic()

    def realtime_step(self, now: float, after_tick=lambda: None) -> float:
        """Run the ticks due at wall time ``now`` [s], calling ``after_tick`` after each publish
        (a composed controller answers there); return the next deadline [s]."""
        if not self.active:
            return now + POLL_PERIOD
        if self.wall_start is None:  # start, or released after a hold: neither is a stall
            self.wall_start = now - self.tick_count * TICK
        due = int((now - self.wall_start) / TICK) - self.tick_count
        if due > MAX_CATCH_UP_TICKS:
            self.get_logger().warn(f'{due} ticks behind the wall clock: skipping '
                                   f'{due - 1} ticks of simulated time')
            self.skipped_ticks += due - 1
            self.wall_start = now - (self.tick_count + 1) * TICK
            due = 1
        for _ in range(max(due, 0)):
            deadline = self.wall_start + (self.tick_count + 1) * TICK
            self.apply_valve(min(deadline, now))
            self.advance(self.voltage)
            self.publish_state()
            after_tick()
            tick_wall = time.monotonic()
            if self.last_tick_wall is not None:
                self.quality.errors_ns.append(int((tick_wall - self.last_tick_wall - TICK) * 1e9))
            self.last_tick_wall = tick_wall
        return self.wall_start + (self.tick_count + 1) * TICK

    def apply_valve(self, now: float):
        """The valve for the tick due at ``now`` [s]: held, or centred by the watchdog (logged,
        counted and published on /diagnostics at once when it trips)."""
        was_tripped = self.gate.tripped
        self.voltage = self.gate.output(now)
        if self.gate.tripped and not was_tripped:
            self.trips += 1
            self.get_logger().error(f'{self.gate.trip_reason()}: valve centred (fail-safe)')
            self.publish_diagnostics(end_period=False)
        elif was_tripped and not self.gate.tripped:
            self.get_logger().info('valid valve commands are back')

    def resend_unanswered(self):
        """Lockstep: publish the state again once it waited LOCKSTEP_RESEND_TIMEOUT."""
        waited = time.monotonic() - self.published_wall
        if self.active and not self.answered and waited >= LOCKSTEP_RESEND_TIMEOUT:
            self.resends += 1
            self.get_logger().warn(f'waiting for a valid valve command answering t = '
                                   f'{self.tick_count * TICK:.3f} s; re-publishing the state',
                                   throttle_duration_sec=5.0)
            self.publish_state()

    # -- diagnostics --------------------------------------------------------------------------
    def diagnostics_callback(self):
        self.publish_diagnostics(end_period=True)

    def publish_diagnostics(self, end_period: bool):
        """The status over the period since the last 1 Hz status; ``end_period`` starts a new
        one (a status published at once, on a watchdog trip, does not)."""
        quality = self.quality
        elapsed = max(time.monotonic() - quality.start, 1e-9)
        counts = self.gate.take_counts() if end_period else dict(self.gate.counts)
        level, summary, values = contract.driver_status(
            self.gate, counts, self.active, quality.ticks / elapsed, self.trips,
            quality.period_latencies_ns)
        values.update({'lifecycle state': self.lifecycle_label(), 'clock mode': self.clock_mode,
                       'plant time [s]': self.tick_count * TICK,
                       'valve voltage [V]': self.voltage, DIAG_SKIPPED: self.skipped_ticks,
                       **quality.values(end_period)})
        if self.clock_mode == 'lockstep':
            values['re-published states'] = self.resends
            values[contract.DIAG_RECORD_HOLDS] = self.window.holds
            values[contract.DIAG_RECORD_TIMEOUTS] = self.window.timeouts
        if not end_period:  # the period's counts so far: the next status counts them again
            values[DIAG_INTERIM] = 'yes'
        if summary in ('running', 'inactive'):
            summary = 'ticking' if self.active else self.lifecycle_label()
        self.diagnostics_publisher.publish(messages.diagnostics_message(
            self.get_clock().now().to_msg(), 'pneu_plant: valve driver', 'plant emulator',
            level, summary, values))
        if end_period:
            quality.start_period()


def latency_summary(node: PlantNode) -> str:
    """The run's summary (logged at exit): the loop latency or the lockstep counts."""
    if node.clock_mode == 'lockstep':
        return (f'lockstep: {node.tick_count} ticks, {node.resends} unanswered states '
                f're-published, held {node.window.holds} times for the recorder, '
                f'{node.window.timeouts} times gone on without it')
    latency = node.quality.latency_text()
    if not latency:
        return 'realtime: no commands answered'
    return f'realtime: {latency}; {node.trips} watchdog trips, {node.skipped_ticks} ticks skipped'


def direct_streams(node: PlantNode) -> list:
    """The subscriptions its loop takes directly (list of Subscription): the commands, and in
    lockstep the recorder's acknowledgements (in real time none come)."""
    lockstep = node.clock_mode == 'lockstep'
    return [node.command_subscription, *([node.recorded_subscription] if lockstep else [])]


def make_loop(node: PlantNode) -> StreamLoop:
    return StreamLoop(node, direct_streams(node))  # the rest is polled


def run(node: PlantNode, loop: StreamLoop | None = None) -> int:
    """Spin the node (realtime: ticks on absolute deadlines); ``loop``: one that also serves
    nodes composed with the plant (default ``make_loop(node)``)."""
    apply_scheduling(node, *node.scheduling)
    loop = loop or make_loop(node)
    try:
        deadline = time.monotonic()
        while not stop_requested():
            deadline = spin_once(node, loop, deadline)
    finally:
        loop.close()
        node.get_logger().info(latency_summary(node))
    return 0


def spin_once(node: PlantNode, loop: StreamLoop, deadline: float,
              timeout: float = POLL_PERIOD) -> float:
    """One pass of the loop: in realtime the ticks due once ``deadline`` (time.monotonic) [s]
    has come, else the commands and callbacks until then; in lockstep the commands and
    callbacks (and a state re-published if it waited too long). Waits at most ``timeout``
    [s]; returns the next deadline."""
    if node.clock_mode == 'lockstep':
        loop.spin_once(min(timeout, LOCKSTEP_RESEND_TIMEOUT / 5))
        loop.take_local()  # a controller composed with the plant: its answer is there
        node.tick_when_recorded()
        node.resend_unanswered()
        return deadline
    now = time.monotonic()
    # Once a valid command answered the state published last, nothing more is waited for
    # before the next tick: a plain sleep costs a fraction of a wait set's pass.
    answered = node.active and node.last_answered_ns == node.tick_count * TICK_NS
    if now >= deadline - WAKE_EARLY or answered:
        if now < deadline:
            time.sleep(deadline - now)
        # A composed controller answers each tick at once; the rest waits for the ticks due.
        deadline = node.realtime_step(time.monotonic(), loop.take_local)
        loop.poll_when_due()
        if time.monotonic() < deadline:
            return deadline
        # Still behind: one pass anyway, or a loop that cannot keep up would read no command
        # (its own watchdog would trip) and answer no service.
    loop.spin_once(max(0.0, min(deadline - WAKE_EARLY - time.monotonic(), timeout)))
    return deadline


def main(args=None):
    return PROGRAM.main(PlantNode, args, run)


if __name__ == '__main__':
    raise SystemExit(main())
