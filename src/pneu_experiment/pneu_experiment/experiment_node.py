"""``ros2 run pneu_experiment experiment``: runs a design on the node graph and records it.

Per trial: hold the plant (``plant/enable`` false), set its factors (one atomic parameter change,
rejected as a whole if invalid), reset plant and controller (the controller's reply must show the
trial's setpoint), release the plant, record every topic to ``mcap/trial_NN.mcap`` until
``duration`` of plant time has passed, hold the plant again, compute the metrics from the recorded
arrays (the same functions the batch path and the MCAP replay use) and append the row to
``trials.csv`` at once. A trial whose record misses a tick on any topic (a recorder starved of
CPU for longer than its queue) is run again, up to ``RECORDING_RETRIES`` times (lockstep trials
are deterministic, so the retry gives the same trial), then marked failed. A trial already in
``trials.csv`` is skipped (``resume``), so a crashed run picks up where it stopped. A peer that
stops answering for ``peer_timeout`` ends the run with a clear message, the plant held, and a
non-zero exit status. At the end the analysis runs.
"""

from __future__ import annotations

import dataclasses
import re
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Float64
from std_srvs.srv import SetBool, Trigger

from pneu_experiment import recording
from pneu_experiment.batch import DEFAULT_DURATION, DEFAULT_SETPOINT, load_design
from pneu_experiment.metrics import step_metrics
from pneu_experiment.trials import TrialsWriter, trial_status
from pneu_plant import messages, ros_runtime
from pneu_plant.model import TICK, PlantParams

TOPICS = {  # topic -> (message class, type name, QoS YAML)
    messages.STATE_TOPIC: (JointState, 'sensor_msgs/msg/JointState', recording.STREAM_QOS_YAML),
    messages.PRESSURE_TOPICS[0]: (FluidPressure, 'sensor_msgs/msg/FluidPressure',
                                  recording.STREAM_QOS_YAML),
    messages.PRESSURE_TOPICS[1]: (FluidPressure, 'sensor_msgs/msg/FluidPressure',
                                  recording.STREAM_QOS_YAML),
    messages.COMMAND_TOPIC: (JointState, 'sensor_msgs/msg/JointState', recording.STREAM_QOS_YAML),
    messages.SETPOINT_TOPIC: (Float64, 'std_msgs/msg/Float64', recording.LATCHED_QOS_YAML),
}


TICK_NS = int(round(TICK * 1e9))
STREAM_TOPICS = (messages.STATE_TOPIC, *messages.PRESSURE_TOPICS, messages.COMMAND_TOPIC)
# The recorder's queue: 10 s of every stream, so a recorder starved of CPU for seconds catches up
# instead of losing samples (the publishers' own depth only bounds what can be re-sent).
RECORDER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10_000,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
RECORDING_RETRIES = 2
TAIL_WAIT = 1.0  # [s] after the last state, for the other streams' last messages


class RecordingGapError(RuntimeError):
    """A trial's record misses ticks on some topic."""


class PeerError(RuntimeError):
    """A node of the graph did not answer in time."""


class ExperimentNode(Node):
    """Sequences the trials of a design on the plant and controller nodes."""

    def __init__(self):
        super().__init__('experiment')
        self.declare_parameter('design', 'full_factorial', ParameterDescriptor(
            description='Design kind (full_factorial, box_behnken, ccd_face_centred, '
                        'ccd_rotatable) or a CSV file of runs in actual units'))
        self.declare_parameter('results_dir', 'results', ParameterDescriptor(
            description='Folder for trials.csv, mcap/ and the analysis'))
        self.declare_parameter('duration', DEFAULT_DURATION, ParameterDescriptor(
            description='Plant time recorded per trial [s]',
            floating_point_range=[FloatingPointRange(from_value=0.01, to_value=600.0)]))
        self.declare_parameter('setpoint', DEFAULT_SETPOINT, ParameterDescriptor(
            description='Step target from x = 0 [m]',
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=5.0)]))
        self.declare_parameter('peer_timeout', 5.0, ParameterDescriptor(
            description='Longest wait for a service reply or a state message [s]',
            floating_point_range=[FloatingPointRange(from_value=0.1, to_value=600.0)]))
        self.declare_parameter('plant_node', 'plant', ParameterDescriptor(
            description='Name of the plant node (its services and parameters)'))
        self.declare_parameter('controller_node', 'controller', ParameterDescriptor(
            description='Name of the controller node (its reset service)'))
        self.declare_parameter('analyze', True, ParameterDescriptor(
            description='Run the analysis into results_dir after the last trial'))

        value = self.get_parameter
        self.design = load_design(value('design').value)
        self.results = Path(value('results_dir').value)
        self.duration = value('duration').value
        self.setpoint = value('setpoint').value
        self.peer_timeout = value('peer_timeout').value
        plant, controller = value('plant_node').value, value('controller_node').value
        self.plant_name = plant

        self.enable_client = self.create_client(SetBool, f'{plant}/enable')
        self.reset_client = self.create_client(Trigger, f'{plant}/reset')
        self.controller_reset_client = self.create_client(Trigger, f'{controller}/reset')
        self.plant_parameters = AsyncParameterClient(self, plant)
        self.setpoint_publisher = self.create_publisher(Float64, messages.SETPOINT_TOPIC,
                                                        messages.SETPOINT_QOS)
        for topic, (message_type, _, _) in TOPICS.items():
            qos = messages.SETPOINT_QOS if topic == messages.SETPOINT_TOPIC else RECORDER_QOS
            self.create_subscription(message_type, topic, self._recorder_for(topic), qos,
                                     raw=True)
        self.recorder = None
        self.start_ns = None
        self.end_ns = None
        self.samples = []  # (stamp, x, force) of the trial in progress
        self.trial_stamps = {topic: set() for topic in STREAM_TOPICS}  # stamps inside the trial
        # Lockstep answers every state; in realtime the controller answers the newest state it has,
        # so a command per tick is not part of a complete record there (a physical driver's
        # plant may have no clock_mode at all: then only the state streams are required).
        self.answered_every_tick = False
        self.last_state_ns = None
        self.last_state_wall = time.monotonic()

    # -- recording ----------------------------------------------------------------------------
    def _recorder_for(self, topic):
        stamped = topic != messages.SETPOINT_TOPIC

        def record_callback(data: bytes):
            if topic == messages.STATE_TOPIC:
                self.last_state_wall = time.monotonic()
            if self.recorder is None or self.start_ns is None:
                return
            stamp_ns = recording.cdr_header_stamp(data) if stamped else self.last_state_ns
            if stamp_ns is None or stamp_ns < self.start_ns:
                return  # before the trial (a late message of the previous one)
            if stamped and stamp_ns < self.end_ns:
                self.trial_stamps[topic].add(stamp_ns)
            if topic == messages.STATE_TOPIC:
                if self.last_state_ns is not None and stamp_ns <= self.last_state_ns:
                    return  # a state re-published while the plant waited: seen already
                self.last_state_ns = stamp_ns
                if stamp_ns < self.end_ns:  # the record is [start, start + duration)
                    _, position, _, force = messages.joint_state_values(
                        deserialize_message(data, JointState))
                    self.samples.append((stamp_ns, position, force))
            self.recorder.write(topic, stamp_ns, data, stamp_ns)

        return record_callback

    # -- talking to the peers -----------------------------------------------------------------
    def _spin_once(self, timeout: float) -> None:
        if ros_runtime.stop_requested():
            raise KeyboardInterrupt
        rclpy.spin_once(self, timeout_sec=timeout)

    def _wait(self, future, what: str):
        deadline = time.monotonic() + self.peer_timeout
        while not future.done() and time.monotonic() < deadline:
            self._spin_once(ros_runtime.POLL_PERIOD)
        if not future.done():
            raise PeerError(f'no reply to {what} within {self.peer_timeout:g} s: is the node '
                            'running?')
        return future.result()

    def _wait_until(self, ready, what: str) -> None:
        deadline = time.monotonic() + self.peer_timeout
        while not ready():
            if time.monotonic() > deadline:
                raise PeerError(f'{what} not available after {self.peer_timeout:g} s')
            self._spin_once(ros_runtime.POLL_PERIOD)

    def _call(self, client, request, what: str):
        self._wait_until(client.service_is_ready, f'service {client.srv_name} ({what})')
        return self._wait(client.call_async(request), what)

    def hold_plant(self, hold: bool) -> None:
        self._call(self.enable_client, SetBool.Request(data=not hold),
                   'holding the plant' if hold else 'releasing the plant')

    def set_factors(self, params) -> str | None:
        """Set the trial's plant parameters atomically; return the rejection reason, if any."""
        self._wait_until(self.plant_parameters.services_are_ready,
                         f'the parameter services of node {self.plant_name!r}')
        changes = [Parameter(f.parameter, value=float(getattr(params, f.parameter)))
                   for f in self.design.factors]
        result = self._wait(self.plant_parameters.set_parameters_atomically(changes),
                            'setting the plant parameters')
        return None if result.result.successful else result.result.reason

    def reset_loop(self) -> int:
        """Reset plant and controller for a new step; return the plant stamp of the reset."""
        reply = self._call(self.reset_client, Trigger.Request(), 'resetting the plant')
        match = re.search(r'stamp_ns=(\d+)', reply.message)
        if not reply.success or match is None:
            raise PeerError(f'plant reset failed: {reply.message!r}')
        wanted = f'setpoint={self.setpoint!r}'
        deadline = time.monotonic() + self.peer_timeout
        while True:
            answer = self._call(self.controller_reset_client, Trigger.Request(),
                                'resetting the controller')
            if answer.message == wanted:
                return int(match.group(1))
            if time.monotonic() > deadline:
                raise PeerError(f'the controller reports {answer.message!r}, not {wanted}')
            self.setpoint_publisher.publish(messages.setpoint_message(self.setpoint))
            self._spin_once(0.05)

    # -- the experiment -----------------------------------------------------------------------
    def run(self) -> int:
        """Run every trial not yet in trials.csv; return the process exit status."""
        self.results.mkdir(parents=True, exist_ok=True)
        writer = TrialsWriter(self.results / 'trials.csv', [f.name for f in self.design.factors])
        done = writer.done_trials()
        self.setpoint_publisher.publish(messages.setpoint_message(self.setpoint))
        base = None
        try:
            for index in range(len(self.design.runs)):
                trial = int(self.design.runs['trial'].iloc[index])
                if trial in done:
                    self.get_logger().info(f'trial {trial}: already recorded, skipped')
                    continue
                if base is None:
                    base = self._plant_params_now()
                row = self.run_complete_trial(index, trial, base)
                writer.append(row)
                self.get_logger().info(f'trial {trial} ({index + 1}/{len(self.design.runs)}): '
                                       + _outcome(row))
        except PeerError as error:
            self.get_logger().error(f'experiment stopped: {error}. Completed trials are in '
                                    f'{writer.path}; run again to resume.')
            return 3
        finally:
            writer.close()
            if self.recorder is not None:
                self.recorder.close()
                self.recorder = None
        if self.get_parameter('analyze').value:
            from pneu_experiment import analyze

            with ros_runtime.stop_signals_interrupt():  # the analysis writes all or nothing
                return analyze.main(['--table', str(writer.path), '--out', str(self.results),
                                     '--mcap', str(self.results / 'mcap')])
        return 0

    def _plant_params_now(self):
        """The plant's current parameters, as the base every trial changes its factors on; also
        notes the plant's clock mode (what a complete record is depends on it)."""
        names = [f.name for f in dataclasses.fields(PlantParams)]
        self._wait_until(self.plant_parameters.services_are_ready,
                         f'the parameter services of node {self.plant_name!r}')
        reply = self._wait(self.plant_parameters.get_parameters([*names, 'clock_mode']),
                           'reading the plant parameters')
        values = {n: parameter_value_to_python(v)
                  for n, v in zip([*names, 'clock_mode'], reply.values, strict=True)}
        self.answered_every_tick = values.pop('clock_mode') == 'lockstep'
        return PlantParams(**values)

    def run_complete_trial(self, index: int, trial: int, base) -> dict:
        """``run_trial`` until its record is complete, at most ``RECORDING_RETRIES`` more times."""
        for attempt in range(RECORDING_RETRIES + 1):
            try:
                return self.run_trial(index, trial, base)
            except RecordingGapError as gap:
                reason = str(gap)
                again = attempt < RECORDING_RETRIES
                self.get_logger().warn(f'trial {trial}: {reason}; '
                                       + ('running it again' if again else 'giving up'))
        return {'trial': trial, **self._factors(index), 'status': f'failed: {reason}'}

    def _factors(self, index: int) -> dict:
        """The factor values of run ``index`` of the design, in actual units."""
        return {f.name: float(self.design.runs[f.name].iloc[index]) for f in self.design.factors}

    def run_trial(self, index: int, trial: int, base) -> dict:
        factors = self._factors(index)
        row = {'trial': trial, **factors}
        self.hold_plant(True)
        try:
            params = self.design.plant_params(base, index)
        except ValueError as error:
            return {**row, 'status': f'failed: {error}'}
        reason = self.set_factors(params)
        if reason is not None:
            return {**row, 'status': f'failed: plant rejected the factors: {reason}'}
        self.start_ns = None
        self.samples = []
        self.trial_stamps = {topic: set() for topic in STREAM_TOPICS}
        start_ns = self.reset_loop()
        path = self.results / 'mcap' / f'trial_{trial:02d}.mcap'
        self.recorder = recording.McapRecorder(
            path, {t: (type_name, qos) for t, (_, type_name, qos) in TOPICS.items()})
        self.recorder.add_metadata('trial', {'trial': trial, **factors,
                                             'setpoint': self.setpoint,
                                             'start_stamp_ns': start_ns,
                                             'duration': self.duration})
        self.start_ns = start_ns
        self.last_state_ns = None
        self.last_state_wall = time.monotonic()
        self.end_ns = start_ns + int(round(self.duration * 1e9))
        self.hold_plant(False)
        self.recorder.write(messages.SETPOINT_TOPIC, start_ns, _serialize_setpoint(self.setpoint),
                            start_ns)
        last_ns = self.end_ns - TICK_NS
        while self.last_state_ns is None or self.last_state_ns < last_ns:
            self._spin_once(0.1)
            if time.monotonic() - self.last_state_wall > self.peer_timeout:
                self.hold_plant(True)
                raise PeerError(f'trial {trial}: no piston state for {self.peer_timeout:g} s')
        # The pressures of the last tick (and in lockstep the command answering it) follow the
        # last state.
        required = {topic: stamps for topic, stamps in self.trial_stamps.items()
                    if topic != messages.COMMAND_TOPIC or self.answered_every_tick}
        deadline = time.monotonic() + TAIL_WAIT
        while (not all(last_ns in stamps for stamps in required.values())
               and time.monotonic() < deadline):
            self._spin_once(0.01)
        self.hold_plant(True)
        self.recorder.close()
        self.recorder = None
        missing = recording.missing_ticks(required, start_ns, self.end_ns, TICK_NS)
        if missing:
            total = (self.end_ns - start_ns) // TICK_NS
            raise RecordingGapError('record incomplete: ' + ', '.join(
                f'{topic} misses {count} of {total} ticks' for topic, count in missing.items()))
        samples = np.array(self.samples)
        stamps = (samples[:, 0] - start_ns) * 1e-9
        metrics = step_metrics(stamps, samples[:, 1], samples[:, 2], self.setpoint,
                               samples[0, 1])
        return {**row, **metrics, 'status': trial_status(metrics)}


def _outcome(row: dict) -> str:
    """A trial row in one line for the log (a failed trial has no metrics)."""
    if 'Ts' not in row:
        return row['status']
    return (f'Ts = {row["Ts"]:.3f} s, OS = {row["OS"]:.2f} %, Fmax = {row["Fmax"]:.1f} N '
            f'({row["status"]})')


def _serialize_setpoint(value: float) -> bytes:
    from rclpy.serialization import serialize_message

    return serialize_message(messages.setpoint_message(value))


def main(args=None):
    ros_runtime.init(args)
    node = None
    status = 0
    try:
        node = ExperimentNode()
        status = node.run()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass  # a stop by the user: completed trials are saved, the run can resume
    except ValueError as error:
        print(f'experiment: {error}', file=sys.stderr)
        status = 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return status


if __name__ == '__main__':
    sys.exit(main())
