"""``ros2 run pneu_experiment experiment``: runs a design on the rig and records it.

Two rigs (parameter ``rig``):

* ``emulator`` (the default): the plant node. Per trial: deactivate the plant (a lifecycle
  transition; the valve is centred), set its factors (one atomic parameter change, rejected as a
  whole if invalid), reset plant and controller (the controller's reply must show the trial's
  setpoint), activate, record ``duration`` of plant time from the reset state, deactivate.
* ``physical``: a real valve driver that follows the driver contract; no plant services or
  parameters are used. Before each trial whose factors differ from the previous one, the
  experiment logs the settings the operator must make and waits for ``~/continue``
  (std_srvs/Trigger; ``operator_prompt:=false`` goes on at once). It homes the piston (setpoint
  0, until it rests within ``home_tolerance``), then steps to the setpoint and records
  ``duration`` of the driver's clock. The factors recorded are the ones the design asked for.

The trial's messages are kept in memory as received and written to ``mcap/trial_NN.mcap`` after
the trial (nothing is written in the loop). Then the record is judged (``trial_record``): on the
emulator's 1 ms grid every tick must be present (in lockstep also answered), a physical rig's
state rate must stay within ``rate_tolerance`` with no gap above ``max_gap``; an incomplete record
is run again up to ``RECORDING_RETRIES`` times, then marked failed. A realtime or physical trial
whose loop broke its limits (answered fraction, p99 latency, skipped samples, watchdog trips) is
marked ``failed: loop ...``. The metrics come from the recorded arrays (the functions the batch
path and the MCAP replay use) and the row goes to ``trials.csv`` at once.

A driver that stops publishing, or a controller that stops answering, for ``stall_timeout`` in a
trial fails that trial, naming the node; the run then goes on once the peer is back, or stops
within ``peer_timeout`` with exit status 3. A results folder holds one experiment
(``experiment.yaml``): a rerun resumes it (completed trials are skipped, failed ones run again)
only if its definition is the same. After the last trial the analysis runs, and with
``confirm:=true`` the desirability optimum is run as one more trial and compared with its
prediction.

Exit status: 0 all trials done, 2 bad parameters or design (or a results folder holding another
experiment), 3 a peer was lost, 4 done with failed trials, 5 the analysis failed, 130
interrupted.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from lifecycle_msgs.msg import State as LifecycleState
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from pneu_analysis.design import DEFAULT_DURATION, DEFAULT_SETPOINT, KINDS, load_design
from pneu_analysis.metrics import step_metrics
from pneu_analysis.trials import TrialsWriter, trial_status
from pneu_contract import contract, messages
from pneu_contract.parameters import valve_range
from pneu_experiment import provenance
from pneu_experiment.trial_record import (
    LoopLimits,
    RecordRules,
    TrialRecord,
    answer_quality,
    grid_problems,
    loop_problems,
    rate_problems,
    stream_quality,
)
from pneu_recording import recording
from pneu_runtime.loop import StreamLoop
from pneu_runtime.params import Param, StartupError, declare
from pneu_runtime.program import POLL_PERIOD, NodeProgram, stop_requested, stop_signals_interrupt
from pneu_runtime.status import ExitStatus

RIGS = ('emulator', 'physical')
# What of the controller and the plant node defines an experiment (besides the physics).
CONTROLLER_DEFINITION = ('error_gain', 'derivative_gain', 'fis_file', 'stroke',
                         'valve_min_voltage', 'valve_centre_voltage', 'valve_max_voltage')
PLANT_NODE_DEFINITION = ('clock_mode', 'watchdog_timeout', 'valve_min_voltage',
                         'valve_centre_voltage', 'valve_max_voltage')
STATE, COMMAND, SETPOINT = messages.STATE_TOPIC, messages.COMMAND_TOPIC, messages.SETPOINT_TOPIC
PRESSURES = messages.PRESSURE_TOPICS
TOPICS = {  # topic -> (message class, type name)
    STATE: (JointState, 'sensor_msgs/msg/JointState'),
    PRESSURES[0]: (FluidPressure, 'sensor_msgs/msg/FluidPressure'),
    PRESSURES[1]: (FluidPressure, 'sensor_msgs/msg/FluidPressure'),
    COMMAND: (JointState, 'sensor_msgs/msg/JointState'),
    SETPOINT: (Float64, 'std_msgs/msg/Float64'),
}
PERIOD_NS = contract.NOMINAL_PERIOD_NS
RECORDING_RETRIES = 2
TAIL_WAIT = 1.0  # [s] after the last state, for the other streams' last messages
DISCOVERY_SETTLE = 0.5  # [s] for the recorder's subscriptions to match before the plant ticks
RETRY_ASK = 2.0  # [s] a lost controller's unanswered reset is asked again after this
HOME_REST = 0.3  # [s] the piston must stay within home_tolerance this long to count as at rest
EXIT_PEER_LOST, EXIT_FAILED_TRIALS, EXIT_ANALYSIS_FAILED = 3, 4, 5

# The run reads its parameters once, at start: every one is fixed then (read-only).
PARAMS = tuple(dataclasses.replace(param, read_only=True) for param in (
    Param('rig', 'emulator', 'The rig: the plant emulator (its lifecycle, reset and parameters '
          'are used) or a physical rig (an operator makes the settings)', choices=RIGS),
    Param('design', 'full_factorial', f'Design kind {list(KINDS)} or a CSV file of runs in '
          'actual units (columns trial, m, Ps, d)'),
    Param('results_dir', 'results', 'Folder for trials.csv, mcap/, experiment.yaml and the '
          'analysis'),
    Param('duration', DEFAULT_DURATION, 'Time recorded per trial (driver clock)', 0.01, 600.0,
          unit='s'),
    Param('setpoint', DEFAULT_SETPOINT, 'Step target from x = 0; must lie within the stroke',
          0.0, 5.0, unit='m'),
    Param('peer_timeout', 5.0, 'Longest wait for a peer to appear, to answer a request, or to '
          'come back after it was lost', 0.1, 600.0, unit='s'),
    Param('stall_timeout', 0.5, 'In a trial, a driver silent or a controller not answering for '
          'this long fails the trial', 0.01, 60.0, unit='s'),
    Param('plant_node', 'plant', 'Emulator: name of the plant node (lifecycle, reset, '
          'parameters)'),
    Param('controller_node', 'controller', 'Name of the controller node (its reset service)'),
    Param('operator_prompt', True, 'Physical rig: after each change of the settings, wait for a '
          'call of experiment/continue'),
    Param('home_tolerance', 0.001, 'Physical rig: homing ends when the piston rests this close '
          'to x = 0', 1e-5, 0.05, unit='m'),
    Param('home_timeout', 30.0, 'Physical rig: longest time for homing', 0.1, 600.0, unit='s'),
    Param('min_answered', LoopLimits.min_answered, 'Loop limit (realtime, physical): fraction '
          'of states answered by a command', 0.0, 1.0),
    Param('max_latency_p99', LoopLimits.max_latency_p99, 'Loop limit: p99 of the answer '
          'latency', 1e-4, 10.0, unit='s'),
    Param('max_skipped', LoopLimits.max_skipped, 'Loop limit: fraction of samples missing from '
          'the state stream', 0.0, 1.0),
    Param('max_watchdog_trips', LoopLimits.max_watchdog_trips, 'Loop limit: watchdog trips of '
          'the driver in one trial', 0, 1_000_000),
    Param('rate_tolerance', RecordRules.rate_tolerance, 'Physical rig: a complete record keeps '
          'the state rate within this fraction of 1 kHz', 0.0, 1.0),
    Param('max_gap', RecordRules.max_gap, 'Physical rig: a complete record has no interval '
          'between states longer than this', 1e-3, 10.0, unit='s'),
    Param('analyze', True, 'Run the analysis into results_dir after the last trial'),
    Param('confirm', False, 'After the analysis, run the desirability optimum as one more trial '
          'and compare it with its prediction'),
))
PROGRAM = NodeProgram(
    executable='pneu_experiment experiment', node_name='experiment',
    summary='Runs a design on the rig (plant and controller must be running), records every '
            'trial to MCAP, writes trials.csv and analyses it.\n'
            'Exit status: 0 done, 2 bad parameters, 3 a peer was lost, 4 done with failed '
            'trials, 5 the analysis failed, 130 interrupted.',
    params=PARAMS, interrupted_status=ExitStatus.INTERRUPTED,
    examples=('ros2 run pneu_experiment experiment --ros-args -p results_dir:=results/run1',
              'ros2 run pneu_experiment experiment --ros-args -p design:=box_behnken '
              '-p duration:=4.0 -p results_dir:=results/bb',
              'ros2 run pneu_experiment experiment --ros-args -p rig:=physical '
              '-p results_dir:=results/lab'))


class RecordingGapError(RuntimeError):
    """A trial's record misses samples."""


class PeerError(RuntimeError):
    """A node of the graph did not answer in time: the run stops."""


class PeerLostError(RuntimeError):
    """A peer stopped in the middle of a trial: the trial fails, the run may go on."""

    def __init__(self, who: str, reason: str):
        super().__init__(reason)
        self.who = who


class ExperimentNode(Node):
    """Sequences the trials of a design on the rig and records them."""

    def __init__(self):
        super().__init__('experiment')
        self.settings = declare(self, PARAMS)
        value = self.settings
        self.rig = value['rig']
        self.design = load_design(value['design'])
        self.results = Path(value['results_dir'])
        self.duration = value['duration']
        self.setpoint = value['setpoint']
        self.limits = LoopLimits(value['min_answered'], value['max_latency_p99'],
                                 value['max_skipped'], value['max_watchdog_trips'])
        self.rules = RecordRules(rate_tolerance=value['rate_tolerance'],
                                 max_gap=value['max_gap'])
        plant, controller = value['plant_node'], value['controller_node']
        self.plant_name, self.controller_name = plant, controller
        self.controller_reset_client = self.create_client(Trigger, f'{controller}/reset')
        self.controller_parameters = AsyncParameterClient(self, controller)
        if self.rig == 'emulator':
            self.change_state_client = self.create_client(ChangeState, f'{plant}/change_state')
            self.get_state_client = self.create_client(GetState, f'{plant}/get_state')
            self.reset_client = self.create_client(Trigger, f'{plant}/reset')
            self.plant_parameters = AsyncParameterClient(self, plant)
        else:
            self.create_service(Trigger, '~/continue', self.continue_callback)
        self.proceed = False  # physical: the operator called ~/continue
        self.setpoint_publisher = self.create_publisher(Float64, SETPOINT,
                                                        messages.SETPOINT_QOS)
        # Best effort: it hears reliable and best-effort drivers alike.
        self.create_subscription(messages.DiagnosticArray, messages.DIAGNOSTICS_TOPIC,
                                 self.diagnostics_callback, messages.SENSOR_QOS)
        self.driver_trips = math.nan  # the driver's watchdog trips, from /diagnostics
        self.diagnostics_wall = None  # [s] when the last diagnostics with the trips came
        self.driver_latencies = []  # (p50, p99) [ms] the driver reported during the trial
        self.resolved = {topic: self.resolve_topic_name(topic) for topic in TOPICS}
        self.offered = {}  # topic -> offered QoS profiles seen when the recording started
        self.record = None
        self.latest_state = None  # (stamp_ns, CDR bytes) of the newest state
        self.last_state_wall = self.last_new_state_wall = None  # [s] monotonic
        self.latest_answered_ns = -1  # the newest state stamp a command answered
        self.clock_mode = None  # emulator: 'lockstep' or 'realtime'; physical: None
        self.stroke = None  # [m] the controller's (and on the emulator also the plant's)
        self.plant_stroke = None
        self.plant_node_settings = {}
        self.previous_factors = None
        self.valve = contract.PAPER_VALVE  # the controller's, read at the start of the run
        self.answers_from_ns = 0  # answers are expected for states from this stamp on
        self.progress_label = ''
        self.window_started = None
        # The 1 kHz streams are taken without an executor pass (StreamLoop).
        self.loop = StreamLoop(self)
        self.get_logger().info(f'experiment up: {self.rig} rig, {len(self.design.runs)} runs, '
                               f'results in {self.results}')

    # -- parameters and services --------------------------------------------------------------
    def continue_callback(self, request, response):
        self.proceed = True
        response.success = True
        response.message = 'going on'
        return response

    def diagnostics_callback(self, message):
        for _, _, _, values in messages.diagnostics_values(message):
            if contract.DIAG_TRIPS in values:
                try:
                    self.driver_trips = int(values[contract.DIAG_TRIPS])
                except ValueError:
                    continue
                self.diagnostics_wall = time.monotonic()
            if self.record is not None and contract.DIAG_LATENCY_P99 in values:
                try:  # the driver's own loop latency [ms] over its last period
                    self.driver_latencies.append((float(values[contract.DIAG_LATENCY_P50]),
                                                  float(values[contract.DIAG_LATENCY_P99])))
                except (KeyError, ValueError):
                    pass

    # -- recording ----------------------------------------------------------------------------
    def start_recording(self) -> None:
        """Subscribe to every stream with the QoS its publishers offer (as rosbag2 adapts).

        The loop takes their messages directly (``StreamLoop``), a few microseconds a
        message, where an executor pass per message costs 150-250 us and falls behind four
        1 kHz streams on two loaded cores.
        """
        if self.offered:
            return
        for topic, (message_type, _) in TOPICS.items():
            self.offered[topic] = [info.qos_profile for info in
                                   self.get_publishers_info_by_topic(self.resolved[topic])]
            if topic == SETPOINT:  # the experiment's own: written per trial as it was sent
                continue
            self.loop.add_stream(self.create_subscription(
                message_type, topic, self._recorder_for(topic),
                messages.recording_qos(self.offered[topic]), raw=True))

    def _recorder_for(self, topic: str):
        def record_callback(data: bytes, info):
            self.record_message(topic, data, info.get('received_timestamp') or time.time_ns())

        return record_callback

    def record_message(self, topic: str, data: bytes, receive_ns: int) -> None:
        stamp_ns = recording.cdr_header_stamp(data)
        if topic == STATE:
            now = time.monotonic()
            self.last_state_wall = now
            if self.latest_state is None or stamp_ns != self.latest_state[0]:
                self.last_new_state_wall = now
            self.latest_state = (stamp_ns, data)
        elif topic == COMMAND:
            self.latest_answered_ns = max(self.latest_answered_ns, stamp_ns)
        if self.record is not None:
            self.record.add(topic, receive_ns, stamp_ns, data)

    def destroy_node(self):
        self.loop.close()
        super().destroy_node()

    # -- talking to the peers -----------------------------------------------------------------
    def _spin_once(self, timeout: float) -> None:
        """Wait at most ``timeout`` [s] for anything of the node: take the streams' messages,
        run services, parameters and diagnostics."""
        if stop_requested():
            raise KeyboardInterrupt
        self.loop.spin_once(timeout)

    def _spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self._spin_once(max(deadline - time.monotonic(), 0.0))

    def _wait(self, future, what: str):
        deadline = time.monotonic() + self.settings['peer_timeout']
        while not future.done() and time.monotonic() < deadline:
            self._spin_once(POLL_PERIOD)
        if not future.done():
            raise PeerError(f'no reply to {what} within {self.settings["peer_timeout"]:g} s: is '
                            'the node running?')
        return future.result()

    def _wait_until(self, ready, what: str, timeout: float | None = None) -> None:
        timeout = self.settings['peer_timeout'] if timeout is None else timeout
        deadline = time.monotonic() + timeout
        while not ready():
            if time.monotonic() > deadline:
                raise PeerError(f'{what} not available after {timeout:g} s')
            self._spin_once(POLL_PERIOD)

    def _call(self, client, request, what: str):
        self._wait_until(client.service_is_ready, f'service {client.srv_name} ({what})')
        return self._wait(client.call_async(request), what)

    def read_parameters(self, client, node: str, names) -> dict:
        self._wait_until(client.services_are_ready, f'the parameter services of node {node!r}')
        reply = self._wait(client.get_parameters(list(names)), f'reading the parameters of '
                                                               f'{node!r}')
        return {n: parameter_value_to_python(v) for n, v in zip(names, reply.values,
                                                                 strict=True)}

    def publishers_of(self, topic: str) -> list[str]:
        return sorted(info.node_name for info in
                      self.get_publishers_info_by_topic(self.resolved[topic]))

    def wait_for_graph(self) -> None:
        """The driver's state stream and the controller must be there before the first trial."""
        driver = (f'the plant {self.plant_name!r} (a node publishing {self.resolved[STATE]})'
                  if self.rig == 'emulator' else f'a driver publishing {self.resolved[STATE]}')
        self._wait_until(lambda: self.publishers_of(STATE), driver)
        if self.rig == 'emulator':
            # Held while the recorder's subscriptions are matched: matching them stalls a
            # publishing plant (measured: once 0.33 s, skipped ticks of a realtime plant).
            self.hold_plant(True)
            self.start_recording()
            self._spin_for(DISCOVERY_SETTLE)
            self.hold_plant(False)  # (a plant left held by an earlier run publishes nothing)
        else:
            self.start_recording()
        self._wait_until(lambda: self.latest_state is not None,
                         f'a first state on {self.resolved[STATE]} from {driver}')
        self._wait_until(self.controller_reset_client.service_is_ready,
                         f'controller {self.controller_name!r} (service '
                         f'{self.controller_reset_client.srv_name})')
        # One diagnostics message gives the driver's watchdog count before the first trial.
        deadline = time.monotonic() + 2.0 * contract.DIAGNOSTICS_PERIOD + 0.5
        while math.isnan(self.driver_trips) and time.monotonic() < deadline:
            self._spin_once(POLL_PERIOD)
        if math.isnan(self.driver_trips):
            self.get_logger().warn(f'no {messages.DIAGNOSTICS_TOPIC} from the driver: its '
                                   'watchdog trips are not counted')

    # -- emulator -----------------------------------------------------------------------------
    def plant_transition(self, transition: int, label: str) -> None:
        reply = self._call(self.change_state_client, ChangeState.Request(
            transition=Transition(id=transition)), f'{label} the plant')
        if not reply.success:
            raise PeerError(f'the plant refused to {label.rstrip("ing")}e')

    def plant_state(self) -> int:
        return self._call(self.get_state_client, GetState.Request(),
                          'reading the plant\'s lifecycle state').current_state.id

    def hold_plant(self, hold: bool) -> None:
        """Deactivate (hold, valve centred) or activate the plant; configure it if needed."""
        state = self.plant_state()
        if state == LifecycleState.PRIMARY_STATE_UNCONFIGURED:
            self.plant_transition(Transition.TRANSITION_CONFIGURE, 'configuring')
            state = LifecycleState.PRIMARY_STATE_INACTIVE
        if hold and state == LifecycleState.PRIMARY_STATE_ACTIVE:
            self.plant_transition(Transition.TRANSITION_DEACTIVATE, 'deactivating')
        elif not hold and state == LifecycleState.PRIMARY_STATE_INACTIVE:
            self.plant_transition(Transition.TRANSITION_ACTIVATE, 'activating')

    def plant_base(self):
        """The plant's parameters now (the base each trial sets its factors on); notes its
        clock mode, watchdog and stroke, and refuses a valve range other than the
        controller's (ValueError)."""
        from pneu_plant.params import PlantParams  # the emulator only: a physical rig has none

        names = list(PlantParams.__dataclass_fields__)
        values = self.read_parameters(self.plant_parameters, self.plant_name,
                                      [*names, *PLANT_NODE_DEFINITION])
        self.plant_node_settings = {name: values.pop(name) for name in PLANT_NODE_DEFINITION}
        self.clock_mode = self.plant_node_settings['clock_mode']
        plant_valve = valve_range(self.plant_node_settings)
        if plant_valve != self.valve:
            raise ValueError(f"the plant's valve range {_volts(plant_valve)} and the "
                             f"controller's {_volts(self.valve)} differ: give both the same "
                             'valve_min/centre/max_voltage')
        base = PlantParams(**values)
        self.plant_stroke = base.stroke
        return base

    def set_factors(self, params) -> str | None:
        """Set the trial's plant parameters atomically; return the rejection reason, if any."""
        changes = [Parameter(f.parameter, value=float(getattr(params, f.parameter)))
                   for f in self.design.factors]
        result = self._wait(self.plant_parameters.set_parameters_atomically(changes),
                            'setting the plant parameters')
        return None if result.result.successful else result.result.reason

    def reset_plant(self) -> int:
        """Reset the plant; return the stamp of its reset state."""
        reply = self._call(self.reset_client, Trigger.Request(), 'resetting the plant')
        match = re.search(r'stamp_ns=(\d+)', reply.message)
        if not reply.success or match is None:
            raise PeerError(f'plant reset failed: {reply.message!r}')
        return int(match.group(1))

    def confirm_setpoint(self, setpoint: float) -> None:
        """Reset the controller until it reports ``setpoint`` (it may come after the reply)."""
        wanted = f'setpoint={setpoint!r}'
        deadline = time.monotonic() + self.settings['peer_timeout']
        while True:
            answer = self._call(self.controller_reset_client, Trigger.Request(),
                                'resetting the controller')
            if answer.message == wanted:
                return
            if time.monotonic() > deadline:
                raise PeerError(f'the controller reports {answer.message!r}, not {wanted}: see '
                                'its log')
            self.setpoint_publisher.publish(messages.setpoint_message(setpoint))
            self._spin_once(0.05)

    # -- physical rig -------------------------------------------------------------------------
    def operator_settings(self, factors: dict) -> None:
        """Ask the operator for the trial's settings (when they change) and wait for
        ~/continue."""
        if factors == self.previous_factors:
            return
        words = []
        for factor in self.design.factors:
            value = factors[factor.name]
            if factor.parameter == 'load_mass':
                words.append(f'set the load to {value:g} {factor.unit}')
            elif factor.parameter == 'supply_pressure':
                words.append(f'set the supply to {value:g} {factor.unit}')
            elif factor.parameter == 'bore':
                words.append(f'fit the {value * factor.to_si * 1e3:g} mm cylinder')
            else:
                words.append(f'set {factor.name} to {value:g} {factor.unit}')
        service = self.resolve_service_name('~/continue')
        instruction = ', '.join(words)
        if not self.settings['operator_prompt']:
            self.get_logger().info(f'operator: {instruction} (operator_prompt is off: going on)')
            self.previous_factors = factors
            return
        self.get_logger().warn(f'operator: {instruction}; then call {service} '
                               '(std_srvs/srv/Trigger)')
        self.proceed = False
        reminded = time.monotonic()
        while not self.proceed:
            self._spin_once(POLL_PERIOD)
            if time.monotonic() - reminded > 30.0:
                self.get_logger().info(f'still waiting for {service}: {instruction}')
                reminded = time.monotonic()
        self.previous_factors = factors

    def latest_position(self) -> tuple[int, float]:
        stamp_ns, data = self.latest_state
        _, position, _, _ = messages.joint_state_values(deserialize_message(data, JointState))
        return stamp_ns, position

    def home(self) -> str | None:
        """Setpoint 0 until the piston rests within home_tolerance; the failure reason if
        not."""
        tolerance, timeout = self.settings['home_tolerance'], self.settings['home_timeout']
        self.setpoint_publisher.publish(messages.setpoint_message(0.0))
        self.confirm_setpoint(0.0)
        self.restart_peer_clocks()
        start = time.monotonic()
        inside_since = None
        position = math.nan
        while time.monotonic() - start < timeout:
            self._spin_once(0.01)
            self.check_peers_alive(None)
            _, position = self.latest_position()
            if abs(position) <= tolerance:
                inside_since = inside_since or time.monotonic()
                if time.monotonic() - inside_since >= HOME_REST:
                    return None
            else:
                inside_since = None
        return (f'homing: the piston did not rest within {tolerance * 1e3:g} mm of x = 0 in '
                f'{timeout:g} s (last at {position * 1e3:.2f} mm)')

    # -- the experiment -----------------------------------------------------------------------
    def run(self) -> int:
        """Run every trial not yet done; return the process exit status."""
        try:
            self.wait_for_graph()
            controller = self.read_parameters(
                self.controller_parameters, self.controller_name, CONTROLLER_DEFINITION)
            self.valve = valve_range(controller)
            self.stroke = controller['stroke']
            base = self.plant_base() if self.rig == 'emulator' else None
            self.check_setpoint()
            trial_params = self.design.all_plant_params(base) if base is not None else None
            # The fuzzy system by its content: '' and the packaged file's path are one system.
            controller['fis_sha256'] = _fis_digest(controller.pop('fis_file'))
            self.open_results(controller, base)
        except PeerError as error:
            self.get_logger().error(f'experiment cannot start: {error}')
            return EXIT_PEER_LOST
        except ValueError as error:  # settings that do not fit: the peers', the design's, ...
            raise StartupError(str(error)) from None
        try:
            writer = TrialsWriter(self.results / 'trials.csv',
                                  [f.name for f in self.design.factors])
        except ValueError as error:  # a trials.csv that cannot be read or extended
            raise StartupError(str(error)) from None
        try:
            if base is not None:
                _write_ros_parameters(self.results / 'plant_params.yaml',
                                      base.to_ros_parameters())
            status = self.run_trials(writer, trial_params)
        finally:
            writer.close()
        if status in (0, EXIT_FAILED_TRIALS) and self.settings['analyze']:
            analysed = self.analyse()
            if analysed == 0 and self.settings['confirm']:
                analysed = self.confirm(base)
            status = status or analysed
        return status

    def open_results(self, controller: dict, base) -> None:
        """Check the results folder's experiment against this one (``provenance.open_run``:
        DefinitionMismatchError, a ValueError, when it holds another)."""
        plant = None if base is None else base.to_ros_parameters()
        # The factors are the design's; the rest of the plant defines the experiment.
        set_by_trials = {f.parameter for f in self.design.factors}
        fixed = None if plant is None else {
            **{k: v for k, v in plant.items() if k not in set_by_trials},
            **self.plant_node_settings}
        provenance.open_run(self.results, provenance.definition(
            self.design, self.setpoint, self.duration, self.rig, controller, fixed),
            has_trials=_has_rows(self.results / 'trials.csv'))

    def check_setpoint(self) -> None:
        """The setpoint against the controller's stroke (and on the emulator the plant's,
        which must be the same)."""
        if self.rig == 'emulator' and self.plant_stroke != self.stroke:
            raise ValueError(f"the plant's stroke ({self.plant_stroke:g} m) and the "
                             f"controller's ({self.stroke:g} m) differ: set the controller's "
                             "stroke parameter to the cylinder's")
        if not 0.0 < self.setpoint <= self.stroke:
            rig = 'plant' if self.rig == 'emulator' else 'cylinder'
            raise ValueError(f'setpoint = {self.setpoint!r} m must lie in (0, {self.stroke:g}] '
                             f"m: the {rig}'s stroke is {self.stroke:g} m and a step starts at "
                             'x = 0')

    def run_trials(self, writer: TrialsWriter, trial_params) -> int:
        done = writer.done_trials()
        writer.drop_failed()
        todo = [i for i in range(len(self.design.runs))
                if int(self.design.runs['trial'].iloc[i]) not in done]
        for trial in sorted(done):
            self.get_logger().info(f'trial {trial}: already recorded, skipped')
        started, failed = time.monotonic(), []
        for count, index in enumerate(todo, start=1):
            trial = int(self.design.runs['trial'].iloc[index])
            self.progress_label = (f'trial {trial} ({count}/{len(todo)}; '
                                   f'{_factors_text(self.design, index)})')
            try:
                row = self.run_complete_trial(index, trial, trial_params)
            except PeerLostError as lost:
                row = {'trial': trial, **self.design.factor_values(index),
                       'status': f'failed: {lost}'}
                writer.append(row)
                self.get_logger().error(f'trial {trial}: {row["status"]}')
                failed.append(trial)
                if not self.wait_for_peer(lost.who):
                    return EXIT_PEER_LOST
                continue
            except PeerError as error:
                self.get_logger().error(f'experiment stopped: {error}. Completed trials are in '
                                        f'{writer.path}; run again to resume.')
                return EXIT_PEER_LOST
            writer.append(row)
            if row['status'].startswith('failed'):
                failed.append(trial)
            elapsed = time.monotonic() - started
            eta = elapsed / count * (len(todo) - count)
            _clear_live_line()
            self.get_logger().info(f'{self.progress_label}: {_outcome(row)}; elapsed '
                                   f'{_duration(elapsed)}, ETA {_duration(eta)}')
        if failed:
            self.get_logger().warn(f'failed trials {failed} are in {writer.path}; run again to '
                                   'retry them')
            return EXIT_FAILED_TRIALS
        return 0

    def wait_for_peer(self, who: str) -> bool:
        """After a peer was lost: True once it answers again (within peer_timeout). The graph
        keeps a killed node's endpoints until their lease expires, so only an answer counts:
        a reply of the controller's reset service, or a new state from the driver."""
        timeout = self.settings['peer_timeout']
        self.get_logger().warn(f'waiting up to {timeout:g} s for the {who} to come back')
        deadline = time.monotonic() + timeout
        states_before = self.last_state_wall
        client = self.controller_reset_client
        pending, sent = None, 0.0
        while time.monotonic() < deadline:
            self._spin_once(POLL_PERIOD)
            if who == 'driver' and self.last_state_wall != states_before:
                return True
            if who != 'controller':
                continue
            if pending is not None and pending.done():
                return True
            # A request can go to the dead controller, whose endpoints stay in the graph until
            # their lease ends: unanswered after RETRY_ASK, it is asked again.
            if pending is not None and time.monotonic() - sent > RETRY_ASK:
                client.remove_pending_request(pending)
                pending = None
            if pending is None and client.service_is_ready():
                pending, sent = client.call_async(Trigger.Request()), time.monotonic()
        if pending is not None:
            client.remove_pending_request(pending)
        self.get_logger().error(f'experiment stopped: the {who} did not come back within '
                                f'{timeout:g} s. Completed trials are kept; run again to '
                                'resume.')
        return False

    def run_complete_trial(self, index: int, trial: int, trial_params,
                           path: Path | None = None) -> dict:
        """``run_trial`` until its record is complete, at most ``RECORDING_RETRIES`` more times."""
        for attempt in range(RECORDING_RETRIES + 1):
            try:
                return self.run_trial(index, trial, trial_params, path)
            except RecordingGapError as gap:
                reason = str(gap)
                again = attempt < RECORDING_RETRIES
                self.get_logger().warn(f'trial {trial}: {reason}; '
                                       + ('running it again' if again else 'giving up'))
        return {'trial': trial, **self.design.factor_values(index), 'status': f'failed: {reason}'}

    def run_trial(self, index: int, trial: int, trial_params, path: Path | None = None) -> dict:
        """One trial: prepare the rig, record the window, judge and keep the record."""
        factors = self.design.factor_values(index)
        row = {'trial': trial, **factors}
        path = path or self.results / 'mcap' / f'trial_{trial:02d}.mcap'
        if self.rig == 'emulator':
            self.hold_plant(True)
            reason = self.set_factors(trial_params[index])
            if reason is not None:
                return {**row, 'status': f'failed: plant rejected the factors: {reason}'}
            start_ns = self.reset_plant()
            self.confirm_setpoint(self.setpoint)
            self.open_window(start_ns)
            self.hold_plant(False)
        else:
            self.operator_settings(factors)
            problem = self.home()
            if problem is not None:
                return {**row, 'status': f'failed: {problem}'}
            self.open_window(self.latest_state[0])
            self.setpoint_publisher.publish(messages.setpoint_message(self.setpoint))
            self.confirm_setpoint(self.setpoint)  # a refused step must not pass as not_settled
        trips_before = self.driver_trips
        self.get_logger().info(f'{self.progress_label}: recording {self.duration:g} s')
        try:
            self.record_window()
        except PeerLostError as lost:
            if self.rig == 'emulator' and lost.who != 'driver':  # a dead plant cannot be held
                self._hold_quietly()
            raise
        if self.rig == 'emulator':
            self._hold_quietly()
        if self.rig == 'physical' or self.clock_mode == 'realtime':
            self.await_diagnostics()
        record, self.record = self.record, None
        result = self.judge(record, row, trips_before)
        self.write_mcap(path, record, {**factors, 'trial': trial}, result)
        if result.get('_gap'):
            raise RecordingGapError(result['_gap'])
        return {k: v for k, v in result.items() if not k.startswith('_')}

    def await_diagnostics(self) -> None:
        """Wait (up to two diagnostics periods) for the driver's diagnostics sent after the
        window ended: a trip in the trial's last second is counted in this trial."""
        window_end = time.monotonic()
        deadline = window_end + 2.0 * contract.DIAGNOSTICS_PERIOD + 0.2
        while (self.diagnostics_wall is not None and self.diagnostics_wall < window_end
               and time.monotonic() < deadline):
            self._spin_once(0.01)

    def _hold_quietly(self) -> None:
        try:
            self.hold_plant(True)
        except PeerError as error:
            self.get_logger().warn(f'could not hold the plant after the trial: {error}')

    def restart_peer_clocks(self) -> None:
        """The peers get stall_timeout from now (a held plant publishes nothing, and a backlog
        of messages is processed one callback at a time)."""
        self.last_state_wall = self.last_new_state_wall = time.monotonic()
        self.answers_from_ns = self.latest_state[0] if self.latest_state else 0
        self.latest_answered_ns = -1  # a restarted driver's stamps may start again from 0

    def open_window(self, start_ns: int) -> None:
        self.record = TrialRecord(start_ns, start_ns + int(round(self.duration * 1e9)))
        self.driver_latencies = []
        self.window_started = time.monotonic()
        self.restart_peer_clocks()
        if self.latest_state is not None:  # the current state counts as this trial's first
            stamp_ns, data = self.latest_state
            if stamp_ns >= start_ns:
                self.record.add(STATE, time.time_ns(), stamp_ns, data)

    def record_window(self) -> None:
        """Spin until the window is covered; PeerLostError if a peer stops in it."""
        record = self.record
        last_ns = record.end_ns - PERIOD_NS
        live = sys.stderr.isatty()
        shown = 0.0
        while self.latest_state is None or self.latest_state[0] < last_ns:
            self._spin_once(0.05)
            self.check_peers_alive(record)
            if live and time.monotonic() - shown > 0.25:
                shown = time.monotonic()
                done = max(self.latest_state[0] - record.start_ns, 0) * 1e-9 \
                    if self.latest_state else 0.0
                print(f'\r{self.progress_label}: {done:.1f} of {self.duration:g} s ',
                      end='', file=sys.stderr, flush=True)
        # The pressures of the last tick (and in lockstep the command answering it) follow the
        # last state.
        if self.rig == 'emulator':
            wanted = [*PRESSURES] + ([COMMAND] if self.clock_mode == 'lockstep' else [])
            deadline = time.monotonic() + TAIL_WAIT
            while (time.monotonic() < deadline
                   and not all(any(s == last_ns for _, s, _ in record.messages.get(t, []))
                               for t in wanted)):
                self._spin_once(0.01)

    def check_peers_alive(self, record) -> None:
        """PeerLostError when the driver went silent or the controller stopped answering."""
        now = time.monotonic()
        limit = self.settings['stall_timeout']
        t = ((self.latest_state[0] - record.start_ns) * 1e-9
             if record is not None and self.latest_state else math.nan)
        at = f' at t = {t:.3f} s' if math.isfinite(t) else ''
        if self.last_state_wall is None or now - self.last_state_wall > limit:
            driver = ', '.join(self.publishers_of(STATE)) or self._driver_label()
            raise PeerLostError('driver', f'{driver} stopped publishing{at} (no state for '
                                     f'{limit:g} s)')
        # Lockstep: the plant waits for an answer and re-publishes its state; otherwise the
        # newest answer lags the newest state. Both judged on the driver's stamps, so a recorder
        # that runs behind (processing a backlog) does not mistake its own lag for the peer's.
        stalled = now - self.last_new_state_wall > limit
        newest = self.latest_state[0] if self.latest_state else 0
        unanswered = (newest - max(self.latest_answered_ns, self.answers_from_ns)) * 1e-9
        if stalled or (unanswered > limit and self.clock_mode != 'lockstep'):
            raise PeerLostError('controller', f'{self.controller_name} stopped answering{at} (no '
                                         f'valid answer for {limit:g} s)')

    def _driver_label(self) -> str:
        return self.plant_name if self.rig == 'emulator' else 'the driver'

    # -- judging a record ---------------------------------------------------------------------
    def judge(self, record: TrialRecord, row: dict, trips_before) -> dict:
        """Metrics, loop quality and status of a recorded trial (``_gap``: why the record is
        incomplete and the trial should run again)."""
        states = record.in_window(STATE)
        stamps = np.array([s for _, s, _ in states], dtype=np.int64)
        order = np.argsort(stamps)
        states = [states[i] for i in order]
        stamps = stamps[order]
        quality = {**answer_quality(states, record.in_window(COMMAND)),
                   **stream_quality(stamps, record.start_ns, record.end_ns)}
        trips = self.driver_trips - trips_before
        quality['watchdog_trips'] = trips if math.isfinite(trips) else math.nan
        if self.driver_latencies:
            # The driver's own figure is the loop latency the contract means (its time at
            # receipt minus the answered stamp); the recorder's receipts only bound it from
            # below (it may take a state and its answer in one batch). The worst period's p99.
            quality['latency_p50'] = statistics.median(p50 for p50, _ in self.driver_latencies) \
                * 1e-3
            quality['latency_p99'] = max(p99 for _, p99 in self.driver_latencies) * 1e-3
        result = {**row, **quality}
        grid = self.rig == 'emulator'
        if grid:
            topics = [STATE, *PRESSURES] + ([COMMAND] if self.clock_mode == 'lockstep' else [])
            problems = grid_problems(record, topics, PERIOD_NS)
        else:  # the streams the driver published when the run started, pressures optional
            published = [t for t in contract.OPTIONAL_STREAMS if self.offered.get(t)]
            problems = rate_problems(record, [*contract.REQUIRED_STREAMS, *published],
                                     self.rules)
        if problems:
            result['_gap'] = 'record incomplete: ' + ', '.join(problems)
        if len(states) < 2:
            result['status'] = 'failed: fewer than 2 states recorded'
            return result
        try:
            values = [messages.joint_state_values(deserialize_message(data, JointState))
                      for _, _, data in states]
            time_axis = (stamps - record.start_ns) * 1e-9
            position = np.array([v[1] for v in values])
            force = np.array([v[3] for v in values])
            metrics = step_metrics(time_axis, position, np.nan_to_num(force), self.setpoint,
                                   position[0])
        except ValueError as error:  # e.g. a driver that sent a NaN position
            result['status'] = f'failed: the recorded states give no metrics: {error}'
            return result
        if not np.all(np.isfinite(force)):  # a driver without the force: Fmax is unknown
            metrics['Fmax'] = math.nan
        result.update(metrics)
        result['status'] = trial_status(metrics)
        if self.rig == 'physical' or self.clock_mode == 'realtime':
            broken = loop_problems(quality, self.limits, len(time_axis))
            if not math.isfinite(quality['watchdog_trips']):
                broken.append(f'watchdog trips unknown (no {messages.DIAGNOSTICS_TOPIC} from the '
                              'driver, which the contract requires)')
            if broken:
                result['status'] = 'failed: loop ' + ', '.join(broken)
        return result

    def write_mcap(self, path: Path, record: TrialRecord, trial: dict, result: dict) -> None:
        channels = {self.resolved[topic]: recording.Channel(
            type_name, [recording.qos_mapping(q) for q in self.offered.get(topic, [])])
            for topic, (_, type_name) in TOPICS.items()}
        recorder = recording.McapRecorder(path, channels)
        recorder.add_metadata('trial', {
            **trial, 'setpoint': self.setpoint, 'start_stamp_ns': record.start_ns,
            'duration': self.duration, 'rig': self.rig, 'clock_mode': self.clock_mode or '',
            'valve_min_voltage': self.valve.minimum, 'valve_centre_voltage': self.valve.centre,
            'valve_max_voltage': self.valve.maximum, 'status': result.get('status', ''),
            'complete': '_gap' not in result, 'incomplete_reason': result.get('_gap', '')})
        # The step as it was sent: with the window's first state.
        first = record.in_window(STATE)
        sent_ns = first[0][0] if first else time.time_ns()
        setpoint = serialize_message(messages.setpoint_message(self.setpoint))
        recorder.write(self.resolved[SETPOINT], sent_ns, setpoint, record.start_ns)
        received = sorted(((self.resolved[topic], receive_ns, data)
                           for topic in TOPICS if topic != SETPOINT
                           for receive_ns, _, data in record.messages.get(topic, [])),
                          key=lambda message: message[1])
        stamped = [self.resolved[topic] for topic in TOPICS if topic != SETPOINT]
        kept, _ = recording.trial_messages(received, record.start_ns, record.end_ns, stamped)
        for topic, receive_ns, data, publish_ns in kept:
            recorder.write(topic, receive_ns, data, publish_ns)
        recorder.close()

    # -- after the trials ---------------------------------------------------------------------
    def analysis_arguments(self) -> list[str]:
        arguments = ['--table', str(self.results / 'trials.csv'), '--out', str(self.results),
                     '--mcap', str(self.results / 'mcap'), '--design', self.settings['design']]
        if self.rig == 'emulator':
            arguments += ['--plant-params', str(self.results / 'plant_params.yaml')]
        return arguments

    def analyse(self, extra=()) -> int:
        from pneu_analysis import analyze

        with stop_signals_interrupt():  # the analysis writes all or nothing
            status = analyze.main([*self.analysis_arguments(), *extra])
        return 0 if status == 0 else EXIT_ANALYSIS_FAILED

    def confirm(self, base) -> int:
        """Run the desirability optimum as one more trial; compare it with the prediction."""
        from pneu_analysis.confirmation import optimum_factors
        from pneu_analysis.design import Design

        try:
            factors = optimum_factors(self.results / 'analysis.json')
        except (ValueError, OSError) as error:
            self.get_logger().warn(f'nothing to confirm: {error}')
            return 0
        if self.rig == 'physical':
            # An operator fits one of the rig's cylinders, not a 43.7 mm one: the bore snaps to
            # the nearest of the design's levels (the prediction is made at what is run).
            for factor in self.design.factors:
                if factor.parameter == 'bore':
                    levels = (factor.low, factor.centre, factor.high)
                    factors[factor.name] = min(levels, key=lambda v: abs(v - factors[factor.name]))
        trial = int(self.design.runs['trial'].max()) + 1
        runs = self.design.runs.iloc[0:0].copy()
        runs.loc[0] = {'trial': trial, **factors}
        single = Design(self.design.factors, runs)
        self.design, whole = single, self.design
        try:
            params = single.all_plant_params(base) if base is not None else None
            self.progress_label = f'confirmation trial ({_factors_text(single, 0)})'
            # Its factors are no levels of the design: its record stays out of mcap/.
            row = self.run_complete_trial(0, trial, params,
                                          self.results / 'confirmation.mcap')
        except (PeerLostError, PeerError) as error:
            self.get_logger().error(f'confirmation trial failed: {error}')
            return EXIT_PEER_LOST
        finally:
            self.design = whole
        confirmation = {'trial': trial, 'factors': factors, 'status': row['status'],
                        'measured': {r: row.get(r) for r in ('Ts', 'OS', 'ITAE', 'Fmax')}}
        path = self.results / 'confirmation.json'
        path.write_text(json.dumps(_finite(confirmation), indent=1))
        self.get_logger().info(f'confirmation trial: {_outcome(row)}')
        analysed = self.analyse(['--confirmation', str(path)])
        return analysed or (EXIT_FAILED_TRIALS if row['status'].startswith('failed') else 0)


def _finite(value):
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _volts(valve) -> str:
    return f'{valve.minimum:g}/{valve.centre:g}/{valve.maximum:g} V'


def _fis_digest(fis_file: str) -> str:
    """SHA-256 of the controller's FIS file (the packaged one for ''): a resume must use the
    same fuzzy system, not just the same path."""
    import hashlib

    if fis_file:
        path = Path(fis_file)
    else:
        from pneu_fuzzy_controller.fuzzy_pd import DEFAULT_FIS, config_path

        path = config_path(DEFAULT_FIS)
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError as error:
        raise ValueError(f'fis_file = {fis_file!r}: cannot read it ({error.strerror})') from None


def _has_rows(path: Path) -> bool:
    """True when a trials table holds any row (finished or not)."""
    try:
        with path.open(newline='') as stream:
            return sum(1 for line in stream if line.strip()) > 1
    except OSError:
        return False


def _write_ros_parameters(path: Path, values: dict) -> None:
    import yaml

    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': values}}, sort_keys=False))


def _factors_text(design, index: int) -> str:
    return ', '.join(f'{f.name} = {design.runs[f.name].iloc[index]:g} {f.unit}'
                     for f in design.factors)


def _duration(seconds: float) -> str:
    minutes, seconds = divmod(int(round(seconds)), 60)
    return f'{minutes}:{seconds:02d}'


def _clear_live_line() -> None:
    if sys.stderr.isatty():
        print('\r\033[K', end='', file=sys.stderr, flush=True)


def _outcome(row: dict) -> str:
    """A trial row in one line for the log (a failed trial has no metrics)."""
    if 'Ts' not in row or row.get('Ts') is None:
        return row['status']
    return (f'Ts = {row["Ts"]:.3f} s, OS = {row["OS"]:.2f} %, Fmax = {row["Fmax"]:.1f} N '
            f'({row["status"]})')


def main(args=None):
    return PROGRAM.main(ExperimentNode, args, lambda node: node.run())


if __name__ == '__main__':
    sys.exit(main())
