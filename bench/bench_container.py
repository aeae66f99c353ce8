"""The realtime loop in containers against the same loop on the host, back to back in one run.

    python bench/bench_container.py [--trials N] [--duration S]

Runs the realtime graph twice with the same design (the first ``--trials`` runs of
bench_lockstep.DEFAULT_DESIGN, ``--duration`` s of plant time each, ``analyze:=false``):

1. in three containers of the image ``make image-test`` builds (localhost/pneu-rig:pypi), as
   docker/image_test.sh starts them: host network, the commands of docker/compose.yaml, the plant
   with ``clock_mode:=realtime``, plant and controller with compose's ``realtime_priority:=10``
   and the podman options that permit SCHED_FIFO here (``image_test.sh --realtime-options``);
2. on the host, as bench_realtime.py starts the graph (``ros2 run``, SCHED_FIFO 10).

Both runs use Fast DDS over UDP only with the static peer 127.0.0.1 (containers share no
/dev/shm, so the host run does without shared memory too) and a ROS domain of their own (96 and
97: outside the test sessions' 100-232 and image_test.sh's 98-99). For each run it reports the
plant's loop figures over its /diagnostics periods (bench_realtime.loop_figures), each node's
CPU per tick from /proc (a container's processes are host processes: bench/cpu.py samples them
alike) and as the nodes report it, and the plant's scheduling policy; for the containers also
whether the plant's log says SCHED_FIFO. Wall time about a minute.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_lockstep import (  # noqa: E402
    DEFAULT_DESIGN,
    UDP_ONLY,
    Diagnostics,
    design_file,
    experiment_on_graph,
    load,
)
from bench_realtime import loop_figures  # noqa: E402
from cpu import cpu_per_tick, reported  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
IMAGE = 'localhost/pneu-rig:pypi'
PODMAN = ['podman', '--runtime', 'runc']  # crun refuses this host's hybrid cgroups (issue 20)
DOMAINS = {'container': '96', 'host': '97'}
PRIORITY = ['-p', 'realtime_priority:=10']  # compose's, for the host run
FIFO_LOG = 'scheduling: SCHED_FIFO priority 10'
START_TIMEOUT = 60.0  # [s] from podman run to the plant's first active status
RIG_UID = 1000  # the image's user `rig`: the experiment writes the results folder as it


def _skip_reason() -> str | None:
    """Why the containers cannot run here (None when they can)."""
    if shutil.which('podman') is None:
        return 'podman is not installed'
    if subprocess.run([*PODMAN, 'image', 'exists', IMAGE]).returncode != 0:
        return f'no image {IMAGE}'
    return None


@contextlib.contextmanager
def _environment(values: dict):
    """``os.environ`` updated with ``values`` inside the block (the nodes started in it and
    this process's ROS participants take them), restored after it."""
    saved = {name: os.environ.get(name) for name in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def _realtime_options() -> list[str]:
    """The podman run options that let a node take SCHED_FIFO here, as image_test.sh's check
    of the plant uses them."""
    result = subprocess.run(['bash', str(ROOT / 'docker' / 'image_test.sh'),
                             '--realtime-options'], capture_output=True, text=True, timeout=120)
    if result.returncode != 0:
        raise RuntimeError(f'image_test.sh --realtime-options: {result.stderr.strip()}')
    return result.stdout.split('\n')[:-1]


def _compose_commands() -> dict:
    """{service: its command} of docker/compose.yaml."""
    import yaml

    services = yaml.safe_load((ROOT / 'docker' / 'compose.yaml').read_text())['services']
    return {name: service['command'] for name, service in services.items()}


class _Containers:
    """The containers of one run, all with this run's label; ``remove`` removes them all."""

    def __init__(self, label: str):
        self.label = label
        nofile = resource.getrlimit(resource.RLIMIT_NOFILE)[1]
        # Explicit ulimits within the hard limits: podman's defaults fail here (issue 20).
        self.common = ['--network', 'host', '--init', '--label', label,
                       '--ulimit', f'nofile={nofile}:{nofile}', '--ulimit', 'nproc=32768:32768',
                       '--env', f'ROS_DOMAIN_ID={DOMAINS["container"]}',
                       '--env', 'PYTHONUNBUFFERED=1',
                       '--env', 'TINI_KILL_PROCESS_GROUP=1',
                       *(a for name, value in UDP_ONLY.items()
                         for a in ('--env', f'{name}={value}'))]

    def start(self, name: str, arguments: list) -> tuple[str, int]:
        """Start a container; return (its name, the host pid of its node process)."""
        full = f'{self.label.replace("=", "-")}-{name}'
        started = subprocess.run([*PODMAN, 'run', '--detach', '--name', full, *self.common,
                                  *arguments], capture_output=True, text=True, timeout=60)
        if started.returncode:
            raise RuntimeError(f'podman run {name}: {started.stderr.strip()[-1000:]}')
        init = subprocess.run([*PODMAN, 'inspect', '-f', '{{.State.Pid}}', full],
                              capture_output=True, text=True, timeout=60).stdout.strip()
        # The node is the only child of the container's init (--init; ros2 run execs it).
        children = Path(f'/proc/{init}/task/{init}/children')
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            try:
                found = children.read_text().split()
            except OSError:  # init gone: the container exited
                found = []
            if found:
                return full, int(found[0])
            time.sleep(0.05)
        raise RuntimeError(f'{name}: no node process in its container within 10 s: '
                           f'{self.log(full)[-1000:]}')

    def log(self, full: str) -> str:
        # podman logs writes what the container wrote to stderr (the node's log) to stderr.
        return subprocess.run([*PODMAN, 'logs', full], stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True).stdout

    def remove(self) -> None:
        ids = subprocess.run([*PODMAN, 'ps', '-aq', '--filter', f'label={self.label}'],
                             capture_output=True, text=True).stdout.split()
        if ids:
            subprocess.run([*PODMAN, 'rm', '-f', '-t', '5', *ids], capture_output=True)


def _run_figures(status: int, statuses, controller_statuses, policies: dict,
                results: Path) -> dict:
    """One run's figures (see ``measure``)."""
    import pandas as pd

    table = results / 'trials.csv'
    rows = pd.read_csv(table) if table.is_file() else pd.DataFrame({'status': []})
    return {'status': status, 'trials': len(rows), 'ok': int((rows['status'] == 'ok').sum()),
            'loop': loop_figures(statuses), 'cpu': cpu_per_tick(statuses),
            'reported': {'plant': reported(statuses), 'controller': reported(
                controller_statuses)}, 'policies': dict(policies)}


def _in_containers(design: Path, duration: float, folder: Path) -> dict:
    """The graph in three containers; its figures, with ``options`` (the real-time options of
    plant and controller) and ``plant_log_fifo`` (the plant's log says SCHED_FIFO 10)."""
    options, commands = _realtime_options(), _compose_commands()
    results = folder / 'results-container'
    results.mkdir()
    shutil.copy(design, results / 'design.csv')
    os.chown(results, RIG_UID, RIG_UID)
    containers = _Containers(f'pneu-bench-container={os.getpid()}')
    with _environment({'ROS_DOMAIN_ID': DOMAINS['container'], **UDP_ONLY}):
        diagnostics = Diagnostics()
        try:
            plant, diagnostics.pids['plant'] = containers.start('plant', [
                *options, IMAGE, *commands['plant'], '-p', 'clock_mode:=realtime'])
            _, diagnostics.pids['controller'] = containers.start(
                'controller', [*options, IMAGE, *commands['controller']])
            if not diagnostics.wait_for(lambda s: s[3].get('lifecycle state') == 'active',
                                        START_TIMEOUT):
                raise RuntimeError(f'the plant did not start: {containers.log(plant)[-2000:]}')
            start = time.monotonic()
            experiment, diagnostics.pids['experiment'] = containers.start('experiment', [
                '--volume', f'{results}:/results', IMAGE, *commands['experiment'],
                '-p', 'design:=/results/design.csv', '-p', f'duration:={float(duration)}',
                '-p', 'analyze:=false'])
            status = int(subprocess.run([*PODMAN, 'wait', experiment], check=True, text=True,
                                        capture_output=True, timeout=600).stdout)
            diagnostics.pids.pop('experiment')
            plant_log = containers.log(plant)
            (folder / 'plant-container.log').write_text(plant_log)
            figures = _run_figures(status, diagnostics.since(start),
                                  diagnostics.since(start, controller=True),
                                  diagnostics.policies, results)
        finally:
            containers.remove()
            diagnostics.close()
    figures.update(options=' '.join(options), plant_log_fifo=FIFO_LOG in plant_log)
    return figures


def _on_host(design: Path, duration: float, folder: Path) -> dict:
    """The same graph on the host (bench_lockstep.experiment_on_graph); its figures."""
    results = folder / 'results-host'
    with _environment({'ROS_DOMAIN_ID': DOMAINS['host'], **UDP_ONLY}), \
            (folder / 'nodes-host.log').open('ab') as log:
        diagnostics = Diagnostics()
        try:
            start = time.monotonic()
            status, _, _, statuses = experiment_on_graph(
                'realtime', log, PRIORITY, PRIORITY, str(design), duration, results,
                diagnostics)
            return _run_figures(status, statuses, diagnostics.since(start, controller=True),
                               diagnostics.policies, results)
        finally:
            diagnostics.close()


def measure(trials: int = 2, duration: float = 3.0) -> dict:
    """The realtime graph in containers, then on the host, with the same design.

    Parameters
    ----------
    trials : int
        Runs of the design (1 to 3: the first of bench_lockstep.DEFAULT_DESIGN).
    duration : float
        Plant time per trial [s].

    Returns
    -------
    dict
        ``skip``: why nothing was measured (podman or the image missing; then no other key).
        Otherwise ``trials``, ``duration`` [s], ``load_before``, ``load_after`` (load averages
        as text), ``wall`` [s] (both runs), ``folder`` (the logs), and ``container`` and
        ``host``: each either ``error`` (why the run failed) or ``status`` (the experiment's
        exit status), ``trials`` and ``ok`` (rows of trials.csv, and those ok), ``loop``
        (bench_realtime.loop_figures: ``answered``, ``latency_p99_ms``,
        ``period_error_p99_ms``, ``skipped``, ...), ``cpu`` (role -> CPU per tick [us] from
        /proc, and ``total``; empty without a ticking period), ``reported`` (``plant``,
        ``controller``: the nodes' own ``cpu per tick [us]``, median of their periods),
        ``policies`` (role -> scheduling policy from /proc); ``container`` also ``options``
        (plant's and controller's real-time podman options) and ``plant_log_fifo`` (bool).
    """
    reason = _skip_reason()
    if reason:
        return {'skip': reason}
    folder = Path(tempfile.mkdtemp(prefix='bench_container_'))
    design = design_file(folder, DEFAULT_DESIGN[:trials])
    figures = {'trials': trials, 'duration': duration, 'load_before': load(),
               'folder': str(folder)}
    started = time.monotonic()
    for where, run in (('container', _in_containers), ('host', _on_host)):
        try:
            figures[where] = run(design, duration, folder)
        except Exception as error:  # a failed run is a result to report; the other still runs
            figures[where] = {'error': f'{type(error).__name__}: {error}'}
    figures.update(wall=time.monotonic() - started, load_after=load())
    return figures


def _row(where: str, run: dict) -> str:
    if 'error' in run:
        return f'| {where} | failed: {run["error"][:300]} |' + ' |' * 9
    loop, cpu, own = run['loop'], run['cpu'], run['reported']

    def us(value):
        return f'{value:.0f} us' if value == value else '-'  # NaN: no figure

    policy = run['policies'].get('plant', '?')
    if 'plant_log_fifo' in run:
        policy += ' (log: ' + ('SCHED_FIFO 10' if run['plant_log_fifo'] else 'no SCHED_FIFO') + ')'
    return (f'| {where} | {run["ok"]}/{run["trials"]} ok | {policy} '
            f'| {100 * loop["answered"]:.3f} % | {loop["latency_p99_ms"]:.3f} ms '
            f'| {loop["period_error_p99_ms"]:.3f} ms | {loop["skipped"]} '
            f'| {us(cpu.get("plant", float("nan")))} | {us(cpu.get("controller", float("nan")))} '
            f'| {us(cpu.get("experiment", float("nan")))} '
            f'| {us(own["plant"])} / {us(own["controller"])} |')


def lines(figures: dict) -> list[str]:
    """``measure``'s figures as Markdown lines for the benchmarks page.

    Parameters
    ----------
    figures : dict
        What ``measure`` returned.

    Returns
    -------
    list of str
        One line saying what to run when ``figures`` has ``skip``; else a line of the
        conditions and a table with a row for the containers and one for the host.
    """
    if 'skip' in figures:
        return [f'- not measured: {figures["skip"]} (`make image-test` installs podman and builds '
                f'{IMAGE})']
    container = figures['container']
    table = ['| run | trials | plant policy | answered | p99 latency | p99 period error '
             '| skipped ticks | CPU/tick plant | controller | experiment '
             '| as the nodes report (plant / controller) |', '|' + ' --- |' * 11,
             _row('3 containers', container), _row('host', figures['host'])]
    return [f'{figures["trials"]} trials x {figures["duration"]:g} s, realtime clock, plant and '
            'controller at SCHED_FIFO 10 where permitted; Fast DDS over UDP only (static peer '
            f'127.0.0.1) in both; the containers first, then the host; {figures["wall"]:.0f} s '
            f'in all, load {figures["load_before"]} before, {figures["load_after"]} after. '
            f'Container real-time options: `{container.get("options", "-")}`. CPU per tick from '
            '/proc over the periods the plant ticked throughout.', '', *table]


def main(argv=None) -> int:
    from pneu_runtime.status import ExitStatus

    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--trials', type=int, default=2, help='trials per run (1 to 3)')
    parser.add_argument('--duration', type=float, default=3.0, help='plant time per trial [s]')
    options = parser.parse_args(argv)
    if not 1 <= options.trials <= len(DEFAULT_DESIGN):
        print(f'bench_container: --trials = {options.trials}: must be 1 to '
              f'{len(DEFAULT_DESIGN)}', file=sys.stderr)
        return ExitStatus.USAGE
    if not 0.5 <= options.duration <= 60.0:
        print(f'bench_container: --duration = {options.duration} s: must be 0.5 to 60 s',
              file=sys.stderr)
        return ExitStatus.USAGE
    print('\n'.join(lines(measure(options.trials, options.duration))))
    return ExitStatus.OK


if __name__ == '__main__':
    sys.exit(main())
