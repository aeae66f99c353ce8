"""Benchmarks (run by hand: `make bench`; never part of the tests). Prints ratios measured in
this one run next to the absolute times, and writes them, with the date, the conditions (load
average, kernel, transports, priorities) and the ping-pong of this run, into
docs/benchmarks.md between its ``make bench`` markers (``write_block``; nothing is copied by
hand, so a stale figure cannot survive a rerun).

* plant: one 1 ms tick (Plant.step, the node's path) per bore: median and p99;
* batch: the 27-trial design x 8 s through the compiled closed loop (trials in parallel), as x
  real time, and the same trials one at a time;
* controller: one scalar inference (FuzzyPD.infer_scalar, the node's path) against scikit-fuzzy's
  ControlSystemSimulation for an equivalent system (same MFs and rules, centroid on a fine
  universe: scikit-fuzzy has no Sugeno inference), same run;
* calibration: issue 18's 3-parameter fit of five physical-like recordings from the default
  start (bench/bench_calibration.py); sweeps: samples/s of a plain loop and of the Dask sweep
  on 1 and 2 workers (three consecutive runs, for issue 19's overhead target), and a whole
  sweep of ``--sweep-samples`` (default 2,000, about ten minutes here) as a user runs it
  (bench/bench_sweep.py);
* the node graphs (``--graphs``, about ten minutes): the ping-pong in its three styles,
  bench_lockstep.py, then bench_realtime.py ``--realtime-runs`` times (default 3, consecutive)
  with plant and controller composed in one process at SCHED_FIFO 10 as tools/launch_graph.py
  starts them, once at the nodes' default (normal) priority, and once as two processes (the
  physical rig's topology, where the controller's own CPU target applies); each against the
  ping-pong of its own run;
* then (``--profile SECONDS`` per trial, default 4; 0 for none) plant and controller
  instrumented during one more realtime run with the experiment recording
  (bench/profile_nodes.py: py-spy reads no process memory in this container); the per-tick
  breakdown goes on the page;
* the floor of the graph's topology: its 1 kHz messages with no work at all, as three processes,
  with plant and controller composed in one, over UDP only, without the recorder, with a plant
  that wakes once a tick (bench/floor.py);
* the project's controller and experiment against the driver double in real time
  (bench/bench_driver_double.py: issue 21's >= 99.9 % answered in every trial), the double at
  its defaults and at SCHED_FIFO 10 set from outside, as a lab runs a realtime driver;
* the realtime graph in three containers against the same graph on the host, one after the
  other (bench/bench_container.py; one line saying what to run when podman or the image built
  by ``make image-test`` is missing).
"""

import argparse
import dataclasses
import datetime
import os
import platform
import sys
import time
from pathlib import Path

import bench_calibration
import bench_realtime
import bench_sweep
import numba
import numpy as np
from bench_lockstep import COMPOSED

from pneu_analysis.design import Design
from pneu_fuzzy_controller.fuzzy_pd import FuzzyPD
from pneu_offline import closed_loop
from pneu_offline.batch import run_design
from pneu_plant.model import Plant, PlantParams

ROOT = Path(__file__).resolve().parent.parent
PAGE = ROOT / 'docs' / 'benchmarks.md'
BEGIN, END = '<!-- make bench: begin -->', '<!-- make bench: end -->'
FIFO = ['--plant-arg', 'realtime_priority:=10', '--controller-arg', 'realtime_priority:=10']


def timed(function, repeats):
    samples = np.empty(repeats)
    for i in range(repeats):
        start = time.perf_counter_ns()
        function()
        samples[i] = time.perf_counter_ns() - start
    return np.median(samples) / 1e3, np.percentile(samples, 99) / 1e3  # [us]


def report(lines: list, line: str) -> None:
    print(line, flush=True)
    lines.append(line)


def bench_plant(lines):
    for bore in (0.006, 0.025, 0.05):
        plant = Plant(dataclasses.replace(PlantParams.default(), bore=bore))
        state = plant.initial_state()
        plant.step(state, 3.0)
        median, p99 = timed(lambda plant=plant, state=state: plant.step(state, 3.0), 20000)
        report(lines, f'plant tick d = {bore * 1e3:4.0f} mm: median {median:6.1f} us, p99 '
                      f'{p99:6.1f} us (target 100 / 250 us)')


def bench_batch(lines, repeats=5):
    design, params, controller = Design.paper_full_factorial(), PlantParams.default(), \
        FuzzyPD.default()
    run_design(design, params, controller, duration=0.01)  # compile, start the threads
    trials = [design.plant_params(params, i) for i in range(len(design.runs))]

    def parallel():
        run_design(design, params, controller, duration=8.0)

    def serial():  # the same 27 trials one at a time, on one thread
        for trial in trials:
            closed_loop.simulate(trial, controller, 0.1, 8.0)

    elapsed = timed(parallel, repeats)[0] * 1e-6  # median [s]
    one_thread = timed(serial, repeats)[0] * 1e-6
    simulated = 27 * 8.0
    report(lines, f'batch 27 x 8 s (median of {repeats}): {elapsed:.3f} s wall = '
                  f'{simulated / elapsed:.0f}x real time (target >= 1000x) on '
                  f'{numba.get_num_threads()} threads; one trial at a time '
                  f'{simulated / one_thread:.0f}x, so the threads give '
                  f'{one_thread / elapsed:.2f}x')


def skfuzzy_system():
    import skfuzzy
    from skfuzzy import control

    fis = FuzzyPD.default().fis
    e = control.Antecedent(np.linspace(-5, 5, 201), 'e')
    de = control.Antecedent(np.linspace(-1, 1, 101), 'de')
    u = control.Consequent(np.linspace(0, 5, 501), 'u')
    for variable, antecedent in zip(fis.inputs, (e, de), strict=True):
        for term in variable.terms:
            antecedent[term.name] = skfuzzy.trapmf(antecedent.universe, list(term.trapezoid()))
    for term in fis.output.terms:
        u[term.name] = skfuzzy.trimf(u.universe, [term.params[0] - 0.25, term.params[0],
                                                  term.params[0] + 0.25])
    rules = [control.Rule(e[fis.inputs[0].terms[r.antecedent[0] - 1].name]
                          & de[fis.inputs[1].terms[r.antecedent[1] - 1].name],
                          u[fis.output.terms[r.consequent - 1].name]) for r in fis.rules]
    # cache=False: the simulation would otherwise return a cached answer for repeated inputs.
    return control.ControlSystemSimulation(control.ControlSystem(rules), cache=False)


def bench_controller(lines):
    controller = FuzzyPD.default()
    ours, ours_p99 = timed(lambda: controller.infer_scalar(1.3, -0.2), 50000)
    simulation = skfuzzy_system()

    def library():
        simulation.input['e'] = 1.3
        simulation.input['de'] = -0.2
        simulation.compute()

    theirs, _ = timed(library, 200)
    report(lines, f'fuzzy inference: median {ours:.2f} us (p99 {ours_p99:.2f}), scikit-fuzzy '
                  f'{theirs:.0f} us: {theirs / ours:.0f}x faster (targets 20 us, 500x)')


def bench_graphs(realtime_runs: int, profile_seconds: float) -> dict:
    """The node-graph benchmarks; their figures (see ``graph_block``)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import bench_container
    import bench_driver_double
    import bench_lockstep
    import floor
    import pingpong
    import profile_nodes

    figures = {'pingpong': {style: pingpong.measure(style) for style in pingpong.STYLES},
               'pingpong_load': bench_lockstep.load()}
    figures['lockstep'] = _guarded(bench_lockstep.main, FIFO)
    figures['fifo'] = [_guarded(bench_realtime.main, FIFO) for _ in range(realtime_runs)]
    figures['normal'] = [_guarded(bench_realtime.main, [])]
    figures['two_processes'] = [_guarded(bench_realtime.main,
                                         [*FIFO, '--form', 'two-processes'])]
    if profile_seconds:
        figures['profile'] = _guarded(profile_nodes.main, ['--seconds', str(profile_seconds)])
    figures['floor'] = _guarded(lambda argv: floor.measure(), [], 'floor')
    figures['driver_double'] = _guarded(bench_driver_double.main, [])
    # ... and as a lab runs a realtime driver: at SCHED_FIFO, set from outside (chrt)
    figures['driver_double_fifo'] = _guarded(bench_driver_double.main,
                                             ['--driver-priority', '10'])
    figures['container'] = _guarded(lambda argv: bench_container.measure(), [],
                                   'bench_container')
    return figures


def _guarded(benchmark, argv, name: str = ''):
    """``benchmark(argv)``'s figures, or {'error': why} if it failed (``name``: the script it
    names, default the function's module): the page then says so, and the other benchmarks
    still run."""
    name = name or benchmark.__module__
    try:
        return benchmark(argv)
    except (SystemExit, Exception) as error:  # a failed graph is a result to report
        print(f'{name} failed: {error}', flush=True)
        return {'error': f'{name} failed: {error}'}


def conditions() -> str:
    """The machine and what it ran with, as one line."""
    transports = os.environ.get('FASTDDS_BUILTIN_TRANSPORTS', 'default (UDPv4 + shared memory)')
    return (f'{os.cpu_count()} cores, {platform.platform()}, Python '
            f'{platform.python_version()}, RMW {os.environ.get("RMW_IMPLEMENTATION", "default")}'
            f', Fast DDS transports {transports}, discovery '
            f'{os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "default")}')


def _ms(value: float) -> str:
    return f'{value:.3f} ms'


def realtime_table(runs: list) -> list[str]:
    """The realtime runs (with the experiment recording) as a Markdown table."""
    lines = ['| run | load before | policy (plant) | answered | p99 latency | p99 period error '
             '| period error max | steal | skipped | twins | CPU/tick plant | controller '
             '| plant + controller composed | experiment | total | total / raw ping-pong side '
             '| controller / raw ping-pong side | all targets |',
             '|' + ' --- |' * 18]
    for i, run in enumerate(runs, 1):
        loop, cpu = run['recording']['loop'], run['recording']['cpu']

        def us(role, cpu=cpu):
            return f'{cpu[role]:.0f} us' if role in cpu else '-'

        policies = run['recording']['policies']
        policy = policies.get('plant', policies.get(COMPOSED, '?'))
        ratio = cpu.get('controller_ratio')
        lines.append(
            f'| {i} | {run["load_before"]} | {policy} '
            f'| {100 * loop["answered"]:.3f} % | {_ms(loop["latency_p99_ms"])} '
            f'| {_ms(loop["period_error_p99_ms"])} | {_ms(loop["period_error_max_ms"])} '
            f'| {run["recording"].get("steal_ms", float("nan")):.0f} ms '
            f'| {100 * loop["skipped_fraction"]:.3f} % '
            f'| {"met" if run["recording"]["twins_met"] else "NOT met"} | {us("plant")} '
            f'| {us("controller")} | {us(COMPOSED)} | {us("experiment")} | {us("total")} '
            f'| {cpu.get("total_ratio", float("nan")):.2f} '
            f'| {"-" if ratio is None else f"{ratio:.2f}"} '
            f'| {"met" if run["met"] else "NOT met"} |')
    return lines


def two_process_lines(runs: list) -> list[str]:
    """The verdict of the two-process runs (composed:=false): the controller's own CPU target,
    judged only where the controller is a process of its own, and all targets."""
    runs = [run for run in runs if 'error' not in run]
    if not runs:
        return []
    ratios = [run['recording']['cpu'].get('controller_ratio', float('nan')) for run in runs]
    met = all(ratio <= bench_realtime.CONTROLLER_CPU_RATIO for ratio in ratios)
    return ['', f'Plant and controller as two processes, {len(runs)} run(s): the controller '
            'at ' + ', '.join(f'{ratio:.2f}' for ratio in ratios) + ' x the raw ping-pong\'s '
            f'CPU per side (target <= {bench_realtime.CONTROLLER_CPU_RATIO} x): '
            + ('met in these runs (it counts once met in three consecutive runs)' if met
               else '**not met**') + '; all targets: '
            + ('met' if all(run.get('met') for run in runs) else '**not met**') + '.']


def floor_lines(runs: list) -> list[str]:
    """Each realtime run's own ping-pong, both forms."""
    return [f'- run {i}: message objects {run["floor"]["waitset"][0]:.0f} round trips/s, '
            f'{run["floor"]["waitset"][1]:.0f} us CPU per side; raw CDR '
            f'{run["floor"]["raw"][0]:.0f} round trips/s, {run["floor"]["raw"][1]:.0f} us CPU '
            f'per side' for i, run in enumerate(runs, 1)]


def alone_lines(runs: list) -> list[str]:
    lines = []
    for i, run in enumerate(runs, 1):
        if 'alone' not in run:
            continue
        loop, cpu = run['alone']['loop'], run['alone']['cpu']
        lines.append(f'- run {i}, plant + controller alone: {100 * loop["answered"]:.3f} % '
                     f'answered, p99 latency {_ms(loop["latency_p99_ms"])}, p99 period error '
                     f'{_ms(loop["period_error_p99_ms"])}; CPU per tick ' + ', '.join(
                         f'{role} {cpu[role]:.0f} us' for role in ('plant', 'controller', COMPOSED)
                         if role in cpu))
    return lines


def lockstep_lines(lock: dict) -> list[str]:
    if 'error' in lock:
        return [f'- {lock["error"]}']
    return [f'- load {lock["load"]}; plant + controller alone: {lock["alone"]:.0f} ticks/s = '
            f'{lock["alone"] / lock["floor"]["waitset"]:.2f} x the ping-pong with message '
            f'objects (target >= 0.8)',
            f'- with the experiment recording: {lock["recorded"]:.0f} ticks/s as recorded = '
            f'{lock["recorded"] / lock["floor"]["waitset"]:.2f} x; {lock["real_time"]:.2f} x '
            'real time',
            f'- the recorder window (lossless lockstep): {lock["real_time"]:.2f} x real time '
            f'with the 0.1 s window, {lock["real_time_open_window"]:.2f} x with one the plant '
            f'never reaches ({lock["recorded"]:.0f} against '
            f'{lock["recorded_open_window"]:.0f} ticks/s as recorded); without its holds '
            f'{lock["failed_open_window"]} of {lock["trials"]} trials failed']


def graph_block(figures: dict) -> list[str]:
    pp = figures['pingpong']
    lines = ['### Ping-pong floor (bench/pingpong.py, this run, load '
             f'{figures["pingpong_load"]})', '',
             '| style | round trips/s | CPU per round trip, one side |', '| --- | --- | --- |']
    lines += [f'| {style} | {rate:.0f} | {cpu:.0f} us |' for style, (rate, cpu) in pp.items()]
    lines += ['', '### Lockstep (bench/bench_lockstep.py, SCHED_FIFO 10)', '',
              *lockstep_lines(figures['lockstep'])]
    for key, label in (('fifo', 'plant and controller composed, SCHED_FIFO 10 (as '
                        'tools/launch_graph.py and the README\'s commands start them)'),
                       ('normal', 'composed, normal priority (the nodes\' default)'),
                       ('two_processes', 'plant and controller as two processes (composed:=false,'
                        ' the physical rig\'s topology), SCHED_FIFO 10')):
        failed = [run['error'] for run in figures[key] if 'error' in run]
        runs = [run for run in figures[key] if 'error' not in run]
        lines += ['', f'### Real time with the experiment recording, {label}', '',
                  *realtime_table(runs), '', *floor_lines(runs), *alone_lines(runs),
                  *(f'- a run failed: {error}' for error in failed)]
    fifo = figures['fifo']
    lines += ['', f'Targets in all of {len(fifo)} consecutive SCHED_FIFO runs: '
              + ('**met**' if fifo and all(run.get('met') for run in fifo) else '**not met**')
              + '. Targets (issue 21): answered >= 99.9 %, p99 latency <= 1 ms, p99 period '
              'error <= 0.5 ms, skipped <= 0.1 %, every trial within Ts 2 ms, OS 0.2 pp, Fmax '
              '0.5 % of its batch twin, CPU per tick (plant + controller + experiment) <= 450 '
              'us, controller <= 1.3 x the raw ping-pong\'s CPU per side (where it is a process '
              'of its own: the two-process run, below).']
    lines += two_process_lines(figures['two_processes'])
    if figures.get('profile'):
        profile = figures['profile']
        lines += ['', '### Where a tick goes (one realtime run recording; plant and controller '
                  'as two processes)', '',
                  *([f'- {profile["error"]}'] if 'error' in profile else profile)]
    import bench_container
    import bench_driver_double
    import floor

    for key, module, title in (
            ('floor', floor, "The floor of the graph's topology: its messages with no work at "
             'all (bench/floor.py)'),
            ('driver_double', bench_driver_double, 'The controller and the experiment against '
             'the driver double (bench/bench_driver_double.py)'),
            ('driver_double_fifo', bench_driver_double, 'The same with the driver double at '
             'SCHED_FIFO 10, as a realtime driver runs (bench/bench_driver_double.py '
             '--driver-priority 10)'),
            ('container', bench_container, 'Real time in containers against the host '
             '(bench/bench_container.py)')):
        found = figures.get(key, {'error': 'not run'})
        if 'error' not in found:
            found = _guarded(module.lines, found, module.__name__)
        lines += ['', f'### {title}', '',
                  *([f'- {found["error"]}'] if isinstance(found, dict) else found)]
    return lines


def write_block(lines: list[str], page: Path = PAGE) -> None:
    """Replace what is between the markers of ``page`` with ``lines``; a page (or markers) not
    there yet gets them, and no text outside them is touched."""
    block = '\n'.join([BEGIN, *lines, END])
    text = page.read_text() if page.exists() else ''
    if BEGIN in text and END in text.split(BEGIN, 1)[1]:
        before, rest = text.split(BEGIN, 1)
        after = rest.split(END, 1)[1]
        text = before + block + after
    else:
        text = text + ('\n' if text and not text.endswith('\n') else '') + block + '\n'
    page.parent.mkdir(parents=True, exist_ok=True)
    page.write_text(text)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--graphs', action='store_true', help='also the node-graph benchmarks')
    parser.add_argument('--realtime-runs', type=int, default=3,
                        help='graphs: consecutive SCHED_FIFO runs of bench_realtime.py')
    parser.add_argument('--profile', type=float, default=4.0, metavar='SECONDS',
                        help='graphs: plant time per trial of the instrumented run '
                             '(bench/profile_nodes.py; 0: none)')
    parser.add_argument('--sweep-samples', type=int, default=2000, metavar='N',
                        help='samples of the end-to-end sweep (issue 19: 2,000; 0: none)')
    parser.add_argument('--no-page', action='store_true', help='print only; leave the page')
    options = parser.parse_args(argv)
    started = datetime.datetime.now(datetime.UTC)
    load_before = ' '.join(f'{value:.2f}' for value in os.getloadavg())
    compute = []
    bench_plant(compute)
    bench_batch(compute)
    bench_controller(compute)
    lines = [f'_Written by `make bench` (bench/run_all.py) on {started:%Y-%m-%d %H:%M} UTC; '
             f'load average (1, 5, 15 min) {load_before} at its start. Every figure below is '
             'from that one run: do not edit by hand, the next run replaces it._', '',
             f'Conditions: {conditions()}.', '', '### Compute', '',
             *(f'- {line}' for line in compute)]
    lines += ['', '### Calibration (bench/bench_calibration.py: issue 18\'s case, from the '
              'default start)', '', *bench_calibration.measure()]
    sweeps = [bench_sweep.measure() for _ in range(3)]  # consecutive: the target's rule
    lines += ['', '### Sweeps (bench/bench_sweep.py)', '', *bench_sweep.lines(sweeps[0]), '',
              'The 1-worker overhead in three consecutive runs (the first is the table\'s):', '',
              *bench_sweep.consecutive_lines(sweeps)]
    if options.sweep_samples:
        lines += ['', bench_sweep.end_to_end_line(bench_sweep.end_to_end(options.sweep_samples))]
    if options.graphs:
        lines += ['', *graph_block(bench_graphs(options.realtime_runs, options.profile))]
    if not options.no_page:
        write_block(lines)
        print(f'written: {PAGE}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
