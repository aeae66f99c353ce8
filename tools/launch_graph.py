"""Start the rig's node graph as src/pneu_bringup/launch/rig.launch.xml defines it and wait for
the experiment to finish: the host's stand-in for `ros2 launch pneu_bringup rig.launch.xml`
(ros2 launch is not on PyPI; the container has it).

    python tools/launch_graph.py --results results [--design FILE] [--duration S]
        [--clock-mode lockstep|realtime] [--confirm] [--rig physical] ...

The options are the launch file's arguments (`--clock-mode X` is `clock_mode:=X`), with its
defaults; its nodes, their parameters and the `if` on the rig are read from the installed file,
and each node is started as `ros2 run PKG EXE --ros-args ...`, as in the container. The
experiment's output goes to this terminal, the other nodes' to RESULTS/nodes.log. SIGINT or
SIGTERM stops all of them; when the experiment ends, the others are stopped; if this launcher is
killed, its nodes get SIGTERM from the kernel (a parent-death signal), so none is left behind. A
node that exits early is reported once. The exit status is the experiment's (130 when
interrupted, 2 for a bad option).
"""

import argparse
import ctypes
import os
import signal
import subprocess
import sys
import time

from pneu_bringup import graph as launch
from pneu_runtime.status import ExitStatus

STOP_TIMEOUT = 5.0  # [s] after SIGINT before SIGKILL
# SIGTERM rather than SIGKILL when the launcher dies: each node stops as on SIGINT (the
# experiment leaves its trial to be run again and exits 130, the plant and the controller leave
# the DDS graph at once), so the next run's one-rig check meets no /plant of a dead graph that
# lingers until its lease ends, as a SIGKILLed node's does. The nodes handle SIGTERM within their
# loops' periods (tests/test_launch_graph.py checks that all are gone within seconds).
DEATH_SIGNAL = signal.SIGTERM
PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
# Looked up here, not in the forked child (which only calls it, before exec).
_PRCTL = ctypes.CDLL(None, use_errno=True).prctl
_PRCTL.argtypes = (ctypes.c_int, ctypes.c_ulong)


def _die_with(parent_pid: int):
    """preexec_fn: the child gets DEATH_SIGNAL when its parent dies. It survives the exec of
    tools/bin/ros2 and its execv of the node's script (no set-uid), so the node process itself
    gets it."""
    def preexec():
        if _PRCTL(PR_SET_PDEATHSIG, DEATH_SIGNAL) != 0:
            raise OSError(ctypes.get_errno(), 'prctl(PR_SET_PDEATHSIG)')
        if os.getppid() != parent_pid:  # the parent died before prctl: no signal will come
            os.kill(os.getpid(), DEATH_SIGNAL)
    return preexec


def ros2_run(package, executable, *ros_args, log=None, env=None):
    """Start `ros2 run PACKAGE EXECUTABLE --ros-args ...` in its own process group (output to
    ``log`` if given; ``env`` replaces the environment). The node gets SIGTERM when the thread
    that started it ends (Linux ties the parent-death signal to the thread): start nodes from
    the main thread."""
    command = ['ros2', 'run', package, executable]
    if ros_args:
        command += ['--ros-args', *ros_args]
    return subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT if log else None,
                            start_new_session=True, env=env,
                            # (safe beside threads: the child makes system calls only, no locks)
                            preexec_fn=_die_with(os.getpid()))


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


def option_parser(graph: launch.Graph) -> argparse.ArgumentParser:
    """One option per launch argument, with its description and default; a true/false argument
    may be given bare (`--confirm`)."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    for arg in graph.args.values():
        flags = [f'--{arg.name.replace("_", "-")}']
        if arg.name == 'results_dir':
            flags.append('--results')  # the spelling of `make run` and the docs
        extra = {'nargs': '?', 'const': 'true', 'metavar': 'true|false'} \
            if arg.default in ('true', 'false') else {}
        help_text = f'{arg.description} (default {arg.default})'.replace('%', '%%')
        parser.add_argument(*flags, dest=arg.name, default=None, help=help_text, **extra)
    return parser


def start_nodes(graph: launch.Graph, values: dict, logs) -> tuple:
    """Start the nodes the launch file starts with these argument ``values``; return (the node
    whose exit ends the launch, the others)."""
    main_node, peers = None, []
    for node in graph.nodes:
        if not launch.runs(node, values, launch.find_installed_share):
            continue
        args = launch.ros_args(node, values, launch.find_installed_share)
        ends_launch = node.on_exit == 'shutdown'
        process = ros2_run(node.package, node.executable, *args,
                           log=None if ends_launch else logs)
        if ends_launch:
            main_node = process
        else:
            peers.append(process)
    return main_node, peers


def main(argv=None):
    graph = launch.read(launch.launch_path())
    options = option_parser(graph).parse_args(argv)
    given = {name: value for name, value in vars(options).items() if value is not None}
    try:
        values = launch.argument_values(graph, given)
        os.makedirs(values['results_dir'], exist_ok=True)
    except (ValueError, OSError) as error:
        print(f'launch_graph: {error}', file=sys.stderr)
        return ExitStatus.USAGE
    logs = open(os.path.join(values['results_dir'], 'nodes.log'), 'ab')  # noqa: SIM115

    def forward(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, forward)
    status, experiment, peers = ExitStatus.INTERRUPTED, None, []
    reported = set()
    try:
        experiment, peers = start_nodes(graph, values, logs)
        while experiment.poll() is None:
            report_exited(peers, reported, logs.name)
            time.sleep(0.2)
        status = experiment.returncode
    except KeyboardInterrupt:
        if experiment is not None:
            stop(experiment)
    finally:
        for peer in peers:
            stop(peer)
        logs.close()
    return status


if __name__ == '__main__':
    sys.exit(main())
