"""The run of an experiment's trials: resume, retries, the trial window, the verdicts, the
analysis and the confirmation trial. ``Sequencer`` works through its node (``ExperimentNode``):
the peers, the recorder, the rig's strategy and the judge.

A driver that stops publishing, or a controller that stops answering, for ``stall_timeout`` in a
trial fails that trial, naming the node; the run then goes on once the peer is back, or stops
within ``peer_timeout`` with exit status 3. A silence that was the experiment's own (its loop
did not run) is no peer's fault: the trial runs again. An incomplete record of a realtime or
physical trial is run again up to ``RECORDING_RETRIES`` times, then marked failed; a lockstep
record is complete by construction (the recorder window), so there an incomplete one is run
again only when the experiment's own pause explains it. Readings in the wrong units
(``pneu_contract.plausibility``: a position beyond the stroke, a pressure below atmospheric)
end the trial at once as failed with the reason, and fail a finished record with it.
"""

from __future__ import annotations

import errno
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from pneu_analysis.jsonsafe import json_safe
from pneu_contract import graph, plausibility
from pneu_experiment.judge import judge
from pneu_experiment.peers import GRAPH_SETTLE, OwnStallError, PeerError, PeerLostError
from pneu_experiment.recorder import COMMAND, PERIOD_NS, PRESSURES, STATE
from pneu_experiment.rigs import decode_pressure, decode_state
from pneu_runtime.params import StartupError
from pneu_runtime.program import settle_memory, stop_signals_interrupt
from pneu_runtime.status import ExitStatus

RECORDING_RETRIES = 2
WINDOW_MARGIN = 5.0  # [s] of wall time beyond the duration before a trial window is given up
GRAPH_CHECK_PERIOD = 0.5  # [s] between checks for a second commander during a trial
# [s] between plausibility checks of the newest readings: a decode per stream, not per pass
UNITS_CHECK_PERIOD = 0.02


class RecordingGapError(RuntimeError):
    """A trial's record misses samples: the trial runs again."""


class ResultsUnwritableError(RuntimeError):
    """The results folder is full or cannot be written: the run stops (exit 6)."""


class ImplausibleError(RuntimeError):
    """The driver's readings are not in the contract's units: the trial fails at once."""


@dataclass
class Trial:
    """One trial to run: its place in its design, its factors and where its record goes."""

    index: int
    number: int
    design: object  # pneu_analysis.design.Design
    params: object  # pneu_plant PlantParams (emulator) or None
    setpoint: float  # [m]
    path: Path  # its MCAP file
    label: str  # for the log

    @property
    def factors(self) -> dict:
        return self.design.factor_values(self.index)

    def row(self, **more) -> dict:
        return {'trial': self.number, **self.factors, **more}


class Sequencer:
    """Runs the trials of one experiment on its node's rig."""

    def __init__(self, node, writer):
        self.node, self.writer = node, writer
        self.settings = node.settings
        self.log = node.get_logger()

    def trial(self, design, index: int, trial_params, label: str, path=None) -> Trial:
        number = int(design.runs['trial'].iloc[index])
        return Trial(index, number, design, None if trial_params is None else trial_params[index],
                     self.node.setpoint,
                     path or self.node.results / 'mcap' / f'trial_{number:02d}.mcap', label)

    def run_trials(self, design, trial_params) -> int:
        """Every trial not yet done; the exit status."""
        writer = self.writer
        done = writer.done_trials()
        writer.drop_failed()
        todo = [i for i in range(len(design.runs)) if int(design.runs['trial'].iloc[i]) not in done]
        for number in sorted(done):
            self.log.info(f'trial {number}: already recorded, skipped')
        started, failed = time.monotonic(), []
        for count, index in enumerate(todo, start=1):
            trial = self.trial(design, index, trial_params, '')
            trial.label = (f'trial {trial.number} ({count}/{len(todo)}; '
                           f'{factors_text(design, index)})')
            try:
                row = self.run_complete_trial(trial)
            except PeerLostError as lost:
                row = trial.row(status=f'failed: {lost}')
                self.append(row)
                self.log.error(f'trial {trial.number}: {row["status"]}')
                failed.append(trial.number)
                if not self.wait_for_peer(lost.who):
                    return ExitStatus.PEER_LOST
                continue
            except PeerError as error:
                self.log.error(f'experiment stopped: {error}. Completed trials are in '
                               f'{writer.path}; run again to resume.')
                return ExitStatus.PEER_LOST
            except ResultsUnwritableError as error:
                self.log.error(f'{error}. Completed trials are in {writer.path}; free space '
                               'and run again to resume.')
                return ExitStatus.RESULTS_UNWRITABLE
            self.append(row)
            if row['status'].startswith('failed'):
                failed.append(trial.number)
            elapsed = time.monotonic() - started
            eta = elapsed / count * (len(todo) - count)
            clear_live_line()
            self.log.info(f'{trial.label}: {outcome(row)}; elapsed {duration_text(elapsed)}, '
                          f'ETA {duration_text(eta)}')
        if failed:
            self.log.warn(f'failed trials {failed} are in {writer.path}; run again to retry '
                          'them')
            return ExitStatus.FAILED_TRIALS
        return ExitStatus.OK

    def append(self, row: dict) -> None:
        try:
            self.writer.append(row)
        except OSError as error:
            raise ResultsUnwritableError(results_problem(self.writer.path, error)) from None

    def wait_for_peer(self, who: str) -> bool:
        """After a peer was lost: True once it answers again (within peer_timeout). The graph
        keeps a killed node's endpoints until their lease expires, so only an answer counts:
        a reply of the controller's reset service, or a new state from the driver."""
        timeout = self.settings['peer_timeout']
        self.log.warn(f'waiting up to {timeout:g} s for the {who} to come back')
        deadline = time.monotonic() + timeout
        if who == 'controller':
            back = self.node.controller.wait_back(deadline)
        else:
            before = self.node.recorder.last_state_wall
            while time.monotonic() < deadline and self.node.recorder.last_state_wall == before:
                self.node.peers.spin_once(0.05)
            back = self.node.recorder.last_state_wall != before
        if not back:
            self.log.error(f'experiment stopped: the {who} did not come back within '
                           f'{timeout:g} s. Completed trials are kept; run again to resume.')
        return back

    def run_complete_trial(self, trial: Trial) -> dict:
        """``run_trial`` until its record is complete, at most ``RECORDING_RETRIES`` more
        times."""
        reason = ''
        for attempt in range(RECORDING_RETRIES + 1):
            try:
                return self.run_trial(trial)
            except (RecordingGapError, OwnStallError) as gap:
                reason = str(gap)
                again = attempt < RECORDING_RETRIES
                self.log.warn(f'trial {trial.number}: {reason}; '
                              + ('running it again' if again else 'giving up'))
                settle_memory()  # what the failed attempt left is not collected in the next
        return trial.row(status=f'failed: {reason}')

    def run_trial(self, trial: Trial) -> dict:
        """One trial: prepare the rig, record the window, judge and keep the record."""
        node, rig, recorder = self.node, self.node.rig, self.node.recorder
        try:
            node.check_one_rig(settle=GRAPH_SETTLE)
        except StartupError as error:
            raise StartupError(f'before trial {trial.number}: {error}') from None
        self.check_space(trial.path.parent)
        start = rig.prepare(trial)
        if isinstance(start, str):
            return trial.row(status=f'failed: {start}')
        record = recorder.open(start, self.settings['duration'], rig.grid_topics())
        node.driver_latencies = []
        window_started = time.monotonic()
        node.restart_peer_clocks()
        units = rig.limits(trial)
        rig.start(trial)
        trips_before = node.driver_trips
        self.log.info(f'{trial.label}: recording {self.settings["duration"]:g} s')
        try:
            self.record_window(record, trial, units)
        except (PeerLostError, OwnStallError) as lost:
            recorder.close()
            rig.after(lost if isinstance(lost, PeerLostError) else None)
            raise
        except ImplausibleError as implausible:
            recorder.close()
            rig.after()
            return trial.row(status=f'failed: {implausible}')
        rig.after()
        if rig.waits_for_diagnostics():
            self.await_diagnostics()
        recorder.close()
        pause = node.peers.longest_pause(since=window_started)
        self.log.info(f'{trial.label}: the experiment\'s own longest pause {pause * 1e3:.0f} ms')
        result = judge(record, trial.row(), rig.rules(recorder.offered), trial.setpoint,
                       node.driver_trips - trips_before, node.driver_latencies, decode_state,
                       units, decode_pressure)
        node.driver_latencies = None
        self.write_record(trial, record, result)
        gap = result.get('_gap')
        if gap and rig.clock_mode == 'lockstep' and pause < 0.5 * self.settings['stall_timeout']:
            # Complete by construction: a gap here is no pause of ours, so no retry hides it.
            return {**trial.row(), 'status': f'failed: {gap}'}
        if gap:
            raise RecordingGapError(gap)
        return {k: v for k, v in result.items() if not k.startswith('_')}

    def record_window(self, record, trial: Trial, units: plausibility.Limits) -> None:
        """Spin until the window is covered; PeerLostError if a peer stops in it, or the
        driver's clock steps, or the window outlasts its duration by WINDOW_MARGIN of wall
        time; ImplausibleError if the latest readings break ``units``."""
        node, recorder = self.node, self.node.recorder
        last_ns = record.end_ns - PERIOD_NS
        live = sys.stderr.isatty()
        shown = checked = units_checked = started = time.monotonic()
        # A driver clock runs at wall pace (lockstep does not: it runs as fast as it can).
        give_up = (started + self.settings['duration'] + WINDOW_MARGIN
                   if node.rig.clock_mode != 'lockstep' else float('inf'))
        while recorder.latest_state is None or recorder.latest_state[0] < last_ns:
            node.peers.spin_once(0.05)
            check_clock(recorder, record)  # first: a stepped clock makes every peer look late
            node.check_peers_alive(record)
            now = time.monotonic()
            if now > give_up:
                raise PeerLostError('driver', f'the window of {self.settings["duration"]:g} s '
                                              f'took more than {now - started:.1f} s of wall '
                                              'time: is the driver clock running at wall pace?')
            if now - checked > GRAPH_CHECK_PERIOD:
                checked = now
                self.check_commanders()
            if now - units_checked > UNITS_CHECK_PERIOD:
                units_checked = now
                check_latest_readings(recorder.latest_state, record, units)
            if live and now - shown > 0.25:
                shown = now
                done = max(recorder.latest_state[0] - record.start_ns, 0) * 1e-9 \
                    if recorder.latest_state else 0.0
                print(f'\r{trial.label}: {done:.1f} of {self.settings["duration"]:g} s ',
                      end='', file=sys.stderr, flush=True)
        check_clock(recorder, record)  # a step forward ends the window at once
        node.rig.tail(record, last_ns)

    def check_commanders(self) -> None:
        """A second commander of the valve fails the trial at once, naming it (the one-rig
        rule of ``pneu_contract.graph``, for the commanders alone)."""
        node = self.node
        resolved = node.recorder.resolved
        problems = graph.rig_problems([], node.peers.publishers(COMMAND), [], resolved[STATE],
                                      resolved[COMMAND], commander=node.peer_names()[0])
        if problems:
            raise PeerLostError('controller', '; '.join(problems))

    def await_diagnostics(self) -> None:
        """Wait (up to two diagnostics periods) for the driver's diagnostics sent after the
        window ended: a trip in the trial's last second is counted in this trial."""
        from pneu_contract.contract import DIAGNOSTICS_PERIOD

        window_end = time.monotonic()
        deadline = window_end + 2.0 * DIAGNOSTICS_PERIOD + 0.2
        node = self.node
        while (node.diagnostics_wall is not None and node.diagnostics_wall < window_end
               and time.monotonic() < deadline):
            node.peers.spin_once(0.01)

    def check_space(self, folder: Path) -> None:
        """At least twice the previous trial's file must fit (ResultsUnwritableError)."""
        import shutil

        folder.mkdir(parents=True, exist_ok=True)
        previous = sorted(folder.glob('*.mcap'), key=lambda p: p.stat().st_mtime)
        needed = 2 * previous[-1].stat().st_size if previous else 0
        free = shutil.disk_usage(folder).free
        if free < needed:
            raise ResultsUnwritableError(f'results folder full: {folder} has {free / 1e6:.1f} '
                                         f'MB free, a trial needs about {needed / 1e6:.1f} MB')

    def write_record(self, trial: Trial, record, result: dict) -> None:
        node = self.node
        metadata = {**trial.factors, 'trial': trial.number, 'setpoint': trial.setpoint,
                    'start_stamp_ns': record.start_ns, 'duration': self.settings['duration'],
                    'rig': node.rig.name, 'clock_mode': node.rig.clock_mode or '',
                    'valve_min_voltage': node.valve.minimum,
                    'valve_centre_voltage': node.valve.centre,
                    'valve_max_voltage': node.valve.maximum,
                    'status': result.get('status', ''), 'complete': '_gap' not in result,
                    'incomplete_reason': result.get('_gap', '')}
        try:
            node.recorder.write_mcap(trial.path, record, metadata, trial.setpoint)
        except OSError as error:
            raise ResultsUnwritableError(results_problem(trial.path, error)) from None

    # -- after the trials ---------------------------------------------------------------------
    def analysis_arguments(self) -> list[str]:
        results = self.node.results
        return ['--table', str(results / 'trials.csv'), '--out', str(results),
                '--mcap', str(results / 'mcap'), '--design', self.settings['design'],
                *self.node.rig.analysis_arguments(results)]

    def analyse(self, extra=()) -> int:
        from pneu_analysis import analyze

        with stop_signals_interrupt():  # the analysis writes all or nothing
            status = analyze.main([*self.analysis_arguments(), *extra])
        return ExitStatus.OK if status == 0 else ExitStatus.ANALYSIS_FAILED

    def confirm(self, base) -> int:
        """Run the desirability optimum as one more trial; compare it with the prediction."""
        from pneu_analysis.confirmation import optimum_factors
        from pneu_analysis.design import Design

        node = self.node
        try:
            factors = optimum_factors(node.results / 'analysis.json')
        except (ValueError, OSError) as error:
            self.log.warn(f'nothing to confirm: {error}')
            return ExitStatus.OK
        factors = node.rig.confirmation_factors(factors, node.design)
        number = int(node.design.runs['trial'].max()) + 1
        runs = node.design.runs.iloc[0:0].copy()
        runs.loc[0] = {'trial': number, **factors}
        single = Design(node.design.factors, runs)
        params = single.all_plant_params(base) if base is not None else None
        # Its factors are no levels of the design: its record stays out of mcap/.
        trial = self.trial(single, 0, params, f'confirmation trial ({factors_text(single, 0)})',
                           node.results / 'confirmation.mcap')
        settle_memory()  # the analysis' garbage is not collected in the trial's window
        try:
            row = self.run_complete_trial(trial)
        except (PeerLostError, PeerError, ResultsUnwritableError) as error:
            self.log.error(f'confirmation trial failed: {error}')
            return (ExitStatus.RESULTS_UNWRITABLE if isinstance(error, ResultsUnwritableError)
                    else ExitStatus.PEER_LOST)
        confirmation = {'trial': number, 'factors': factors, 'status': row['status'],
                        'measured': {r: row.get(r) for r in ('Ts', 'OS', 'ITAE', 'Fmax')}}
        path = node.results / 'confirmation.json'
        path.write_text(json.dumps(json_safe(confirmation), indent=1))
        self.log.info(f'confirmation trial: {outcome(row)}')
        analysed = self.analyse(['--confirmation', str(path)])
        return analysed or (ExitStatus.FAILED_TRIALS if row['status'].startswith('failed')
                            else ExitStatus.OK)


def check_clock(recorder, record) -> None:
    """PeerLostError when the driver's clock stepped in the window (``Recorder.stamp_step``)."""
    if recorder.stamp_step is not None:
        at, step = recorder.stamp_step  # (step beyond one period, negative: back)
        raise PeerLostError('driver', f'driver clock stepped {"back" if step < 0 else "forward"} '
                                      f'{abs(step) * 1e-9:.3f} s '
                                      f'at t = {(at - record.start_ns) * 1e-9:.3f} s')


def check_latest_readings(latest_state, record, units: plausibility.Limits) -> None:
    """The plausibility rules on the newest state and the newest recorded pressures
    (ImplausibleError)."""
    try:
        problems = [] if latest_state is None else plausibility.reading_problems(
            units, decode_state(latest_state[1])[1],
            [decode_pressure(record.messages[topic][-1][2])[1]
             if record.messages.get(topic) else None for topic in PRESSURES])
    except ValueError as error:  # a state without the piston's position, ...
        raise ImplausibleError(str(error)) from None
    if problems:
        raise ImplausibleError('; '.join(problems))


def results_problem(path: Path, error: OSError) -> str:
    """One line for an OSError met writing the results."""
    if error.errno in (errno.ENOSPC, errno.EDQUOT):
        return f'results folder full: writing {path} failed ({error.strerror})'
    return f'results folder not writable: {path} ({error.strerror})'


def factors_text(design, index: int) -> str:
    return ', '.join(f'{f.name} = {design.runs[f.name].iloc[index]:g} {f.unit}'
                     for f in design.factors)


def duration_text(seconds: float) -> str:
    minutes, seconds = divmod(int(round(seconds)), 60)
    return f'{minutes}:{seconds:02d}'


def clear_live_line() -> None:
    if sys.stderr.isatty():
        print('\r\033[K', end='', file=sys.stderr, flush=True)


def outcome(row: dict) -> str:
    """A trial row in one line for the log (a failed trial has no metrics)."""
    if 'Ts' not in row or row.get('Ts') is None:
        return row['status']
    return (f'Ts = {row["Ts"]:.3f} s, OS = {row["OS"]:.2f} %, Fmax = {row["Fmax"]:.1f} N '
            f'({row["status"]})')
