"""Start the rig's node graph (plant, controller, experiment) and wait for the experiment to
finish: the host's stand-in for `ros2 launch pneu_bringup rig.launch.xml` (ros2 launch is not
on PyPI; the container has it).

    python tools/launch_graph.py --results results [--design FILE] [--duration S]
        [--clock-mode lockstep|realtime] [--confirm]

Every node is started as `ros2 run PKG EXE`, exactly as in the container; the plant's and
controller's output goes to RESULTS/nodes.log, the experiment's to this terminal. SIGINT or
SIGTERM stops all of them; when the experiment ends, the plant and controller are stopped. A peer
that exits early is reported once. The exit status is the experiment's (130 when interrupted).
"""

import argparse
import os
import signal
import subprocess
import sys
import time

STOP_TIMEOUT = 5.0  # [s] after SIGINT before SIGKILL
REALTIME_PRIORITY = 10  # SCHED_FIFO priority of plant and controller (bench/bench_realtime.py)


def ros2_run(package, executable, *ros_args, log=None, env=None):
    """Start `ros2 run PACKAGE EXECUTABLE --ros-args ...` in its own process group (output to
    ``log`` if given; ``env`` replaces the environment)."""
    command = ['ros2', 'run', package, executable]
    if ros_args:
        command += ['--ros-args', *ros_args]
    return subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT if log else None,
                            start_new_session=True, env=env)


def stop(process):
    """SIGINT, then SIGKILL if the node has not exited within STOP_TIMEOUT."""
    if process.poll() is not None:
        return process.returncode
    os.killpg(process.pid, signal.SIGINT)
    try:
        return process.wait(STOP_TIMEOUT)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        return process.wait()


def report_exited(peers, reported: set, log_name: str) -> None:
    """Say once (on stderr) of each peer that has exited; ``reported`` keeps their pids."""
    for peer in peers:
        if peer.poll() is not None and peer.pid not in reported:
            reported.add(peer.pid)
            print(f'launch_graph: {" ".join(peer.args[2:4])} exited with {peer.returncode}; see '
                  f'{log_name}', file=sys.stderr)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--results', default='results', help='results folder (default results)')
    parser.add_argument('--design', default='full_factorial',
                        help='design kind or CSV file of runs in actual units')
    parser.add_argument('--duration', type=float, default=8.0, help='seconds per trial')
    parser.add_argument('--clock-mode', default='lockstep', choices=('lockstep', 'realtime'),
                        help="the plant's clock (default lockstep)")
    parser.add_argument('--confirm', action='store_true',
                        help='run the desirability optimum as one more trial after the analysis')
    options = parser.parse_args(argv)
    os.makedirs(options.results, exist_ok=True)
    logs = open(os.path.join(options.results, 'nodes.log'), 'ab')  # noqa: SIM115
    # SCHED_FIFO for the loop's two ends where permitted (each logs one line where not): the
    # realtime loop meets its targets with it, and lockstep runs at the ping-pong rate.
    peers = [ros2_run('pneu_plant', 'plant', '-p', f'clock_mode:={options.clock_mode}',
                      '-p', f'realtime_priority:={REALTIME_PRIORITY}', log=logs),
             ros2_run('pneu_fuzzy_controller', 'controller',
                      '-p', f'realtime_priority:={REALTIME_PRIORITY}', log=logs)]
    experiment = ros2_run('pneu_experiment', 'experiment',
                          '-p', f'results_dir:={options.results}',
                          '-p', f'design:={options.design}',
                          '-p', f'duration:={float(options.duration)}',
                          '-p', f'confirm:={str(options.confirm).lower()}')

    def forward(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, forward)
    status = 1
    reported = set()
    try:
        while experiment.poll() is None:
            report_exited(peers, reported, logs.name)
            time.sleep(0.2)
        status = experiment.returncode
    except KeyboardInterrupt:
        stop(experiment)
        status = 130
    finally:
        for peer in peers:
            stop(peer)
        logs.close()
    return status


if __name__ == '__main__':
    sys.exit(main())
