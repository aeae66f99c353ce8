"""The two rigs an experiment runs on, as strategy objects: the plant emulator and a physical
rig whose valve driver follows the contract. The node asks its rig how to connect, prepare a
trial, and judge and analyse its records; it never asks which rig it has.

* ``EmulatorRig``: per trial, deactivate the plant (a lifecycle transition; the valve is
  centred), set its factors (one atomic parameter change, rejected as a whole if invalid), reset
  plant and controller (the controller's reply must show the trial's setpoint), open the window
  at the reset state's stamp, activate; after the window, hold the plant again.
* ``PhysicalRig``: no plant services or parameters. Before each trial whose factors differ from
  the previous one, log the settings the operator must make and wait for ``~/continue``
  (std_srvs/Trigger; ``operator_prompt:=false`` goes on at once); home the piston (setpoint 0,
  until it rests within ``home_tolerance``), then open the window and step to the setpoint.

Both judge the readings' units (``pneu_contract.plausibility``) against the cylinder's stroke
and the trial's supply (``limits``): the emulator's vented reset state is also a rest reading;
a physical rig's latest readings are checked before it homes the piston (its chambers are never
vented with the valve centred between trials: the controller holds the piston at home).
"""

from __future__ import annotations

import math
import time
from itertools import islice
from pathlib import Path

import numpy as np
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import FluidPressure
from std_srvs.srv import Trigger

from pneu_contract import cdr, contract, messages, plausibility
from pneu_contract.parameters import valve_range
from pneu_experiment.judge import Rules
from pneu_experiment.peers import PlantClient
from pneu_experiment.recorder import COMMAND, PRESSURES, STATE
from pneu_experiment.trial_record import LoopLimits, RecordRules
from pneu_runtime.program import POLL_PERIOD

DISCOVERY_SETTLE = 0.5  # [s] for the recorder's subscriptions to match before the plant ticks
HOME_REST = 0.3  # [s] the piston must stay within home_tolerance this long to count as at rest
TAIL_WAIT = 1.0  # [s] after the last state, for the other streams' last messages
PROBE = 0.1  # [s] of readings a physical rig's plausibility is judged on before each trial


def volts(valve) -> str:
    return f'{valve.minimum:g}/{valve.centre:g}/{valve.maximum:g} V'


def decode_state(data: bytes) -> tuple:
    """(stamp [ns], position [m], velocity [m/s], force [N]) of a serialized JointState."""
    return cdr.state_values(data)


def decode_pressure(data: bytes) -> tuple:
    """(stamp [ns], pressure [Pa]) of a serialized FluidPressure (the plant's layout at fixed
    offsets, any other deserialized)."""
    values = cdr.PRESSURE.read(data)
    if values is not None:
        return values
    return messages.pressure_value(deserialize_message(data, FluidPressure))


def supply_of(trial) -> float | None:
    """The trial's supply pressure [Pa gauge] from its design's factors (None: not a factor)."""
    for factor in trial.design.factors:
        if factor.parameter == 'supply_pressure':
            return trial.factors[factor.name] * factor.to_si
    return None


def _all_seen(record, stamp_ns: int, unseen: dict) -> bool:
    """Whether each topic of ``unseen`` holds a message stamped ``stamp_ns`` [ns]; the topics
    that do leave ``unseen``, the others keep how many messages they hold (all checked)."""
    for topic, checked in list(unseen.items()):
        messages = record.messages.get(topic, [])
        # Newest first: the last tick's message is among the last ones received.
        if any(s == stamp_ns for _, s, _ in islice(reversed(messages), len(messages) - checked)):
            del unseen[topic]
        else:
            unseen[topic] = len(messages)
    return not unseen


class EmulatorRig:
    """The plant emulator: its lifecycle, reset and parameters are the experiment's to use."""

    name = 'emulator'

    def __init__(self, node, settings: dict):
        self.node, self.settings = node, settings
        self.plant = PlantClient(node, node.peers, settings['plant_node'])
        self.clock_mode = None  # 'lockstep' or 'realtime', the plant's
        self.node_settings = {}  # the plant node's parameters that define the experiment
        self.stroke = None  # [m] the plant's

    @property
    def driver_label(self) -> str:
        return self.plant.name

    def connect(self, recorder) -> None:
        """Subscribe while the plant is held: matching the recorder's subscriptions stalls a
        publishing plant (measured: once 0.33 s, skipped ticks of a realtime plant)."""
        physics, self.node_settings = self.plant.read()
        self.clock_mode = self.node_settings['clock_mode']
        self.stroke = physics['stroke']
        self._physics = physics
        self.plant.hold(True)
        recorder.start(acknowledge=self.clock_mode == 'lockstep')
        self.node.peers.spin_for(DISCOVERY_SETTLE)
        self.plant.hold(False)  # (a plant left held by an earlier run publishes nothing)

    def base(self, valve):
        """The plant's parameters (the base each trial sets its factors on); ValueError when
        its valve range is not the controller's."""
        from pneu_plant.params import PlantParams  # the emulator only: a physical rig has none

        plant_valve = valve_range(self.node_settings)
        if plant_valve != valve:
            raise ValueError(f"the plant's valve range {volts(plant_valve)} and the "
                             f"controller's {volts(valve)} differ: give both the same "
                             'valve_min/centre/max_voltage')
        return PlantParams(**self._physics)

    def check_stroke(self, controller_stroke: float) -> None:
        if self.stroke != controller_stroke:
            raise ValueError(f"the plant's stroke ({self.stroke:g} m) and the controller's "
                             f"({controller_stroke:g} m) differ: set the controller's stroke "
                             "parameter to the cylinder's")

    def rules(self, offered) -> Rules:
        return Rules(grid=True, answered_grid=self.clock_mode == 'lockstep',
                     loop_checked=self.clock_mode == 'realtime',
                     limits=_limits(self.settings), record=_record_rules(self.settings),
                     vented_start=self._physics.get('initial_state') == 'vented')

    def limits(self, trial) -> plausibility.Limits:
        """The plant's stroke, the trial's supply and the plant's atmosphere."""
        params = trial.params
        return plausibility.Limits(params.stroke, params.supply_pressure,
                                   params.atmospheric_pressure)

    def grid_topics(self) -> tuple:
        """The streams whose every tick the record holds (and, in lockstep, acknowledges)."""
        return (STATE, *PRESSURES) + ((COMMAND,) if self.clock_mode == 'lockstep' else ())

    def prepare(self, trial) -> int | str:
        """Set the trial up; the window's first stamp [ns], or why the trial failed."""
        self.plant.hold(True)
        reason = self.plant.set_factors([f.parameter for f in trial.design.factors],
                                        trial.params)
        if reason is not None:
            return f'plant rejected the factors: {reason}'
        start_ns = self.plant.reset()
        self.node.controller.confirm_setpoint(trial.setpoint)
        return start_ns

    def start(self, trial) -> None:
        self.plant.hold(False)

    def tail(self, record, last_ns: int) -> None:
        """The pressures of the last tick (and in lockstep the command answering it) follow
        the last state."""
        # Topic -> how many of its messages are known not to be the last tick's: each check
        # looks only at what came since the one before (a record only grows).
        unseen = {t: 0 for t in self.grid_topics() if t != STATE}
        deadline = time.monotonic() + TAIL_WAIT
        while time.monotonic() < deadline and not _all_seen(record, last_ns, unseen):
            self.node.peers.spin_once(0.01)

    def after(self, lost=None) -> None:
        """Hold the plant after the window (a dead plant cannot be held)."""
        if lost is not None and lost.who == 'driver':
            return
        try:
            self.plant.hold(True)
        except Exception as error:  # noqa: BLE001 (a failure here must not hide the trial's)
            self.node.get_logger().warn(f'could not hold the plant after the trial: {error}')

    def waits_for_diagnostics(self) -> bool:
        return self.clock_mode == 'realtime'

    def definition(self, base, factors) -> dict | None:
        """The plant's parameters that define the experiment: all but the trials' factors."""
        plant = base.to_ros_parameters()
        set_by_trials = {f.parameter for f in factors}
        return {**{k: v for k, v in plant.items() if k not in set_by_trials},
                **self.node_settings}

    def analysis_arguments(self, results: Path) -> list[str]:
        return ['--plant-params', str(results / 'plant_params.yaml')]

    def confirmation_factors(self, factors: dict, design) -> dict:
        return factors


class PhysicalRig:
    """A physical rig: a valve driver that follows the contract, an operator who sets the
    factors."""

    name = 'physical'
    clock_mode = None

    def __init__(self, node, settings: dict):
        self.node, self.settings = node, settings
        self.proceed = False  # the operator called ~/continue
        self.previous_factors = None
        node.create_service(Trigger, '~/continue', self.continue_callback)

    driver_label = 'the driver'

    def continue_callback(self, request, response):
        self.proceed = True
        response.success = True
        response.message = 'going on'
        return response

    def connect(self, recorder) -> None:
        recorder.start(acknowledge=False)

    def base(self, valve):
        return None

    def check_stroke(self, controller_stroke: float) -> None:
        """The controller's stroke is the cylinder's: nothing to compare it with."""

    def rules(self, offered) -> Rules:
        published = tuple(t for t in contract.OPTIONAL_STREAMS if offered.get(t))
        return Rules(grid=False, answered_grid=False, loop_checked=True,
                     limits=_limits(self.settings), record=_record_rules(self.settings),
                     optional_streams=published)

    def grid_topics(self) -> tuple:
        return ()

    def limits(self, trial) -> plausibility.Limits:
        """The controller's stroke (the cylinder's) and the supply the design sets."""
        return plausibility.Limits(self.node.stroke, supply_of(trial))

    def prepare(self, trial) -> int | str:
        self.operator_settings(trial)
        problem = self.implausible(trial)
        if problem is None:
            problem = self.home()
            if problem is not None:  # a homing that failed on readings in the wrong units says so
                problem = self.implausible(trial) or problem
        return self.node.recorder.latest_state[0] if problem is None else problem

    def implausible(self, trial) -> str | None:
        """The plausibility rules on the latest ``PROBE`` of states and pressures."""
        recorder = self.node.recorder
        record = recorder.open(recorder.latest_state[0], PROBE)
        try:
            self.node.peers.spin_for(PROBE)
        finally:
            recorder.close()
        try:
            states = sorted(decode_state(data) for _, _, data in record.messages.get(STATE, []))
            pressures = [np.array([decode_pressure(data)[1] for _, _, data in
                                   record.messages.get(topic, [])]) for topic in PRESSURES]
        except ValueError as error:  # a state without the piston's position, ...
            return str(error)
        problems = plausibility.stream_problems(
            self.limits(trial), [s[0] for s in states], [s[1] for s in states],
            [s[2] for s in states], [p if p.size else None for p in pressures])
        return '; '.join(problems) or None

    def start(self, trial) -> None:
        self.node.controller.send_setpoint(trial.setpoint)
        self.node.controller.confirm_setpoint(trial.setpoint)  # a refused step is no not_settled

    def tail(self, record, last_ns: int) -> None:
        """A physical driver has no grid to complete."""

    def after(self, lost=None) -> None:
        """The driver's own fail-safe holds the valve."""

    def waits_for_diagnostics(self) -> bool:
        return True

    def definition(self, base, factors) -> None:
        return None

    def analysis_arguments(self, results: Path) -> list[str]:
        return []

    def confirmation_factors(self, factors: dict, design) -> dict:
        """An operator fits one of the rig's cylinders, not a 43.7 mm one: the bore snaps to
        the nearest of the design's levels (the prediction is made at what is run)."""
        factors = dict(factors)
        for factor in design.factors:
            if factor.parameter == 'bore':
                levels = (factor.low, factor.centre, factor.high)
                factors[factor.name] = min(levels, key=lambda v: abs(v - factors[factor.name]))
        return factors

    def operator_settings(self, trial) -> None:
        """Ask the operator for the trial's settings (when they change) and wait for
        ~/continue."""
        if trial.factors == self.previous_factors:
            return
        instruction = ', '.join(_setting_words(f, trial.factors[f.name])
                                for f in trial.design.factors)
        service = self.node.resolve_service_name('~/continue')
        self.previous_factors = trial.factors
        if not self.settings['operator_prompt']:
            self.node.get_logger().info(f'operator: {instruction} (operator_prompt is off: '
                                        'going on)')
            return
        self.node.get_logger().warn(f'operator: {instruction}; then call {service} '
                                    '(std_srvs/srv/Trigger)')
        self.proceed = False
        reminded = time.monotonic()
        while not self.proceed:
            self.node.peers.spin_once(POLL_PERIOD)
            if time.monotonic() - reminded > 30.0:
                self.node.get_logger().info(f'still waiting for {service}: {instruction}')
                reminded = time.monotonic()

    def home(self) -> str | None:
        """Setpoint 0 until the piston rests within home_tolerance; the failure reason if
        not."""
        node = self.node
        tolerance, timeout = self.settings['home_tolerance'], self.settings['home_timeout']
        node.controller.send_setpoint(0.0)
        node.controller.confirm_setpoint(0.0)
        node.restart_peer_clocks()
        start = time.monotonic()
        inside_since = None
        position = math.nan
        while time.monotonic() - start < timeout:
            node.peers.spin_once(0.01)
            node.check_peers_alive(None)
            position = decode_state(node.recorder.latest_state[1])[1]
            if abs(position) > tolerance:
                inside_since = None
            elif inside_since is None:
                inside_since = time.monotonic()
            elif time.monotonic() - inside_since >= HOME_REST:
                return None
        return (f'homing: the piston did not rest within {tolerance * 1e3:g} mm of x = 0 in '
                f'{timeout:g} s (last at {position * 1e3:.2f} mm)')


def _setting_words(factor, value) -> str:
    if factor.parameter == 'load_mass':
        return f'set the load to {value:g} {factor.unit}'
    if factor.parameter == 'supply_pressure':
        return f'set the supply to {value:g} {factor.unit}'
    if factor.parameter == 'bore':
        return f'fit the {value * factor.to_si * 1e3:g} mm cylinder'
    return f'set {factor.name} to {value:g} {factor.unit}'


def _limits(settings: dict) -> LoopLimits:
    return LoopLimits(settings['min_answered'], settings['max_latency_p99'],
                      settings['max_skipped'], settings['max_watchdog_trips'])


def _record_rules(settings: dict) -> RecordRules:
    return RecordRules(rate_tolerance=settings['rate_tolerance'], max_gap=settings['max_gap'])


RIGS = {'emulator': EmulatorRig, 'physical': PhysicalRig}
