"""Where a realtime tick's CPU goes, in plant and controller, while the experiment records.

    python bench/profile_nodes.py [--seconds S] [--design CSV] [--normal-priority]

py-spy (the issue's choice) cannot sample here: in this container it reads no process memory
(``py-spy record``: 0 samples, every one an error, also for a process it starts itself). So
plant and controller run instrumented instead, each in its own process (the graph's
``composed:=false``, a physical rig's topology: composed, the launch file's default for the
emulator, their rows share one process, whose total the realtime tables give), with their own
``main``: the functions of the hot path are wrapped, and the CPU time of the main
thread is read around each (``time.thread_time``; the wrappers add about 1 us a tick):

* ``take``: the rcl takes of the streams (``pneu_runtime.loop.take_messages``);
* ``publish``: ``Publisher.publish`` (the streams' raw CDR, /diagnostics);
* ``wait``: the wait set's ``wait`` (its set-up, the sleep's system calls, the wake-up);
* ``work``: the physics (``Plant.step``) or the inference (``FuzzyPD.step``);
* ``python``: the rest of the main thread: the loop, the callbacks, executor passes for
  timers and services, the watchdog and the diagnostics;
* ``middleware threads``: the process's CPU time not on its main thread (Fast DDS's receive,
  event and discovery threads).

Each is reported per tick, every row per tick of the same 1 kHz state stream, each counted
where the node meets it:

* plant: a tick is a physics step (``Plant.step``: one state published);
* controller: a tick is a state answered (a call of ``ControllerNode.state_callback``, which
  answers every state it reads, with a setpoint or, between trials, without one: the centred
  valve). ``FuzzyPD.step`` runs only with a setpoint, so it is ``work`` but not the count;
* experiment: a tick is a state recorded (``Recorder.add`` of the state stream), inside
  its trial windows only.

Plant and controller are counted over the experiment's run after a warm-up. The experiment
runs instrumented too: ``take`` as above, ``wait`` also the loop's sleeps between the
recorder's batches, ``work`` the recording itself (``Recorder.add``), ``python`` the
loop's polls and the trial's stall and plausibility checks.
``main`` returns the lines bench/run_all.py puts on docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import tempfile
import threading
import time
import types
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

CATEGORIES = ('take', 'publish', 'wait', 'work')
WARM_UP = 3.0  # [s] after start: discovery and the first trial's set-up are not ticks


class Counters:
    """CPU time [s] of the main thread per category, and ticks, since ``reset``."""

    def __init__(self):
        self.main_clock = time.pthread_getcpuclockid(threading.main_thread().ident)
        self.reset()

    def reset(self):
        self.spent = dict.fromkeys(CATEGORIES, 0.0)
        self.ticks = 0
        self.process_start = time.process_time()
        self.main_start = time.clock_gettime(self.main_clock)

    def report(self) -> dict:
        main = time.clock_gettime(self.main_clock) - self.main_start
        process = time.process_time() - self.process_start
        return {'ticks': self.ticks, 'main': main, 'process': process, **self.spent}


def _counted(counters: Counters, function):
    """``function``, counting a tick per call (its time goes to the categories it calls)."""
    def wrapper(*args, **kwargs):
        counters.ticks += 1
        return function(*args, **kwargs)
    return wrapper


def _timed(counters: Counters, category: str, function, tick: bool = False):
    def wrapper(*args, **kwargs):
        if tick:
            counters.ticks += 1
        start = time.thread_time()
        try:
            return function(*args, **kwargs)
        finally:
            counters.spent[category] += time.thread_time() - start
    return wrapper


class _TimedWaitSet:
    """A wait set whose ``wait`` is timed; everything else passes through."""

    def __init__(self, wait_set, counters, timed=_timed):
        self._wait_set, self._counters = wait_set, counters
        self.wait = timed(counters, 'wait', wait_set.wait)

    def __getattr__(self, name):
        return getattr(self._wait_set, name)


class WindowCounters(Counters):
    """Counters that count only between ``enter`` and ``leave`` (the experiment's windows)."""

    def reset(self):
        super().reset()
        self.inside, self.main_total, self.process_total = False, 0.0, 0.0

    def enter(self):
        self.inside = True
        self.main_start = time.clock_gettime(self.main_clock)
        self.process_start = time.process_time()

    def leave(self):
        self.inside = False
        self.main_total += time.clock_gettime(self.main_clock) - self.main_start
        self.process_total += time.process_time() - self.process_start

    def report(self) -> dict:
        return {'ticks': self.ticks, 'main': self.main_total, 'process': self.process_total,
                **self.spent}


def _windowed(counters: WindowCounters, category: str, function):
    timed = _timed(counters, category, function)

    def wrapper(*args, **kwargs):
        return (timed if counters.inside else function)(*args, **kwargs)
    return wrapper


def instrument_experiment(counters: WindowCounters) -> None:
    """Wrap the experiment's loop and recorder, counting inside its trial windows."""
    import rclpy.publisher

    from pneu_experiment import recorder, sequence
    from pneu_runtime import loop

    rclpy.publisher.Publisher.publish = _windowed(counters, 'publish',
                                                  rclpy.publisher.Publisher.publish)
    loop.take_messages = _windowed(counters, 'take', loop.take_messages)
    loop.time.sleep = _windowed(counters, 'wait', loop.time.sleep)
    implementation = loop.rclpy_implementation
    loop.rclpy_implementation = types.SimpleNamespace(WaitSet=lambda *args: _TimedWaitSet(
        implementation.WaitSet(*args), counters, _windowed))
    add = _windowed(counters, 'work', recorder.Recorder.add)

    def add_counted(self, topic, datas, receipts):
        if counters.inside and topic == recorder.STATE:
            counters.ticks += len(datas)
        return add(self, topic, datas, receipts)

    recorder.Recorder.add = add_counted
    record_window = sequence.Sequencer.record_window

    def record_window_counted(*args, **kwargs):
        counters.enter()
        try:
            return record_window(*args, **kwargs)
        finally:
            counters.leave()

    sequence.Sequencer.record_window = record_window_counted


def instrument(role: str, counters: Counters) -> None:
    """Wrap the hot path of ``role`` ('plant' or 'controller') in this process."""
    import rclpy.publisher

    from pneu_runtime import loop

    rclpy.publisher.Publisher.publish = _timed(counters, 'publish',
                                               rclpy.publisher.Publisher.publish)
    loop.take_messages = _timed(counters, 'take', loop.take_messages)
    implementation = loop.rclpy_implementation
    loop.rclpy_implementation = types.SimpleNamespace(WaitSet=lambda *args: _TimedWaitSet(
        implementation.WaitSet(*args), counters))
    if role == 'plant':
        from pneu_plant import model

        model.Plant.step = _timed(counters, 'work', model.Plant.step, tick=True)
    else:
        from pneu_fuzzy_controller import controller_node, fuzzy_pd

        fuzzy_pd.FuzzyPD.step = _timed(counters, 'work', fuzzy_pd.FuzzyPD.step)
        node_class = controller_node.ControllerNode
        node_class.state_callback = _counted(counters, node_class.state_callback)


def run_node(role: str, report: Path, ros_args: list) -> int:
    """Run ``role``'s own main, instrumented; write the counters to ``report`` at its end."""
    if role == 'experiment':
        from pneu_experiment.node import main as experiment_main

        counters = WindowCounters()
        instrument_experiment(counters)
        status = experiment_main(ros_args)
        report.write_text(json.dumps(counters.report()))
        return status
    counters = Counters()
    instrument(role, counters)
    threading.Timer(WARM_UP, counters.reset).start()
    if role == 'plant':
        from pneu_plant.plant_node import main as node_main
    else:
        from pneu_fuzzy_controller.controller_node import main as node_main
    status = node_main(ros_args)
    report.write_text(json.dumps(counters.report()))
    return status


def per_tick(report: dict) -> dict:
    """The report's categories per tick [us] (with ``python`` and ``middleware threads``)."""
    ticks = max(report['ticks'], 1)
    figures = {name: report[name] / ticks * 1e6 for name in CATEGORIES}
    figures['python'] = (report['main'] - sum(report[name] for name in CATEGORIES)) / ticks * 1e6
    figures['middleware threads'] = (report['process'] - report['main']) / ticks * 1e6
    figures['total'] = report['process'] / ticks * 1e6
    return figures


def main(argv=None) -> list[str]:
    import bench_lockstep
    from bench_lockstep import design_file, load, own_domain, run_experiment

    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--node', choices=('plant', 'controller', 'experiment'),
                        help=argparse.SUPPRESS)
    parser.add_argument('--report', type=Path, help=argparse.SUPPRESS)
    parser.add_argument('--seconds', type=float, default=8.0, help='plant time per trial [s]')
    parser.add_argument('--normal-priority', action='store_true')
    argv = list(sys.argv[1:] if argv is None else argv)
    split = argv.index('--ros-args') if '--ros-args' in argv else len(argv)
    options, ros_args = parser.parse_args(argv[:split]), argv[split:]
    if options.node:
        return run_node(options.node, options.report, ros_args)
    own_domain()
    folder = Path(tempfile.mkdtemp(prefix='bench_profile_'))
    priority = [] if options.normal_priority else ['-p', 'realtime_priority:=10']
    roles = {'plant': ['-p', 'clock_mode:=realtime', *priority], 'controller': priority}
    load_before = load()
    log = (folder / 'nodes.log').open('ab')
    peers = {role: subprocess.Popen(
        [sys.executable, __file__, '--node', role, '--report', str(folder / f'{role}.json'),
         '--ros-args', *args], stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        for role, args in roles.items()}
    command = list(bench_lockstep.EXPERIMENT)  # run_all goes on with the plain experiment
    bench_lockstep.EXPERIMENT[:] = [sys.executable, __file__, '--node', 'experiment',
                                    '--report', str(folder / 'experiment.json')]
    try:
        time.sleep(WARM_UP + 1.0)
        status, _, _ = run_experiment(str(design_file(folder)), options.seconds,
                                      folder / 'results')
    finally:
        bench_lockstep.EXPERIMENT[:] = command
        for process in peers.values():
            process.send_signal(signal.SIGINT)
        for process in peers.values():
            process.wait(30)
        log.close()
    reports = {role: json.loads((folder / f'{role}.json').read_text())
               for role in (*roles, 'experiment')}
    return describe(reports, status, load_before, priority)


def describe(reports: dict, status: int, load_before: str, priority: list) -> list[str]:
    from bench_lockstep import load

    columns = (*CATEGORIES, 'python', 'middleware threads', 'total')
    lines = [f'Plant, controller and experiment instrumented (bench/profile_nodes.py: py-spy '
             f'reads no process memory in this container), plant and controller '
             f'{"SCHED_FIFO 10" if priority else "normal priority"}, while the experiment '
             f'recorded 3 trials (exit status {status}; it is counted inside its trial windows '
             f'only); load {load_before} before, {load()} after. CPU time per tick [us] (a '
             'tick: the plant\'s physics step, a state the controller answered, a state the '
             'experiment recorded):', '',
             '| node | ticks | ' + ' | '.join(columns) + ' |', '|' + ' --- |' * (len(columns) + 2)]
    for role, report in reports.items():
        figures = per_tick(report)
        lines.append(f'| {role} | {report["ticks"]} | '
                     + ' | '.join(f'{figures[c]:.0f}' for c in columns) + ' |')
    for line in lines:
        print(line)
    return lines


if __name__ == '__main__':
    result = main()
    sys.exit(result if isinstance(result, int) else 0)
