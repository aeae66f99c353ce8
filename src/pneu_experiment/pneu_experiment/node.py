"""``ros2 run pneu_experiment experiment``: runs a design on the rig and records it.

The node is thin: it holds the parameters (``parameters``), the loop and the peers (``peers``),
the recorder (``recorder``), the rig's strategy (``rigs``: the emulator or a physical rig) and
the judge (``judge``); ``Sequencer`` (``sequence``) runs the trials.

A results folder holds one experiment (``experiment.yaml``), locked for the whole run: a second
experiment into the same folder exits 2 at once, naming the holder. A rerun resumes it
(completed trials are skipped, failed ones run again) only if its definition is the same. The
graph must hold one rig: one publisher of the state, one node of each peer's name, no commander
but the controller; anything else is an exit 2 before a trial runs, naming the nodes.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

from rclpy.node import Node

from pneu_analysis.design import load_design
from pneu_analysis.trials import TrialsWriter
from pneu_contract import contract, graph, messages
from pneu_contract.parameters import valve_range
from pneu_experiment import provenance
from pneu_experiment.parameters import PARAMS, PROGRAM
from pneu_experiment.peers import (
    DISCOVERY_TIME,
    GRAPH_SETTLE,
    ControllerClient,
    OwnStallError,
    PeerError,
    PeerLostError,
    Peers,
)
from pneu_experiment.recorder import COMMAND, STATE, Recorder
from pneu_experiment.rigs import RIGS
from pneu_experiment.sequence import Sequencer
from pneu_runtime.loop import StreamLoop
from pneu_runtime.params import StartupError, declare
from pneu_runtime.program import POLL_PERIOD
from pneu_runtime.results_lock import FolderInUseError, ResultsLock
from pneu_runtime.status import ExitStatus


class ExperimentNode(Node):
    """Sequences the trials of a design on the rig and records them."""

    def __init__(self):
        super().__init__('experiment')
        self.settings = declare(self, PARAMS)
        self.design = load_design(self.settings['design'])
        self.results = Path(self.settings['results_dir'])
        self.setpoint = self.settings['setpoint']
        self.loop = StreamLoop(self)  # the 1 kHz streams are taken without an executor pass
        self.peers = Peers(self, self.loop, self.settings['peer_timeout'])
        self.recorder = Recorder(self, self.loop)
        self.controller = ControllerClient(self, self.peers, self.settings['controller_node'])
        self.rig = RIGS[self.settings['rig']](self, self.settings)
        # Best effort: it hears reliable and best-effort drivers alike.
        self.create_subscription(messages.DiagnosticArray, messages.DIAGNOSTICS_TOPIC,
                                 self.diagnostics_callback, messages.SENSOR_QOS)
        self.driver_trips = math.nan  # the driver's watchdog trips, from /diagnostics
        self.diagnostics_wall = None  # [s] when the last diagnostics with the trips came
        self.driver_latencies = None  # (p50, p99) [ms] the driver reported in a trial
        self.valve = contract.PAPER_VALVE  # the controller's, read at the start of the run
        self.stroke = None  # [m] the controller's
        self.answers_from_ns = 0  # answers are expected for states from this stamp on
        self.get_logger().info(f'experiment up: {self.rig.name} rig, '
                               f'{len(self.design.runs)} runs, results in {self.results}')

    def diagnostics_callback(self, message):
        for _, _, _, values in messages.diagnostics_values(message):
            if contract.DIAG_TRIPS in values:
                try:
                    self.driver_trips = int(values[contract.DIAG_TRIPS])
                except ValueError:
                    continue
                self.diagnostics_wall = time.monotonic()
            if self.driver_latencies is not None and contract.DIAG_LATENCY_P99 in values:
                try:  # the driver's own loop latency [ms] over its last period
                    self.driver_latencies.append((float(values[contract.DIAG_LATENCY_P50]),
                                                  float(values[contract.DIAG_LATENCY_P99])))
                except (KeyError, ValueError):
                    pass

    def destroy_node(self):
        self.loop.close()
        super().destroy_node()

    # -- the graph ----------------------------------------------------------------------------
    def peer_names(self) -> list[str]:
        names = [self.settings['controller_node']]
        if self.rig.name == 'emulator':
            names.append(self.settings['plant_node'])
        return [n if n.startswith('/') else graph.qualified(self.get_namespace(), n)
                for n in names]

    def rig_problems(self) -> list[str]:
        """What makes the graph hold more than one rig (empty: one rig)."""
        controller = self.peer_names()[0]
        return graph.rig_problems(
            self.peers.publishers(STATE), self.peers.publishers(COMMAND),
            self.peers.node_names(), self.recorder.resolved[STATE],
            self.recorder.resolved[COMMAND], peers=self.peer_names(), commander=controller)

    def check_one_rig(self, settle: float = 0.0) -> None:
        """StartupError (exit 2) naming the nodes when the graph holds more than one rig;
        waits up to ``settle`` [s] for a killed rig's endpoints to leave the graph first."""
        deadline = time.monotonic() + settle
        problems = self.rig_problems()
        while problems and time.monotonic() < deadline:
            self.peers.spin_for(0.25)
            problems = self.rig_problems()
        if problems:
            raise StartupError('; '.join(problems))

    def wait_for_graph(self) -> None:
        """The driver's state stream and the controller must be there before the first
        trial, and be the only ones."""
        driver = (f'the plant {self.settings["plant_node"]!r} (a node publishing '
                  f'{self.recorder.resolved[STATE]})' if self.rig.name == 'emulator'
                  else f'a driver publishing {self.recorder.resolved[STATE]}')
        self.peers.wait_until(lambda: self.node_publishes(STATE), driver)
        self.controller.wait_ready()
        self.peers.spin_for(DISCOVERY_TIME - (time.monotonic() - self.peers.started))
        self.check_one_rig(settle=GRAPH_SETTLE)
        self.rig.connect(self.recorder)
        self.peers.wait_until(lambda: self.recorder.latest_state is not None,
                              f'a first state on {self.recorder.resolved[STATE]} from {driver}')
        # One diagnostics message gives the driver's watchdog count before the first trial.
        deadline = time.monotonic() + 2.0 * contract.DIAGNOSTICS_PERIOD + 0.5
        while math.isnan(self.driver_trips) and time.monotonic() < deadline:
            self.peers.spin_once(POLL_PERIOD)
        if math.isnan(self.driver_trips):
            self.get_logger().warn(f'no {messages.DIAGNOSTICS_TOPIC} from the driver: its '
                                   'watchdog trips are not counted')

    def node_publishes(self, topic: str) -> bool:
        return bool(self.get_publishers_info_by_topic(self.recorder.resolved[topic]))

    # -- the run ------------------------------------------------------------------------------
    def run(self) -> int:
        """Run every trial not yet done, holding the results folder; the exit status."""
        try:
            lock = ResultsLock(self.results, f'experiment {self.get_fully_qualified_name()}')
            lock.acquire()
        except FolderInUseError as error:
            raise StartupError(str(error)) from None
        except OSError as error:
            raise StartupError(f'results_dir = {str(self.results)!r}: cannot be written '
                               f'({error.strerror})') from None
        try:
            return self.run_locked()
        finally:
            lock.release()

    def run_locked(self) -> int:
        try:
            self.peers.timeout = self.settings['startup_timeout']
            self.wait_for_graph()
            controller = self.controller.definition()
            self.valve = valve_range(controller)
            self.stroke = controller['stroke']
            base = self.rig.base(self.valve)
            self.rig.check_stroke(self.stroke)
            self.check_setpoint()
            trial_params = self.design.all_plant_params(base) if base is not None else None
            # The fuzzy system by its content: '' and the packaged file's path are one system.
            controller['fis_sha256'] = provenance.fis_digest(controller.pop('fis_file'))
            provenance.open_run(self.results, provenance.definition(
                self.design, self.setpoint, self.settings['duration'], self.rig.name,
                controller, None if base is None else self.rig.definition(base,
                                                                          self.design.factors)),
                has_trials=provenance.has_rows(self.results / 'trials.csv'))
            writer = TrialsWriter(self.results / 'trials.csv',
                                  [f.name for f in self.design.factors])
            self.peers.timeout = self.settings['peer_timeout']  # from now on, in the trials
        except PeerError as error:
            self.get_logger().error(f'experiment cannot start: {error}')
            return ExitStatus.PEER_LOST
        except ValueError as error:  # settings that do not fit: the peers', the design's, ...
            raise StartupError(str(error)) from None
        sequencer = Sequencer(self, writer)
        try:
            if base is not None:
                provenance.write_ros_parameters(self.results / 'plant_params.yaml',
                                                base.to_ros_parameters())
            status = sequencer.run_trials(self.design, trial_params)
        finally:
            writer.close()
        if status in (ExitStatus.OK, ExitStatus.FAILED_TRIALS) and self.settings['analyze']:
            analysed = sequencer.analyse()
            if analysed == 0 and self.settings['confirm']:
                analysed = sequencer.confirm(base)
            status = status or analysed
        return status

    def check_setpoint(self) -> None:
        """The setpoint against the controller's stroke."""
        if not 0.0 < self.setpoint <= self.stroke:
            rig = 'plant' if self.rig.name == 'emulator' else 'cylinder'
            raise ValueError(f'setpoint = {self.setpoint!r} m must lie in (0, {self.stroke:g}] '
                             f"m: the {rig}'s stroke is {self.stroke:g} m and a step starts at "
                             'x = 0')

    # -- the peers in a trial -----------------------------------------------------------------
    def restart_peer_clocks(self) -> None:
        """The peers get stall_timeout from now (a held plant publishes nothing, and a backlog
        of messages is processed one callback at a time)."""
        recorder = self.recorder
        recorder.last_state_wall = recorder.last_new_state_wall = time.monotonic()
        self.answers_from_ns = recorder.latest_state[0] if recorder.latest_state else 0
        recorder.latest_answered_ns = -1  # a restarted driver's stamps may start again from 0

    def check_peers_alive(self, record) -> None:
        """PeerLostError when the driver went silent or the controller stopped answering, as
        the wall clock measures it; OwnStallError when the silence was the experiment's own
        (its loop did not run for half the limit in that time)."""
        recorder, now = self.recorder, time.monotonic()
        limit = self.settings['stall_timeout']
        latest = recorder.latest_state
        silent = recorder.last_state_wall is None or now - recorder.last_state_wall > limit
        # Lockstep: the plant waits for an answer and re-publishes its state; otherwise the
        # newest answer lags the newest state. Both judged on the driver's stamps, so a recorder
        # that runs behind (processing a backlog) does not mistake its own lag for the peer's.
        stalled = now - recorder.last_new_state_wall > limit
        newest = latest[0] if latest else 0
        unanswered = (newest - max(recorder.latest_answered_ns, self.answers_from_ns)) * 1e-9
        lost = silent or stalled or (unanswered > limit and self.rig.clock_mode != 'lockstep')
        if not lost:
            return
        t = ((latest[0] - record.start_ns) * 1e-9 if record is not None and latest
             else math.nan)
        at = f' at t = {t:.3f} s' if math.isfinite(t) else ''  # (text only for a lost peer)
        pause = self.peers.longest_pause(since=now - limit)
        if pause > 0.5 * limit:
            raise OwnStallError(f'the experiment itself did not listen for {pause:.3f} s{at}')
        if silent:
            driver = ', '.join(self.peers.publishers(STATE)) or self.rig.driver_label
            acked = recorder.acknowledged_ns  # lockstep: the plant may be waiting for the recorder
            waiting = ('' if acked is None or record is None else
                       f'; the recorder acknowledged up to t = '
                       f'{(acked - record.start_ns) * 1e-9:.3f} s')
            raise PeerLostError('driver', f'{driver} stopped publishing{at} (no state for '
                                          f'{limit:g} s{waiting})')
        raise PeerLostError('controller', f'{self.settings["controller_node"]} stopped '
                                          f'answering{at} (no valid answer for {limit:g} s)')


def main(args=None):
    return PROGRAM.main(ExperimentNode, args, lambda node: node.run())


if __name__ == '__main__':
    sys.exit(main())
