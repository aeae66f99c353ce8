"""Where a realtime tick's CPU goes, in plant and controller, while the experiment records.

    python bench/profile_nodes.py [--seconds S] [--design CSV] [--normal-priority]

py-spy (the issue's choice) cannot sample here: in this container it reads no process memory
(``py-spy record``: 0 samples, every one an error, also for a process it starts itself). So
plant and controller run instrumented instead, each in its own process as in the graph, with
their own ``main``: the functions of the hot path are wrapped, and the CPU time of the main
thread is read around each (``time.thread_time``; the wrappers add about 1 us a tick):

* ``take``: the rcl takes of the streams (``pneu_runtime.loop.take_messages``);
* ``publish``: ``Publisher.publish`` (the streams' raw CDR, /diagnostics);
* ``wait``: the wait set's ``wait`` (its set-up, the sleep's system calls, the wake-up);
* ``work``: the physics (``Plant.step``) or the inference (``FuzzyPD.step``);
* ``python``: the rest of the main thread: the loop, the callbacks, executor passes for
  timers and services, the watchdog and the diagnostics;
* ``middleware threads``: the process's CPU time not on its main thread (Fast DDS's receive,
  event and discovery threads).

Each is reported per tick (plant: physics steps; controller: states answered) over the
experiment's run after a warm-up, beside the experiment's own CPU per tick (from /proc).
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

    def __init__(self, wait_set, counters):
        self._wait_set, self._counters = wait_set, counters
        self.wait = _timed(counters, 'wait', wait_set.wait)

    def __getattr__(self, name):
        return getattr(self._wait_set, name)


def instrument(role: str, counters: Counters) -> None:
    """Wrap the hot path of ``role`` ('plant' or 'controller') in this process."""
    import rclpy.publisher

    from pneu_runtime import loop

    rclpy.publisher.Publisher.publish = _timed(counters, 'publish',
                                               rclpy.publisher.Publisher.publish)
    loop.take_messages = _timed(counters, 'take', loop.take_messages)
    sized = loop.StreamLoop._sized_wait_set
    loop.StreamLoop._sized_wait_set = lambda self, entities: _TimedWaitSet(
        sized(self, entities), counters)
    if role == 'plant':
        from pneu_plant import model

        model.Plant.step = _timed(counters, 'work', model.Plant.step, tick=True)
    else:
        from pneu_fuzzy_controller import fuzzy_pd

        fuzzy_pd.FuzzyPD.step = _timed(counters, 'work', fuzzy_pd.FuzzyPD.step, tick=True)


def run_node(role: str, report: Path, ros_args: list) -> int:
    """Run ``role``'s own main, instrumented; write the counters to ``report`` at its end."""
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
    from bench_lockstep import design_file, load, own_domain, run_experiment

    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--node', choices=('plant', 'controller'), help=argparse.SUPPRESS)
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
    try:
        time.sleep(WARM_UP + 1.0)
        status, _, _ = run_experiment(str(design_file(folder)), options.seconds,
                                      folder / 'results')
    finally:
        for process in peers.values():
            process.send_signal(signal.SIGINT)
        for process in peers.values():
            process.wait(30)
        log.close()
    reports = {role: json.loads((folder / f'{role}.json').read_text()) for role in roles}
    return describe(reports, status, load_before, priority)


def describe(reports: dict, status: int, load_before: str, priority: list) -> list[str]:
    from bench_lockstep import load

    columns = (*CATEGORIES, 'python', 'middleware threads', 'total')
    lines = [f'Plant and controller instrumented (bench/profile_nodes.py: py-spy reads no process '
             f'memory in this container), {"SCHED_FIFO 10" if priority else "normal priority"}, '
             f'while the experiment recorded 3 trials (exit status {status}); load {load_before} '
             f'before, {load()} after. CPU time per tick [us]:', '',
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
