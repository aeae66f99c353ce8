"""Throughput of the uncertainty sweep (``pneu_offline.sweep``) on Dask against a plain loop.

    python bench/bench_sweep.py [--samples N] [--chunk-size K]

The first N samples of issue 19's study (src/pneu_offline/config/sweep_issue19.yaml: the whole
27-trial design per sample, 8 s per trial) are run three ways on this machine:

1. a plain loop in this process: ``evaluate.evaluate`` on each sample, no engine, no Dask,
   nothing written (timed before, between and after the Dask runs; each Dask run's reference
   is the mean of the plain loops either side of it, so a change of the machine's load weighs
   on both sides alike; a burst of another program's work during one run still does not:
   the load averages at the start and the end show it);
2. ``engine.run`` on a LocalCluster of 1 worker, then of 2 workers, started as the sweep starts
   it (``engine.local_cluster``: single-threaded processes, Dask's periodic wake-ups and
   memory trimming turned down): chunks as tasks, Parquet parts written by the client.

The cluster is started and its workers' kernels loaded (a 2-sample sweep) before the clock
starts: a sweep pays that once (a few seconds), not per sample. The overhead is the 1-worker
sweep's time over the plain loop's, minus 1 (target <= 10 %). It is split in two: per sample,
the time the worker's tasks computed (the scheduler's task stream) over the plain loop's; outside
the tasks, the rest of the sweep's time: once per run (connecting, sending the shared inputs,
reading the dataset), which shrinks against the samples as they grow, and the gaps between
tasks, which grow with the tasks (samples / chunk size). The extrapolation
to N cores multiplies the 2-worker rate per core by N: a linear model, not a measurement.
``measure`` returns the figures, ``lines`` renders them (bench/run_all.py writes them into
docs/benchmarks.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import tempfile
import time
from pathlib import Path

from pneu_offline.sweep import engine, evaluate, spec

SPEC = (Path(__file__).resolve().parent.parent / 'src' / 'pneu_offline' / 'config'
        / 'sweep_issue19.yaml')
CORES = (16, 64, 256)  # the extrapolation's clusters
DESIGNS = (10_000, 100_000)  # the random study and Sobol study sizes


def _plain_loop(ctx) -> float:
    """Seconds for every sample of ``ctx.spec`` evaluated one after the other here."""
    unit = ctx.spec.unit_draws()
    start = time.perf_counter()
    for sample, row in enumerate(unit):
        evaluate.evaluate(ctx, sample, ctx.spec.values(row))
    return time.perf_counter() - start


def _on_cluster(ctx, warm, workers: int, chunk_size: int) -> tuple[float, float]:
    """Seconds of ``engine.run`` for ``ctx.spec`` on a warmed ``engine.local_cluster`` of
    ``workers``, and the seconds its tasks computed on the workers (the scheduler's task
    stream: each chunk's ``evaluate_chunk`` call, summed)."""
    from distributed import Client

    with engine.local_cluster(workers) as cluster, tempfile.TemporaryDirectory() as folder, \
            open(os.devnull, 'w') as quiet:
        engine.run(warm, Path(folder) / 'warm', scheduler=cluster.scheduler_address,
                   stream=quiet)
        with Client(cluster) as client:
            client.get_task_stream()  # the scheduler records its task stream from now on
        start = time.perf_counter()
        engine.run(ctx, Path(folder) / 'sweep', scheduler=cluster.scheduler_address,
                   chunk_size=chunk_size, stream=quiet)
        seconds = time.perf_counter() - start
        with Client(cluster) as client:
            stream = client.get_task_stream()
    computing = sum(span['stop'] - span['start'] for task in stream
                    if str(task['key']).startswith('sweep-')
                    for span in task['startstops'] if span['action'] == 'compute')
    return seconds, computing


def measure(samples: int = 32, chunk_size: int = 4) -> dict:
    """Samples per second of a plain loop and of the sweep on 1 and 2 Dask workers.

    Parameters
    ----------
    samples : int
        Samples of each run (the same first ``samples`` of issue 19's spec every time).
    chunk_size : int
        Samples per Dask task (small enough that 2 workers get equal shares of ``samples``).

    Returns
    -------
    dict
        ``samples``, ``chunk_size``, ``load`` and ``load_end`` (load averages, 1/5/15 min, at
        the start and the end), ``plain`` (samples/s of the plain loop, over its three runs),
        ``workers`` {1: .., 2: ..} (samples/s), ``overhead_pct`` and ``overhead_2_pct`` [%]
        (1 and 2 workers against the plain loops before and after each, whose compiled closed
        loop runs on every core too),
        ``per_sample_overhead_pct`` [%] (the 1-worker tasks' compute time against the plain
        loop), ``once_per_run`` [s] (the rest of the 1-worker run: connecting, loading the
        kernels, sending the shared inputs, the gaps between tasks, reading the dataset),
        ``efficiency`` (2-worker rate over twice the 1-worker rate [1]) and ``extrapolated``
        {cores: {designs: hours [h]}} at the 2-worker rate per core (a linear model).
    """
    load = ' '.join(f'{value:.2f}' for value in os.getloadavg())
    base = spec.load(SPEC)
    ctx = evaluate.context(dataclasses.replace(base, samples=samples))
    warm = evaluate.context(dataclasses.replace(base, samples=2))
    evaluate.evaluate(ctx, 0, ctx.spec.values(ctx.spec.unit_draws()[0]))  # kernels loaded
    plains, runs = [_plain_loop(ctx)], {}
    for workers in (1, 2):  # each sweep between two plain loops, its reference their mean
        runs[workers] = _on_cluster(ctx, warm, workers, chunk_size)
        plains.append(_plain_loop(ctx))
    reference = {1: (plains[0] + plains[1]) / 2.0, 2: (plains[1] + plains[2]) / 2.0}
    seconds = {workers: run[0] for workers, run in runs.items()}
    rates = {workers: samples / value for workers, value in seconds.items()}
    per_core = rates[2] / 2.0
    return {'samples': samples, 'chunk_size': chunk_size, 'load': load,
            'load_end': ' '.join(f'{value:.2f}' for value in os.getloadavg()),
            'plain': samples * len(plains) / sum(plains), 'workers': rates,
            'overhead_pct': 100.0 * (seconds[1] / reference[1] - 1.0),
            'per_sample_overhead_pct': 100.0 * (runs[1][1] / reference[1] - 1.0),
            'once_per_run': seconds[1] - runs[1][1],
            'overhead_2_pct': 100.0 * (seconds[2] / reference[2] - 1.0),
            'efficiency': rates[2] / (2.0 * rates[1]),
            'extrapolated': {cores: {designs: designs / (per_core * cores) / 3600.0
                                     for designs in DESIGNS} for cores in CORES}}


def lines(figures: dict) -> list[str]:
    """The figures of ``measure`` as markdown lines.

    Parameters
    ----------
    figures : dict
        ``measure``'s result.

    Returns
    -------
    list of str
        A table of the rates and the overhead, then the extrapolation, stated as one.
    """
    rates = figures['workers']
    found = [f'{figures["samples"]} samples of issue 19\'s study (each the 27-trial design, 8 s '
             f'per trial; {figures["chunk_size"]} samples per task), load at the start '
             f'{figures["load"]}, at the end {figures["load_end"]}:', '',
             '| run | samples/s |', '| --- | --- |',
             f'| plain loop, one process (no Dask) | {figures["plain"]:.2f} |',
             f'| sweep, LocalCluster of 1 worker | {rates[1]:.2f} |',
             f'| sweep, LocalCluster of 2 workers | {rates[2]:.2f} |', '',
             f'Overhead of the sweep on 1 worker against the plain loop, all included: '
             f'{figures["overhead_pct"]:+.1f} % (target <= {OVERHEAD_TARGET:g} %): '
             f'{figures["per_sample_overhead_pct"]:+.1f} % per sample (the worker\'s compute '
             f'time, from the task stream) and {figures["once_per_run"]:.2f} s outside the '
             f'tasks (connecting, sending the shared inputs and reading the dataset once, the '
             f'gaps between tasks); on 2 '
             f'workers: {figures["overhead_2_pct"]:+.1f} % (the plain loop\'s compiled closed '
             f'loop runs its trials on every core too). 2 workers: {figures["efficiency"]:.2f} '
             'of twice the 1-worker rate.', '',
             f'Extrapolation, not a measurement: at this machine\'s 2-worker rate per core '
             f'({rates[2] / 2.0:.2f} samples/s) and linear scaling,']
    for cores, hours in figures['extrapolated'].items():
        found.append(f'- {cores} cores: ' + ', '.join(
            f'{designs:,} designs in {value * 60.0:.0f} min' for designs, value in hours.items()))
    return found


OVERHEAD_TARGET = 10.0  # [%] the 1-worker sweep against the plain loop, at most (issue 19)


def consecutive_lines(runs: list[dict]) -> list[str]:
    """The 1-worker overhead of consecutive ``measure`` runs, and whether the target held in
    every one (a target counts as met only in three consecutive runs).

    Parameters
    ----------
    runs : list of dict
        ``measure``'s results, in the order they ran.

    Returns
    -------
    list of str
        A line per run and the verdict.
    """
    found = [f'- run {i}: 1-worker overhead {run["overhead_pct"]:+.1f} % ('
             f'{run["per_sample_overhead_pct"]:+.1f} % per sample, {run["once_per_run"]:.2f} s '
             f'outside the tasks), load {run["load"]} at its start'
             for i, run in enumerate(runs, 1)]
    met = all(run['overhead_pct'] <= OVERHEAD_TARGET for run in runs)
    return [*found, f'- overhead <= {OVERHEAD_TARGET:g} % in all of {len(runs)} consecutive '
            'runs: ' + ('**met**' if met else '**not met**')]


def end_to_end(samples: int = 2000, workers: int = 2) -> dict:
    """A sweep of issue 19's study as a user runs it: ``sweep`` (its CLI, in this process) with
    its defaults on a new LocalCluster of ``workers``, from the spec to summary.json and
    sweep.html, into a folder removed afterwards.

    Parameters
    ----------
    samples : int
        Samples of the sweep (issue 19's spec, its first ``samples``).
    workers : int
        Worker processes of its LocalCluster.

    Returns
    -------
    dict
        ``samples``, ``workers``, ``status`` (the CLI's exit status), ``seconds`` [s] (wall
        time, start-up and summary included), ``rate`` [samples/s], ``load`` and ``load_end``
        (load averages as text).
    """
    import yaml

    from pneu_offline.sweep import cli

    load = ' '.join(f'{value:.2f}' for value in os.getloadavg())
    with tempfile.TemporaryDirectory() as folder, open(os.devnull, 'w') as quiet:
        study = yaml.safe_load(SPEC.read_text())
        study['samples'] = samples
        path = Path(folder) / 'spec.yaml'
        path.write_text(yaml.safe_dump(study))
        start = time.perf_counter()
        stdout, sys.stdout = sys.stdout, quiet  # its per-conclusion lines
        try:
            status = cli.main(['--spec', str(path), '--out', str(Path(folder) / 'out'),
                               '--workers', str(workers)])
        finally:
            sys.stdout = stdout
        seconds = time.perf_counter() - start
    return {'samples': samples, 'workers': workers, 'status': int(status), 'seconds': seconds,
            'rate': samples / seconds, 'load': load,
            'load_end': ' '.join(f'{value:.2f}' for value in os.getloadavg())}


def end_to_end_line(figures: dict) -> str:
    """``end_to_end``'s figures as one markdown line."""
    return (f'End to end (bench_sweep.end_to_end: `ros2 run pneu_offline sweep` of issue 19\'s '
            f'study, {figures["samples"]:,} samples, its defaults on a LocalCluster of '
            f'{figures["workers"]} workers, cluster start and summary included): '
            f'{figures["seconds"] / 60.0:.1f} min, {figures["rate"]:.2f} samples/s, exit status '
            f'{figures["status"]}; load {figures["load"]} at its start, {figures["load_end"]} at '
            'its end.')


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--samples', type=int, default=32, help='samples per run')
    parser.add_argument('--chunk-size', type=int, default=4, help='samples per Dask task')
    parser.add_argument('--end-to-end', type=int, default=0, metavar='SAMPLES',
                        help='also a whole sweep of SAMPLES samples as a user runs it')
    options = parser.parse_args(argv)
    print('\n'.join(lines(measure(options.samples, options.chunk_size))))
    if options.end_to_end:
        print(end_to_end_line(end_to_end(options.end_to_end)))
    return 0


if __name__ == '__main__':
    sys.exit(main())
