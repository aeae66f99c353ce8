"""Lockstep throughput of the node graph against the bare ping-pong floor, in one run.

    python bench/bench_lockstep.py [--design KIND|CSV] [--duration S] [--alone-seconds S]

Measures, one after the other on this machine:

1. the ping-pong floor (bench/pingpong.py) with the rig's loop (``waitset``) and with a
   SingleThreadedExecutor (``executor``, rclpy's usual way);
2. plant + controller alone (lockstep, a setpoint published): ticks per second from the plant's
   /diagnostics ('state rate [Hz]'), median over the periods;
3. the experiment recording a design (as ``make run``, ``analyze:=false``), and again with a
   recorder window the plant never reaches (``record_window:=10.0``: the cost of the lossless
   lockstep's holds is the difference): ticks per second
   as recorded (each trial's states over the recorder's receive times of its first and last
   state, from the MCAP files; the plant runs on past a window while the recorder catches up,
   so its own rate can be higher), the plant's rate while it ticks, and plant time over the
   experiment's wall time (x real time, with start-up and the work between trials).

The target: lockstep >= 0.8 x the ping-pong rate of the same loop style, with and without the
experiment. The graph's processes are started with ``ros2 run`` (the installed packages: run
``make setup`` after changing the sources). Helpers here are shared with bench_realtime.py.
``main`` returns the figures (bench/run_all.py writes them into docs/benchmarks.md).
"""

from __future__ import annotations

import argparse
import os
import random
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / 'tools'))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from cpu import process_cpu, scheduling_policy  # noqa: E402
from launch_graph import ros2_run, stop  # noqa: E402
from pingpong import measure as pingpong  # noqa: E402

PLANT_STATUS = 'pneu_plant: valve driver'
CONTROLLER_STATUS = 'pneu_fuzzy_controller: controller'
DEFAULT_DESIGN = ((3.0, 0.6, 0.025), (10.0, 0.4, 0.05), (5.0, 0.2, 0.006))  # (m, Ps, d)


def load() -> str:
    """The load averages (1, 5, 15 min) as text."""
    return ' '.join(f'{value:.2f}' for value in os.getloadavg())


# Fast DDS over UDP only, discovery by the static peer 127.0.0.1 (on LOCALHOST rmw_fastrtps adds
# shared memory whatever the transports say): docs/physical-rig.md, as tests/conftest.py runs.
UDP_ONLY = {'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4', 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET',
            'ROS_STATIC_PEERS': '127.0.0.1'}


def own_domain() -> None:
    """A ROS domain of this run's own (the graph's processes inherit it)."""
    os.environ.setdefault('ROS_DOMAIN_ID', str(random.randint(100, 199)))


def design_file(folder: Path, runs=DEFAULT_DESIGN) -> Path:
    """A design CSV of ``runs`` (m [kg], Ps [MPa], d [m])."""
    path = folder / 'design.csv'
    lines = ['trial,m,Ps,d'] + [f'{i},{m},{ps},{d}' for i, (m, ps, d) in enumerate(runs, 1)]
    path.write_text('\n'.join(lines) + '\n')
    return path


class Diagnostics:
    """The plant's /diagnostics as this process receives them: (monotonic time, level,
    summary, values, CPU time [s] of each process in ``pids`` at receipt); the controller's in
    ``controller_statuses``."""

    def __init__(self):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from std_msgs.msg import Float64

        from pneu_contract import messages

        rclpy.init()
        self.node = rclpy.create_node('bench_diagnostics')
        self.statuses = []
        self.controller_statuses = []
        self.pids = {}  # role -> pid of a graph process whose CPU time is sampled
        self.policies = {}  # role -> its scheduling policy when last sampled
        self.node.create_subscription(messages.DiagnosticArray, messages.DIAGNOSTICS_TOPIC,
                                      self.diagnostics_callback, 50)
        self.setpoint = self.node.create_publisher(Float64, messages.SETPOINT_TOPIC,
                                                   messages.SETPOINT_QOS)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.running = True
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        while self.running:
            self.executor.spin_once(timeout_sec=0.1)

    def diagnostics_callback(self, message):
        from pneu_contract import messages

        for name, level, summary, values in messages.diagnostics_values(message):
            if name == PLANT_STATUS:
                pids = list(self.pids.items())
                cpu = {role: process_cpu(pid) for role, pid in pids}
                self.policies.update((role, scheduling_policy(pid)) for role, pid in pids)
                self.statuses.append((time.monotonic(), level, summary, values, cpu))
            elif name == CONTROLLER_STATUS:
                self.controller_statuses.append((time.monotonic(), level, summary, values))

    def since(self, start: float, controller: bool = False) -> list:
        return [s for s in (self.controller_statuses if controller else self.statuses)
                if s[0] >= start]

    def wait_for(self, condition, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if any(condition(s) for s in self.statuses):
                return True
            time.sleep(0.1)
        return False

    def close(self):
        import rclpy

        self.running = False
        self.thread.join()
        self.node.destroy_node()
        rclpy.shutdown()


def periodic(statuses) -> list:
    """The end-of-period statuses (not the interim one a watchdog trip publishes)."""
    return [s for s in statuses if 'interim' not in s[3]]


COMPOSED = 'plant+controller'  # the role of the emulated_rig process (both nodes in one)
FORMS = ('composed', 'two-processes')  # of plant and controller: --form


def start_peers(clock_mode: str, log, plant_args=(), controller_args=(), diagnostics=None,
                composed: bool = False):
    """Plant and controller (their CPU time sampled by ``diagnostics`` if given): two processes,
    or with ``composed`` one (``ros2 run pneu_bringup emulated_rig``, each node's arguments
    addressed to it: ``-p plant:NAME:=VALUE``)."""
    if composed:
        args = [*_addressed('plant', ['-p', f'clock_mode:={clock_mode}', *plant_args]),
                *_addressed('controller', controller_args)]
        peers = {COMPOSED: ros2_run('pneu_bringup', 'emulated_rig', *args, log=log)}
    else:
        peers = {'plant': ros2_run('pneu_plant', 'plant', '-p', f'clock_mode:={clock_mode}',
                                   *plant_args, log=log),
                 'controller': ros2_run('pneu_fuzzy_controller', 'controller',
                                        *controller_args, log=log)}
    if diagnostics is not None:
        diagnostics.pids.clear()
        diagnostics.pids.update((role, process.pid) for role, process in peers.items())
    return list(peers.values())


def _addressed(node: str, args) -> list:
    """``-p NAME:=VALUE`` arguments as ``-p NODE:NAME:=VALUE``."""
    return [f'{node}:{arg}' if previous == '-p' else arg
            for previous, arg in zip(['', *args], args, strict=False)]


def stop_all(processes) -> None:
    for process in processes:
        stop(process)


EXPERIMENT = ['ros2', 'run', 'pneu_experiment', 'experiment']


def run_experiment(design: str, duration: float, results: Path, timeout: float = 3600.0,
                   diagnostics=None):
    """Run the experiment to its end; return (exit status, wall time [s], its output).
    ``EXPERIMENT`` is the command (``--experiment SCRIPT`` replaces it, to measure a change);
    ``diagnostics`` (if given) samples its CPU time."""
    started = time.monotonic()
    with subprocess.Popen([*EXPERIMENT, '--ros-args',
                           '-p', f'design:={design}', '-p', f'duration:={float(duration)}',
                           '-p', f'results_dir:={results}', '-p', 'analyze:=false'],
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                          text=True) as process:
        if diagnostics is not None:
            diagnostics.pids['experiment'] = process.pid
        try:
            output, _ = process.communicate(timeout=timeout)
        finally:
            if diagnostics is not None:
                diagnostics.pids.pop('experiment', None)
    return process.returncode, time.monotonic() - started, output


def experiment_on_graph(clock_mode: str, log, plant_args, controller_args, design: str,
                        duration: float, results: Path, diagnostics, composed: bool = False):
    """Start plant and controller (``composed``: in one process), run the experiment on them,
    stop them; return (exit status, wall time [s], output, the plant's /diagnostics statuses
    during the experiment)."""
    peers = start_peers(clock_mode, log, plant_args, controller_args, diagnostics, composed)
    try:
        time.sleep(2.0)
        start = time.monotonic()
        status, wall, output = run_experiment(design, duration, results,
                                              diagnostics=diagnostics)
        return status, wall, output, diagnostics.since(start)
    finally:
        stop_all(peers)


def recorded_rates(mcap_folder: Path) -> list[float]:
    """Each trial's states per second of the recorder's clock (first to last state)."""
    from mcap.reader import make_reader

    rates = []
    for path in sorted(mcap_folder.glob('*.mcap')):
        with path.open('rb') as stream:
            times = [message.log_time for _, channel, message in
                     make_reader(stream).iter_messages()
                     if channel.topic.endswith('piston/joint_states')]
        if len(times) > 1:
            rates.append((len(times) - 1) / ((times[-1] - times[0]) * 1e-9))
    return rates


def ticking_rates(statuses) -> list[float]:
    """The plant's state rate [Hz] of each period it ticked throughout (active at both ends)."""
    rates = []
    ordered = periodic(statuses)
    for before, after in zip(ordered, ordered[1:], strict=False):
        if before[3].get('lifecycle state') == after[3].get('lifecycle state') == 'active':
            rates.append(float(after[3]['state rate [Hz]']))
    return rates


def alone(diagnostics: Diagnostics, seconds: float, clock_mode: str, log, plant_args=(),
          controller_args=(), composed: bool = False) -> list:
    """Plant and controller alone (``composed``: in one process) for ``seconds`` (setpoint
    0.1 m); their periodic statuses."""
    from pneu_contract import messages

    peers = start_peers(clock_mode, log, plant_args, controller_args, diagnostics, composed)
    try:
        start = time.monotonic()
        if not diagnostics.wait_for(lambda s: s[0] > start and s[3].get('lifecycle state')
                                    == 'active', timeout=60.0):
            raise RuntimeError('the plant did not start (see the nodes log)')
        diagnostics.setpoint.publish(messages.setpoint_message(0.1))
        time.sleep(1.5)  # the controller up and answering
        measured_from = time.monotonic()
        time.sleep(seconds)
        return periodic(diagnostics.since(measured_from))[1:]
    finally:
        stop_all(peers)


def add_graph_options(parser) -> None:
    parser.add_argument('--plant-arg', action='append', default=[],
                        help='extra -p NAME:=VALUE for the plant (repeatable)')
    parser.add_argument('--controller-arg', action='append', default=[],
                        help='extra -p NAME:=VALUE for the controller (repeatable)')
    parser.add_argument('--form', choices=FORMS, default=FORMS[0],
                        help='plant and controller composed in one process (ros2 run '
                             'pneu_bringup emulated_rig, the launch file\'s default for the '
                             'emulator) or as two processes (its composed:=false, the '
                             'physical rig\'s topology); default %(default)s')
    parser.add_argument('--experiment', default=None,
                        help='a Python script to run as the experiment node (to measure a '
                             'change to it); default: ros2 run pneu_experiment experiment')


def graph_arguments(options):
    """(plant -p arguments, controller -p arguments) of the options; sets EXPERIMENT."""
    if options.experiment:
        EXPERIMENT[:] = [sys.executable, options.experiment]
    return ([a for arg in options.plant_arg for a in ('-p', arg)],
            [a for arg in options.controller_arg for a in ('-p', arg)])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--design', default=None,
                        help='design kind or CSV (default: 3 trials of the paper\'s range)')
    parser.add_argument('--duration', type=float, default=8.0, help='plant time per trial [s]')
    parser.add_argument('--alone-seconds', type=float, default=6.0,
                        help='how long plant + controller alone are measured [s]')
    parser.add_argument('--pingpong-seconds', type=float, default=5.0)
    add_graph_options(parser)
    options = parser.parse_args(argv)
    own_domain()
    plant_args, controller_args = graph_arguments(options)
    folder = Path(tempfile.mkdtemp(prefix='bench_lockstep_'))
    print(f'load before: {load()}  (ROS_DOMAIN_ID {os.environ["ROS_DOMAIN_ID"]}, logs in '
          f'{folder})')
    floor = {style: pingpong(style, options.pingpong_seconds)[0]
             for style in ('waitset', 'executor')}
    print(f'ping-pong: {floor["waitset"]:.0f} round trips/s with the rig\'s loop (waitset), '
          f'{floor["executor"]:.0f} with a SingleThreadedExecutor  (load {load()})')
    diagnostics = Diagnostics()
    log = (folder / 'nodes.log').open('ab')
    try:
        composed = options.form == 'composed'
        statuses = alone(diagnostics, options.alone_seconds, 'lockstep', log, plant_args,
                         controller_args, composed)
        rates = [float(s[3]['state rate [Hz]']) for s in statuses]
        alone_rate = statistics.median(rates)
        print(f'plant + controller: {alone_rate:.0f} ticks/s (median of {len(rates)} periods, '
              f'{min(rates):.0f}-{max(rates):.0f}) = {alone_rate / floor["waitset"]:.2f} x '
              f'ping-pong (target >= 0.8)  (load {load()})')
        design = options.design or str(design_file(folder))
        status, wall, output, statuses = experiment_on_graph(
            'lockstep', log, plant_args, controller_args, design, options.duration,
            folder / 'results', diagnostics, composed)
        if status != 0:
            print(output[-3000:])
            raise SystemExit(f'experiment exited with {status}')
        import pandas as pd

        trials = len(pd.read_csv(folder / 'results' / 'trials.csv'))
        recorded = recorded_rates(folder / 'results' / 'mcap')
        rate = statistics.median(recorded)
        ticking = statistics.median(ticking_rates(statuses))
        plant_time = trials * options.duration
        print(f'with the experiment recording: {rate:.0f} ticks/s as recorded (median of '
              f'{len(recorded)} trials, {min(recorded):.0f}-{max(recorded):.0f}) = '
              f'{rate / floor["waitset"]:.2f} x ping-pong (target >= 0.8); the plant ticked at '
              f'{ticking:.0f}/s; {trials} trials x {options.duration:g} s = {plant_time:g} s of '
              f'plant time in {wall:.1f} s: {plant_time / wall:.2f} x real time  '
              f'(load {load()})')
        # The recorder window's cost: the same run with a window the plant never reaches
        # (its holds removed; the acknowledgements still flow).
        # Without the holds the plant may outrun the recorder: trials then fail as incomplete
        # (exit 4), which is the window's point; their count is reported, not an error.
        status, wall_open, output, _ = experiment_on_graph(
            'lockstep', log, [*plant_args, '-p', 'record_window:=10.0'], controller_args,
            design, options.duration, folder / 'results_open', diagnostics, composed)
        if status not in (0, 4):
            print(output[-3000:])
            raise SystemExit(f'experiment (open window) exited with {status}')
        open_table = pd.read_csv(folder / 'results_open' / 'trials.csv')
        open_failed = int(open_table['status'].str.startswith('failed').sum())
        open_rate = statistics.median(recorded_rates(folder / 'results_open' / 'mcap'))
        print(f'recorder window: {plant_time / wall:.2f} x real time with the 0.1 s window, '
              f'{plant_time / wall_open:.2f} x with a 10 s one the plant never reaches; as '
              f'recorded {rate:.0f} against {open_rate:.0f} ticks/s; without the holds '
              f'{open_failed} of {len(open_table)} trials failed  (load {load()})')
    finally:
        log.close()
        diagnostics.close()
    return {'floor': floor, 'alone': alone_rate, 'recorded': rate, 'ticking': ticking,
            'real_time': plant_time / wall, 'real_time_open_window': plant_time / wall_open,
            'recorded_open_window': open_rate, 'failed_open_window': open_failed,
            'trials': trials, 'load': load(), 'form': options.form}


if __name__ == '__main__':
    main()
    sys.exit(0)
