"""The realtime loop's quality on this machine, with and without the experiment recording, and
the realtime trials against their batch (= lockstep) twins, in one run.

    python bench/bench_realtime.py [--design KIND|CSV] [--duration S] [--alone-seconds S]
        [--plant-arg NAME:=VALUE]... [--controller-arg NAME:=VALUE]... [--experiment SCRIPT]
        [--form composed|two-processes]

Plant and controller run as the launch file starts them for the emulator, composed in one
process (``ros2 run pneu_bringup emulated_rig``); ``--form two-processes`` starts them as two
(its ``composed:=false``, the physical rig's topology: the controller's own CPU target applies
there only). Measures, one after the other:

1. the ping-pong floor (bench/pingpong.py, the rig's loop) in both forms, message objects and
   raw CDR: its round trip is the least loop latency a realtime tick can have, its CPU per
   side the least CPU a node's tick can cost;
2. plant + controller alone (realtime, a setpoint published) for ``--alone-seconds``;
3. the experiment recording a design on the realtime plant (``analyze:=false``).

For 2 and 3 it prints the plant's own figures, summed over its /diagnostics periods: states
answered by a command (and answered before the next tick), loop latency p99 (plant time at
receipt minus the answered stamp; the worst period's p99), tick period error p99 (the worst
period's), ticks skipped against the wall clock, watchdog trips, the longest GC pause; each
process's CPU time per tick (from /proc over the ticking periods: bench/cpu.py; the nodes' own
``cpu per tick [us]`` beside it) against the targets of issue 21, as ratios to the raw
ping-pong of this run; for 3 also the experiment's per-trial loop columns and each trial's Ts,
OS, Fmax against ``pneu_offline.batch.run_design`` of the same design (the lockstep graph
equals it to 1e-9). ``main`` returns the figures (bench/run_all.py writes them into
docs/benchmarks.md).
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_lockstep import (  # noqa: E402
    COMPOSED,
    Diagnostics,
    add_graph_options,
    alone,
    design_file,
    experiment_on_graph,
    graph_arguments,
    load,
    own_domain,
    periodic,
)
from cpu import cpu_per_tick, reported, steal  # noqa: E402
from pingpong import measure as pingpong  # noqa: E402

TARGETS = {  # figure -> (limit, 'min' or 'max')
    'answered': (0.999, 'min'),
    'latency_p99_ms': (1.0, 'max'),
    'period_error_p99_ms': (0.5, 'max'),
    'skipped_fraction': (0.001, 'max'),
}
TWIN_LIMITS = {'Ts': ('abs', 0.002), 'OS': ('abs', 0.2), 'Fmax': ('rel', 0.005)}
TOTAL_CPU_TARGET = 450.0  # [us] per tick: plant + controller + experiment recording
CONTROLLER_CPU_RATIO = 1.3  # controller CPU per tick / raw ping-pong CPU per side, at most
ROLES = ('plant', 'controller', COMPOSED, 'experiment')  # the processes measured


def loop_figures(statuses) -> dict:
    """The loop's figures over the plant's periodic statuses (see the module docstring)."""
    statuses = periodic(statuses)
    if not statuses:
        raise RuntimeError('no /diagnostics from the plant')

    def total(key):
        return sum(int(float(s[3].get(key, 0))) for s in statuses)

    def worst(key):
        values = [float(s[3][key]) for s in statuses if key in s[3]]
        return max(values) if values else math.nan

    published = total('states published')
    first, last = statuses[0][3], statuses[-1][3]
    skipped = int(last['skipped ticks']) - int(first['skipped ticks'])
    return {
        'published': published,
        'answered': total('states answered') / published if published else math.nan,
        'in_time': total('answered before the next tick') / published if published else math.nan,
        'latency_p99_ms': worst('latency p99 [ms]'),
        'latency_p50_ms': statistics.median(float(s[3]['latency p50 [ms]']) for s in statuses
                                            if 'latency p50 [ms]' in s[3]),
        'period_error_p99_ms': worst('tick period error p99 [ms]'),
        'period_error_max_ms': worst('tick period error max [ms]'),
        'skipped': skipped,
        'skipped_fraction': skipped / max(published + skipped, 1),
        'trips': int(last['watchdog trips']) - int(first['watchdog trips']),
        'gc_pause_max_ms': worst('gc pause max [ms]'),
    }


def verdict(name: str, value: float) -> str:
    limit, kind = TARGETS[name]
    met = value >= limit if kind == 'min' else value <= limit
    return 'met' if met else 'NOT met'


def print_figures(label: str, figures: dict) -> None:
    print(f'{label}:\n'
          f'  states answered      {100 * figures["answered"]:.3f} % of {figures["published"]} '
          f'({100 * figures["in_time"]:.3f} % before the next tick)  target >= 99.9 %: '
          f'{verdict("answered", figures["answered"])}\n'
          f'  loop latency p99     {figures["latency_p99_ms"]:.3f} ms (worst period; median of '
          f'the periods\' p50 {figures["latency_p50_ms"]:.3f} ms)  target <= 1 ms: '
          f'{verdict("latency_p99_ms", figures["latency_p99_ms"])}\n'
          f'  tick period error    p99 {figures["period_error_p99_ms"]:.3f} ms (worst period), '
          f'max {figures["period_error_max_ms"]:.3f} ms  target p99 <= 0.5 ms: '
          f'{verdict("period_error_p99_ms", figures["period_error_p99_ms"])}\n'
          f'  ticks skipped        {figures["skipped"]} '
          f'({100 * figures["skipped_fraction"]:.3f} %)  target <= 0.1 %: '
          f'{verdict("skipped_fraction", figures["skipped_fraction"])}\n'
          f'  watchdog trips       {figures["trips"]}; longest GC pause '
          f'{figures["gc_pause_max_ms"]:.3f} ms  (load {load()})')


def cpu_figures(statuses, controller_statuses, floor_cpu: float) -> dict:
    """CPU per tick [us] of each process (and ``total``), the controller's own report and the
    ratios against ``floor_cpu``, the raw ping-pong's CPU per side [us]."""
    figures = cpu_per_tick(statuses)
    figures['controller_reported'] = reported(controller_statuses)
    figures['plant_reported'] = reported(statuses)
    if 'controller' in figures:
        figures['controller_ratio'] = figures['controller'] / floor_cpu
    if 'total' in figures:
        figures['total_ratio'] = figures['total'] / floor_cpu
    return figures


def print_cpu(figures: dict, recording: bool) -> None:
    if 'total' not in figures:
        print('  CPU per tick         no ticking period measured')
        return
    parts = [f'{role} {figures[role]:.0f} us' for role in ROLES if role in figures]
    line = (f'  CPU per tick         {", ".join(parts)}; total {figures["total"]:.0f} us '
            f'({figures["total_ratio"]:.2f} x raw ping-pong per side)')
    if recording:
        line += (f'  target total <= {TOTAL_CPU_TARGET:.0f} us: '
                 + ('met' if figures['total'] <= TOTAL_CPU_TARGET else 'NOT met'))
    if 'controller_ratio' in figures:
        met = figures['controller_ratio'] <= CONTROLLER_CPU_RATIO
        line += (f'\n  controller           {figures["controller_ratio"]:.2f} x raw ping-pong per '
                 f'side  target <= {CONTROLLER_CPU_RATIO} x: {"met" if met else "NOT met"}')
    if COMPOSED in figures:  # both nodes report their one process's CPU: the same figure
        line += (f'\n  as the nodes report  {figures["plant_reported"]:.0f} us (the plant; the '
                 f'controller {figures["controller_reported"]:.0f} us: the same process, the '
                 'median of their periods)')
    else:
        line += (f'\n  as the nodes report  plant {figures["plant_reported"]:.0f} us, '
                 f'controller {figures["controller_reported"]:.0f} us (median of their periods)')
    print(line)


def print_periods(statuses) -> None:
    keys = ('lifecycle state', 'states published', 'states answered',
            'answered before the next tick', 'latency p50 [ms]', 'latency p99 [ms]',
            'tick period error p99 [ms]', 'tick period error max [ms]', 'gc pause max [ms]')
    print('  periods: ' + ' | '.join(keys))
    for values in (status[3] for status in periodic(statuses)):
        print('    ' + ' | '.join(values.get(key, '-') for key in keys))


def twins(design: str, duration: float, table) -> list[str]:
    """Each realtime trial against its batch twin; the lines to print (with met / NOT met)."""
    from pneu_analysis.design import load_design
    from pneu_fuzzy_controller.fuzzy_pd import FuzzyPD
    from pneu_offline.batch import run_design
    from pneu_plant.model import PlantParams

    batch, _ = run_design(load_design(design), PlantParams.default(), FuzzyPD.default(),
                          duration=duration)
    lines, all_met = [], True
    for (_, real), (_, twin) in zip(table.iterrows(), batch.iterrows(), strict=True):
        parts = []
        for column, (kind, limit) in TWIN_LIMITS.items():
            difference = real[column] - twin[column]
            if kind == 'rel':
                difference = difference / twin[column]
            met = abs(difference) <= limit
            all_met &= bool(met)
            unit = {'Ts': ' s', 'OS': ' pp', 'Fmax': ''}[column]
            shown = f'{100 * difference:+.3f} %' if kind == 'rel' else f'{difference:+.4f}{unit}'
            parts.append(f'{column} {real[column]:.4g} vs {twin[column]:.4g} ({shown})')
        lines.append(f'  trial {int(real["trial"])} [{real["status"]}]: ' + ', '.join(parts))
    lines.append('  twins (Ts within 2 ms, OS within 0.2 pp, Fmax within 0.5 %): '
                 + ('met' if all_met else 'NOT met'))
    return lines, all_met


def measure_floor(seconds: float) -> dict:
    """Both ping-pong forms of this run: {form: (round trips/s, CPU per side [us])}."""
    floor = {form: pingpong(form, seconds) for form in ('waitset', 'raw')}
    for form, label in (('waitset', 'message objects'), ('raw', 'raw CDR')):
        rate, cpu = floor[form]
        print(f'ping-pong (the rig\'s loop, {label}): {rate:.0f} round trips/s = '
              f'{1e6 / rate:.0f} us a round trip, {cpu:.0f} us CPU per round trip one side  '
              f'(load {load()})')
    return floor


def met(figures: dict, composed: bool) -> bool:
    """Every realtime target of one run (loop, CPU, twins) met. The controller's own CPU target
    applies to a controller in a process of its own: ``composed``, it has none."""
    loop = all(verdict(name, figures['loop'][name]) == 'met' for name in TARGETS)
    cpu = figures['cpu']
    controller = composed or cpu.get('controller_ratio', math.inf) <= CONTROLLER_CPU_RATIO
    return (loop and figures.get('twins_met', False) and controller
            and cpu.get('total', math.inf) <= TOTAL_CPU_TARGET)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--design', default=None,
                        help='design kind or CSV (default: 3 trials of the paper\'s range)')
    parser.add_argument('--duration', type=float, default=4.0, help='plant time per trial [s]')
    parser.add_argument('--alone-seconds', type=float, default=10.0)
    parser.add_argument('--pingpong-seconds', type=float, default=5.0)
    add_graph_options(parser)
    parser.add_argument('--skip-alone', action='store_true')
    parser.add_argument('--periods', action='store_true',
                        help='also print each /diagnostics period of the experiment run')
    options = parser.parse_args(argv)
    own_domain()
    plant_args, controller_args = graph_arguments(options)
    folder = Path(tempfile.mkdtemp(prefix='bench_realtime_'))
    print(f'load before: {load()}  (ROS_DOMAIN_ID {os.environ["ROS_DOMAIN_ID"]}, logs in '
          f'{folder}; plant {" ".join(options.plant_arg) or "defaults"}, controller '
          f'{" ".join(options.controller_arg) or "defaults"})')
    floor = measure_floor(options.pingpong_seconds)
    result = {'load_before': load(), 'floor': floor, 'form': options.form,
              'priority': ' '.join(options.plant_arg) or 'normal'}
    diagnostics = Diagnostics()
    log = (folder / 'nodes.log').open('ab')
    try:
        if not options.skip_alone:
            start = time.monotonic()
            statuses = alone(diagnostics, options.alone_seconds, 'realtime', log, plant_args,
                             controller_args, options.form == 'composed')
            result['alone'] = {'loop': loop_figures(statuses), 'cpu': cpu_figures(
                statuses, diagnostics.since(start, controller=True), floor['raw'][1])}
            print_figures(f'plant + controller alone, {options.alone_seconds:g} s',
                          result['alone']['loop'])
            print_cpu(result['alone']['cpu'], recording=False)
        result['recording'] = recording_run(options, folder, log, plant_args, controller_args,
                                            diagnostics, floor)
        result['met'] = met(result['recording'], options.form == 'composed')
        result['load_after'] = load()
    finally:
        log.close()
        diagnostics.close()
    return result


def recording_run(options, folder, log, plant_args, controller_args, diagnostics,
                  floor) -> dict:
    """The experiment recording a design on the realtime graph: its figures, printed."""
    design = options.design or str(design_file(folder))
    start, stolen = time.monotonic(), steal()
    status, wall, output, statuses = experiment_on_graph(
        'realtime', log, plant_args, controller_args, design, options.duration,
        folder / 'results', diagnostics, options.form == 'composed')
    if status not in (0, 4):
        print(output[-3000:])
        raise SystemExit(f'experiment exited with {status}')
    import pandas as pd

    table = pd.read_csv(folder / 'results' / 'trials.csv')
    figures = {'loop': loop_figures(statuses), 'trials': len(table), 'cpu': cpu_figures(
        statuses, diagnostics.since(start, controller=True), floor['raw'][1]),
        'policies': dict(diagnostics.policies), 'steal_ms': 1e3 * (steal() - stolen)}
    print(f'  machine              steal {figures["steal_ms"]:.0f} ms over the run (the '
          'hypervisor running others on our cores: a stall no priority prevents)')
    print('  scheduling           ' + ', '.join(f'{role} {policy}' for role, policy
                                                in figures['policies'].items()))
    print_figures(f'with the experiment recording ({len(table)} trials x '
                  f'{options.duration:g} s)', figures['loop'])
    print_cpu(figures['cpu'], recording=True)
    if options.periods:
        print_periods(statuses)
    print('  the experiment\'s view per trial (recorder clock): ' + '; '.join(
        f'trial {int(r.trial)} answered {100 * r.answered:.2f} %, latency p99 '
        f'{1e3 * r.latency_p99:.2f} ms, skipped {r.skipped_ticks:g}, trips '
        f'{r.watchdog_trips:g}' for r in table.itertuples()))
    lines, figures['twins_met'] = twins(design, options.duration, table)
    figures['twins'] = lines
    print('\n'.join(lines))
    return figures


if __name__ == '__main__':
    main()
    sys.exit(0)
