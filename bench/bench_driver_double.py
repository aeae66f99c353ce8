"""The project's controller and experiment against the driver double in real time: how much of
the loop a driver written outside the project gets answered (issue 21's last target).

    python bench/bench_driver_double.py [--duration S] [--priority N] [--driver-priority N]
        [--transport udp|host] [--experiment-arg NAME:=VALUE]...

Starts, as docs/physical-rig.md runs a physical rig, one after the other:

1. the driver double (``ros2 run pneu_contract driver_double``, its defaults: 1 kHz sampled in
   real time on its own clock, 0.1 ms jitter, best-effort streams, the contract's fail-safe;
   normal scheduling, or SCHED_FIFO ``--driver-priority`` set from outside, as ``chrt`` would);
2. the controller at SCHED_FIFO ``--priority`` (10, as bench/run_all.py starts plant and
   controller for bench_realtime.py; skipped with a log line where the system does not permit
   it);
3. the experiment recording 3 trials of ``--duration`` (``rig:=physical``,
   ``operator_prompt:=false``, ``analyze:=false``; its loop limits at their defaults, so each
   trial's status is the one a lab would get).

All three talk over UDP only (``--transport udp``, the default: the environment
docs/physical-rig.md gives a driver), or over the host's default transports with shared memory
(``--transport host``, as bench_realtime.py runs the emulator). Per trial it reports what the
experiment wrote to trials.csv: states answered (the recorder's view), the driver's p99 loop
latency (the worst of its /diagnostics periods), samples skipped, watchdog trips, the state
rate and the status; then whether every trial answered at least 99.9 % of its states, and the
CPU time of the double and the controller per 1 ms sample period over the experiment's run
(bench/cpu.py, from /proc; both tick throughout). The ROS domain is this run's own
(bench_lockstep.own_domain); every node is started with tools/launch_graph.py's ``ros2_run``
(its own process group, SIGTERM when this process dies) and stopped at the end however the run
ends. ``measure`` returns the figures, ``lines`` renders them; ``main`` returns the figures
(bench/run_all.py writes them into docs/benchmarks.md).
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / 'tools'))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_lockstep import UDP_ONLY, design_file, load, own_domain  # noqa: E402
from bench_realtime import TARGETS, verdict  # noqa: E402
from cpu import process_cpu, scheduling_policy  # noqa: E402
from launch_graph import ros2_run, stop  # noqa: E402

from pneu_contract import contract  # noqa: E402
from pneu_runtime.status import ExitStatus  # noqa: E402

# (m [kg], Ps [MPa], d [m]). The double has one piston (25 mm, 5.5 kg) at a 0.4 MPa supply
# whatever the factors say; Ps is its supply because a chamber above the supply a trial sets
# fails that trial (pneu_contract.plausibility).
DESIGN = ((3.0, 0.4, 0.025), (5.0, 0.4, 0.025), (10.0, 0.4, 0.025))
TRANSPORTS = ('udp', 'host')
READY = ('driver double up', 'controller up')  # the two nodes' first log lines
POLL = 0.2  # [s] between the CPU samples while the experiment runs


def wait_ready(log_path: Path, nodes: dict, timeout: float) -> None:
    """Return once the nodes' log holds every ``READY`` line; RuntimeError if a node exits
    first or ``timeout`` [s] passes."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if all(line in log_path.read_text(errors='replace') for line in READY):
            return
        for role, process in nodes.items():
            if process.poll() is not None:
                raise RuntimeError(f'the {role} exited with {process.returncode} before it was '
                                   f'up; see {log_path}')
        time.sleep(POLL)
    raise RuntimeError(f'the nodes were not up within {timeout:g} s; see {log_path}')


def set_fifo(pid: int, priority: int) -> None:
    """Every thread of process ``pid`` at SCHED_FIFO ``priority``, as ``chrt -a -f -p`` sets a
    driver that has no option for it. Where the system does not permit it the process keeps its
    policy: the policies sampled during the run report what it got."""
    try:
        for thread in os.listdir(f'/proc/{pid}/task'):
            os.sched_setscheduler(int(thread), os.SCHED_FIFO, os.sched_param(priority))
    except OSError:
        pass


def follow(experiment, nodes: dict, timeout: float) -> tuple[dict, dict, float]:
    """Wait for ``experiment`` to end, sampling the CPU time of the ``nodes`` and every
    process's scheduling policy; (CPU [s] spent by each node, policies, wall time [s])."""
    start = time.monotonic()
    first = {role: process_cpu(process.pid) for role, process in nodes.items()}
    last, policies, sampled = dict(first), {}, start
    everyone = {**nodes, 'experiment': experiment}
    while experiment.poll() is None:
        if time.monotonic() - start > timeout:
            raise RuntimeError(f'the experiment did not end within {timeout:g} s')
        # the wall time of the last sample: the CPU is divided by the time it was spent in
        last, sampled = {role: process_cpu(process.pid) for role, process in nodes.items()}, \
            time.monotonic()
        policies.update((role, scheduling_policy(process.pid))
                        for role, process in everyone.items() if process.poll() is None)
        time.sleep(POLL)
    return {role: last[role] - first[role] for role in nodes}, policies, sampled - start


def trial_rows(path: Path) -> list[dict]:
    """The experiment's trials.csv as the figures of each trial (see ``measure``)."""
    def number(text: str) -> float:
        return float(text) if text else math.nan

    with path.open(newline='') as stream:
        return [{'trial': int(row['trial']), 'answered': number(row['answered']),
                 'latency_p99_ms': 1e3 * number(row['latency_p99']),
                 'skipped_ticks': number(row['skipped_ticks']),
                 'watchdog_trips': number(row['watchdog_trips']),
                 'state_rate_hz': number(row['state_rate']), 'status': row['status']}
                for row in csv.DictReader(stream)]


def measure(duration: float = 3.0, priority: int = 10, transport: str = 'udp',
            experiment_args=(), driver_priority: int = 0, timeout: float = 150.0) -> dict:
    """The controller and the experiment against the driver double in real time.

    Parameters
    ----------
    duration : float
        Time recorded per trial [s] (the driver's clock); 3 trials.
    priority : int
        The controller's SCHED_FIFO priority (0: normal scheduling).
    transport : str
        'udp': Fast DDS over UDPv4 only (docs/physical-rig.md); 'host': the host's default
        transports (shared memory too).
    experiment_args : sequence of str
        Extra ``NAME:=VALUE`` parameters of the experiment.
    driver_priority : int
        The double's SCHED_FIFO priority, set from outside once it is up (0: as it starts,
        normal scheduling).
    timeout : float
        Longest wall time of the experiment [s].

    Returns
    -------
    dict
        ``load_before``, ``load_after`` (load averages, 1/5/15 min), ``domain`` (ROS_DOMAIN_ID),
        ``transport``, ``priority``, ``driver_priority``, ``duration`` [s], ``folder``
        (design, logs, results), ``exit_status`` (the experiment's), ``wall_s`` [s] (the
        experiment's run), ``policies`` {role: scheduling policy}, ``cpu_us`` {'driver',
        'controller': CPU time per 1 ms sample period [us] over the experiment's run},
        ``trials`` (one dict per row of trials.csv: ``trial``, ``answered`` [1],
        ``latency_p99_ms`` [ms], ``skipped_ticks``, ``watchdog_trips``, ``state_rate_hz``
        [Hz], ``status``) and ``met`` (every trial answered at least 99.9 % of its states).

    Raises
    ------
    RuntimeError
        A node that did not come up, an experiment that did not end in ``timeout`` or ended
        with a status other than done (0) or done with failed trials (4).
    """
    own_domain()
    env = {**os.environ, **(UDP_ONLY if transport == 'udp' else {})}
    folder = Path(tempfile.mkdtemp(prefix='bench_driver_double_'))
    figures = {'load_before': load(), 'domain': os.environ['ROS_DOMAIN_ID'],
               'transport': transport, 'priority': priority,
               'driver_priority': driver_priority, 'duration': duration,
               'folder': str(folder)}
    nodes, experiment = {}, None
    with (folder / 'nodes.log').open('ab') as log, \
            (folder / 'experiment.log').open('ab') as output:
        try:
            nodes['driver'] = ros2_run('pneu_contract', 'driver_double', log=log, env=env)
            nodes['controller'] = ros2_run('pneu_fuzzy_controller', 'controller', '-p',
                                           f'realtime_priority:={priority}', log=log, env=env)
            wait_ready(folder / 'nodes.log', nodes, timeout=60.0)
            if driver_priority:
                set_fifo(nodes['driver'].pid, driver_priority)
            experiment = ros2_run(
                'pneu_experiment', 'experiment', '-p', 'rig:=physical',
                '-p', 'operator_prompt:=false', '-p', 'analyze:=false',
                '-p', f'design:={design_file(folder, DESIGN)}',
                '-p', f'duration:={float(duration)}', '-p', f'results_dir:={folder / "results"}',
                *(a for arg in experiment_args for a in ('-p', arg)), log=output, env=env)
            cpu, figures['policies'], figures['wall_s'] = follow(experiment, nodes, timeout)
        finally:
            for process in [experiment, *nodes.values()]:
                if process is not None:
                    stop(process)
    figures['exit_status'] = experiment.returncode
    if experiment.returncode not in (ExitStatus.OK, ExitStatus.FAILED_TRIALS):
        tail = (folder / 'experiment.log').read_text(errors='replace')[-2000:]
        raise RuntimeError(f'the experiment exited with {experiment.returncode}:\n{tail}')
    ticks = figures['wall_s'] * contract.NOMINAL_STATE_RATE  # the double samples throughout
    figures['cpu_us'] = {role: seconds / ticks * 1e6 for role, seconds in cpu.items()}
    figures['trials'] = trial_rows(folder / 'results' / 'trials.csv')
    figures['met'] = bool(figures['trials']) and all(
        verdict('answered', trial['answered']) == 'met' for trial in figures['trials'])
    figures['load_after'] = load()
    return figures


def lines(figures: dict) -> list[str]:
    """The figures of ``measure`` as markdown lines.

    Parameters
    ----------
    figures : dict
        ``measure``'s result, or {'error': why} (bench/run_all.py's ``_guarded``).

    Returns
    -------
    list of str
        The conditions, a table of the trials, the target's verdict and the CPU per sample.
    """
    if 'error' in figures:
        return [f'- {figures["error"]}']
    policies = figures['policies']
    transport = ('Fast DDS over UDPv4 only (docs/physical-rig.md)'
                 if figures['transport'] == 'udp' else 'the host\'s default Fast DDS transports')
    found = [f'The driver double (`ros2 run pneu_contract driver_double`, its defaults; '
             f'{policies.get("driver", "?")}'
             + (f' set from outside at priority {figures["driver_priority"]}'
                if figures['driver_priority'] else '')
             + f') with the controller (realtime_priority {figures["priority"]}: '
             f'{policies.get("controller", "?")}) and the experiment '
             f'({policies.get("experiment", "?")}) recording '
             f'(`rig:=physical`, its default loop limits) {len(figures["trials"])} trials x '
             f'{figures["duration"]:g} s in {figures["wall_s"]:.0f} s, {transport}; load '
             f'{figures["load_before"]} before, {figures["load_after"]} after; experiment exit '
             f'status {figures["exit_status"]}:', '',
             '| trial | answered | p99 latency (driver) | skipped | watchdog trips | state rate '
             '| status |', '|' + ' --- |' * 7]
    found += [f'| {t["trial"]} | {100 * t["answered"]:.3f} % | {t["latency_p99_ms"]:.3f} ms '
              f'| {t["skipped_ticks"]:g} | {t["watchdog_trips"]:g} | {t["state_rate_hz"]:.1f} Hz '
              f'| {t["status"]} |' for t in figures['trials']]
    cpu = figures['cpu_us']
    found += ['', f'Target (issue 21): at least {100 * TARGETS["answered"][0]:g} % answered in '
              'every trial: ' + ('**met**' if figures['met'] else '**NOT met**') + '. CPU per '
              f'1 ms sample period over the run: the double {cpu["driver"]:.0f} us, the '
              f'controller {cpu["controller"]:.0f} us.']
    return found


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--duration', type=float, default=3.0,
                        help='time recorded per trial [s] (default 3)')
    parser.add_argument('--priority', type=int, default=10,
                        help='the controller\'s SCHED_FIFO priority (0: normal; default 10)')
    parser.add_argument('--transport', choices=TRANSPORTS, default='udp',
                        help='udp: UDPv4 only, as docs/physical-rig.md (default); host: the '
                             'host\'s default transports, shared memory too')
    parser.add_argument('--experiment-arg', action='append', default=[],
                        help='extra -p NAME:=VALUE for the experiment (repeatable)')
    parser.add_argument('--driver-priority', type=int, default=0,
                        help='SCHED_FIFO priority set on the double once it is up (default 0: '
                             'normal scheduling, as it starts)')
    options = parser.parse_args(argv)
    if not 0.5 <= options.duration <= 60.0:
        parser.error(f'--duration {options.duration:g} s must be in [0.5, 60] s')
    for name in ('priority', 'driver_priority'):
        if not 0 <= getattr(options, name) <= 98:
            parser.error(f'--{name.replace("_", "-")} {getattr(options, name)} must be in '
                         '[0, 98]')
    figures = measure(options.duration, options.priority, options.transport,
                      options.experiment_arg, options.driver_priority)
    print('\n'.join(lines(figures)), flush=True)
    return figures


if __name__ == '__main__':
    try:
        main()
    except RuntimeError as error:
        sys.exit(f'bench_driver_double: {error}')  # one line, exit status 1
    sys.exit(ExitStatus.OK)
