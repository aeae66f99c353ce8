"""Running a sweep's chunks, on Dask or in this process, into ``DIR/samples/`` (a Parquet
dataset, one file per finished chunk).

The client writes each part as its chunk's future completes (a temporary file renamed into
place, so a part is whole or absent), never a worker: a worker killed mid-chunk leaves nothing,
and Dask runs its chunk again elsewhere. A rerun into the same folder reads which samples the
parts hold and runs only the others, so the dataset holds each sample once. ``spec.json`` ties
the folder to one spec; the folder's ``ResultsLock`` keeps a second sweep out while one runs.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

from pneu_analysis.jsonsafe import json_safe
from pneu_offline.sweep.evaluate import Context, evaluate_chunk
from pneu_runtime.results_lock import ResultsLock

PARTS = 'samples'
SPEC_FILE = 'spec.json'
DEFAULT_CHUNK = 8  # samples per task: 2-8 s of work here, so scheduling costs far under 5 %
# Dask's defaults, made for many short tasks, cost a second-long sample a measurable share here
# (bench/bench_sweep.py gives the sweep's overhead; docs/sweep.md why): the frequent ticks of
# every event loop, the worker's profiler, memory monitor and GIL monitor wake its event loop,
# which takes the GIL from the task, and MALLOC_TRIM_THRESHOLD_ makes glibc map fresh pages for
# every trajectory array. The sweep's own LocalCluster starts without them.
QUIET_DASK = {'distributed.admin.tick.interval': '1s',
              'distributed.worker.profile.enabled': False,
              'distributed.worker.memory.monitor-interval': '1s',
              'distributed.admin.system-monitor.gil.enabled': False,
              'distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_': None}


class FolderError(ValueError):
    """The output folder holds a sweep of another spec."""


def claim(out: Path, ctx: Context) -> None:
    """Tie ``out`` to the spec: write ``spec.json``, or check that it holds this very spec.

    Parameters
    ----------
    out : pathlib.Path
        The sweep folder (its ``samples/`` is created with ``spec.json``).
    ctx : Context
        The spec's shared inputs; ``ctx.spec.canonical()`` is what ``spec.json`` holds.

    Raises
    ------
    FolderError
        ``out`` holds a sweep of another spec (the message names the keys that differ).
    """
    spec = json_safe(ctx.spec.canonical())
    path = out / SPEC_FILE
    if path.exists():
        held = json.loads(path.read_text())
        if held != spec:
            changed = sorted(k for k in set(held) | set(spec) if held.get(k) != spec.get(k))
            raise FolderError(f'{out} holds a sweep of another spec (differs in {changed}): '
                              'choose another --out or remove it')
        return
    (out / PARTS).mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(spec, indent=1))


def finished(out: Path) -> set:
    """The samples the folder's parts already hold (left-over temporary files removed).

    Parameters
    ----------
    out : pathlib.Path
        The sweep folder.

    Returns
    -------
    set of int
        The sample indices found in ``out/samples/part-*.parquet``.
    """
    done = set()
    for leftover in (out / PARTS).glob('*.tmp'):
        leftover.unlink()
    for part in sorted((out / PARTS).glob('part-*.parquet')):
        done.update(pq.read_table(part, columns=['sample']).column('sample').to_pylist())
    return done


def write_part(out: Path, table: pd.DataFrame) -> int:
    """Write one finished chunk as ``part-<first>-<last>.parquet``, atomically (a temporary
    file renamed into place).

    Parameters
    ----------
    out : pathlib.Path
        The sweep folder.
    table : pandas.DataFrame
        The chunk's rows (``evaluate.frame``), with their ``sample`` indices.

    Returns
    -------
    int
        The rows written.
    """
    first, last = int(table['sample'].min()), int(table['sample'].max())
    path = out / PARTS / f'part-{first:09d}-{last:09d}.parquet'
    scratch = path.with_suffix('.tmp')
    table.to_parquet(scratch, index=False)
    os.replace(scratch, path)
    return len(table)


def read_dataset(out: Path) -> pd.DataFrame:
    """Every row of the folder's dataset.

    Parameters
    ----------
    out : pathlib.Path
        The sweep folder.

    Returns
    -------
    pandas.DataFrame
        One row per sample, sorted by ``sample`` (columns: ``evaluate.columns``).
    """
    table = pd.read_parquet(out / PARTS)
    return table.sort_values('sample').reset_index(drop=True)


class Progress:
    """Samples done, the rate and the ETA: one rewritten line on a terminal, else a log line
    at most every ``interval`` seconds (and at the end)."""

    def __init__(self, total: int, done: int, stream=None, interval: float = 10.0):
        self.total, self.done, self.new = total, done, 0
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self.start = self.last = time.monotonic()
        self.interval = interval

    def restart(self) -> None:
        """Start the rate's and the ETA's clock again (after the cluster has started)."""
        self.start = self.last = time.monotonic()

    def update(self, count: int) -> None:
        """Count finished samples and show the progress when it is due.

        Parameters
        ----------
        count : int
            Samples just finished.
        """
        self.done += count
        self.new += count
        now = time.monotonic()
        if self.tty or now - self.last >= self.interval or self.done >= self.total:
            self.last = now
            rate = self.new / max(now - self.start, 1e-9)
            eta = (self.total - self.done) / rate if rate > 0 else float('inf')
            line = (f'sweep: {self.done}/{self.total} samples, {rate:.2f} samples/s, '
                    f'ETA {eta:.0f} s')
            print(('\r' + line) if self.tty else line, end='' if self.tty else '\n',
                  file=self.stream, flush=True)

    def close(self) -> None:
        """End the rewritten progress line on a terminal."""
        if self.tty:
            print(file=self.stream)


def chunks(todo, size: int) -> list:
    """Consecutive runs of ``todo`` (sorted samples), each at most ``size`` long.

    Parameters
    ----------
    todo : list of int
        The samples to run, sorted.
    size : int
        Samples per chunk.

    Returns
    -------
    list of list of int
        The chunks, in order.
    """
    return [todo[i:i + size] for i in range(0, len(todo), size)]


def _warm() -> int:
    """Load the compiled closed loop from numba's on-disk cache, once per worker process."""
    from pneu_fuzzy_controller.fuzzy_pd import FuzzyPD
    from pneu_offline import closed_loop
    from pneu_plant.model import PlantParams

    closed_loop.simulate(PlantParams.default(), FuzzyPD.default(), 0.1, 0.002)
    return os.getpid()


def _host_cores() -> int:
    return os.cpu_count() or 1


def numba_threads(client) -> dict:
    """numba's threads for each worker: a host's cores shared out over the Dask threads of all
    its workers, so ``prange`` and Dask together do not oversubscribe it.

    Parameters
    ----------
    client : distributed.Client
        A client of the cluster.

    Returns
    -------
    dict
        {worker address: threads (>= 1)}.
    """
    workers = client.scheduler_info(n_workers=-1)['workers']
    cores = client.run(_host_cores)
    per_host = {}
    for info in workers.values():
        per_host[info['host']] = per_host.get(info['host'], 0) + info['nthreads']
    return {address: max(1, cores.get(address, 1) // per_host[info['host']])
            for address, info in workers.items()}


@contextlib.contextmanager
def local_cluster(workers: int | None):
    """A new ``LocalCluster`` of ``workers`` single-threaded processes under ``QUIET_DASK``,
    closed on exit.

    Parameters
    ----------
    workers : int or None
        Its processes (None or 0: one per core).

    Yields
    ------
    distributed.LocalCluster
        The cluster, running for the ``with`` block.
    """
    import dask
    from distributed import LocalCluster

    # Only around the start: scheduler, nanny and workers read these settings then (the nanny
    # keeps its copy for a restarted worker), and the caller's own config stays as it was.
    with dask.config.set(QUIET_DASK):
        cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                               processes=True, dashboard_address=None,
                               silence_logs=logging.ERROR)
    with cluster:
        yield cluster


@contextlib.contextmanager
def client_for(workers: int | None, scheduler: str | None):
    """A Dask client: of the cluster at ``scheduler``, or of a new ``local_cluster`` of
    ``workers`` processes, closed on exit.

    Parameters
    ----------
    workers : int or None
        Processes of the new ``LocalCluster`` (None or 0: one per core); ignored with
        ``scheduler``.
    scheduler : str or None
        Address of an existing Dask scheduler (``tcp://host:8786``).

    Yields
    ------
    distributed.Client
        The client, open for the ``with`` block.
    """
    from distributed import Client

    if scheduler:
        with Client(scheduler, timeout='30s') as client:
            yield client
        return
    with local_cluster(workers) as cluster, Client(cluster) as client:
        yield client


def run(ctx: Context, out, workers: int | None = None, scheduler: str | None = None,
        chunk_size: int = DEFAULT_CHUNK, stream=None) -> pd.DataFrame:
    """Run every sample of ``ctx.spec`` not yet in ``out``; return the whole dataset.

    Parameters
    ----------
    ctx : Context
        The spec's shared inputs (``evaluate.context``).
    out : path-like
        The sweep folder (created; a rerun resumes it).
    workers : int, optional
        0: run the chunks in this process, without Dask. Otherwise the processes of the
        embedded ``LocalCluster`` (default: one per core); ignored with ``scheduler``.
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:8786``) to run on instead.
    chunk_size : int
        Samples per task.
    stream : file, optional
        Where progress goes (default: stderr).

    Returns
    -------
    pandas.DataFrame
        The dataset, one row per sample (columns: ``evaluate.columns``).
    """
    out = Path(out)
    with ResultsLock(out, 'a sweep'):
        claim(out, ctx)
        done = finished(out)
        todo = [i for i in range(ctx.spec.rows) if i not in done]
        progress = Progress(ctx.spec.rows, len(done), stream)
        if todo:
            unit = ctx.spec.unit_draws()
            tasks = [(chunk, unit[chunk]) for chunk in chunks(todo, chunk_size)]
            if workers == 0 and not scheduler:
                for samples, rows in tasks:
                    progress.update(write_part(out, evaluate_chunk(ctx, samples, rows)))
            else:
                _run_on_dask(ctx, out, tasks, workers, scheduler, progress)
        progress.close()
        return read_dataset(out)


def _run_on_dask(ctx, out, tasks, workers, scheduler, progress) -> None:
    from distributed import as_completed

    with client_for(workers, scheduler) as client:
        client.run(_warm)
        progress.restart()  # the rate and ETA of the samples, not of the cluster's start
        threads = numba_threads(client)
        shared = client.scatter(ctx, broadcast=True)
        # Keys name the spec too: a shared scheduler must never hand back another sweep's chunk.
        tag = hashlib.sha256(json.dumps(json_safe(ctx.spec.canonical()),
                                        sort_keys=True).encode()).hexdigest()[:12]
        futures = [client.submit(evaluate_chunk, shared, samples, np.asarray(rows), threads,
                                 key=f'sweep-{tag}-{samples[0]}-{samples[-1]}', retries=2)
                   for samples, rows in tasks]
        for future in as_completed(futures):
            progress.update(write_part(out, future.result()))
            future.release()
        shared.release()  # before the workers go, or the scheduler logs it as data lost
