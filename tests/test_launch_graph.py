"""tools/launch_graph.py, the host's stand-in for the launch file: it starts what the launch
file defines, with its defaults; a peer that exits early is reported once, not every 0.2 s; and
its nodes die with it: a SIGKILLed launcher leaves none of them behind, and the same command
again finishes the run."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import launch_graph
import pandas as pd
import pytest
from conftest import ROOT

from pneu_analysis.design import DEFAULT_DURATION
from pneu_bringup import graph as launch
from pneu_runtime.status import ExitStatus

LAUNCHER = ROOT / 'tools' / 'launch_graph.py'


class ExitedPeer:
    def __init__(self, pid, returncode, args=('ros2', 'run', 'pneu_plant', 'plant')):
        self.pid, self.returncode = pid, returncode
        self.args = list(args)

    def poll(self):
        return self.returncode


def test_a_peer_that_exited_is_reported_once(capsys):
    reported = set()
    peers = [ExitedPeer(11, 2), ExitedPeer(12, None)]
    for _ in range(5):  # the launcher's loop, five rounds
        launch_graph.report_exited(peers, reported, 'results/nodes.log')
    err = capsys.readouterr().err
    assert err.count('exited with') == 1
    assert 'launch_graph: pneu_plant plant exited with 2; see results/nodes.log' in err


def test_help_is_whole():
    result = subprocess.run([sys.executable, str(LAUNCHER), '--help'],
                            capture_output=True, text=True, timeout=30)
    assert result.returncode == 0
    for needle in ('--clock-mode', '--confirm', '--results', 'rig.launch.xml',
                   "exit status is the experiment's"):
        assert needle in result.stdout, needle
    assert '(default 8.0)' in result.stdout  # the launch file's default, none of its own


@pytest.fixture()
def started(monkeypatch, tmp_path):
    """launch_graph.main with every node recorded, not started: {executable: (ros args, to
    nodes.log)}; the experiment exits 0 at once."""
    commands = {}

    def ros2_run(package, executable, *ros_args, log=None, env=None):
        commands[executable] = (list(ros_args), log is not None)
        return ExitedPeer(len(commands), 0, ['ros2', 'run', package, executable])

    monkeypatch.setattr(launch_graph, 'ros2_run', ros2_run)
    monkeypatch.setattr(launch_graph, 'stop', lambda process: process.returncode)
    return commands


def expected_commands(given):
    graph = launch.read(launch.launch_path())
    values = launch.argument_values(graph, given)
    return {node.executable: launch.ros_args(node, values, launch.find_installed_share)
            for node in graph.nodes if launch.runs(node, values, launch.find_installed_share)}


@pytest.mark.parametrize('options, given', [
    pytest.param([], {}, id='defaults'),
    pytest.param(['--clock-mode', 'realtime', '--duration', '0.5', '--confirm'],
                 {'clock_mode': 'realtime', 'duration': '0.5', 'confirm': 'true'},
                 id='options'),
    pytest.param(['--rig', 'physical'], {'rig': 'physical'}, id='physical-no-plant'),
])
def test_the_nodes_are_the_launch_files(started, tmp_path, options, given):
    results = str(tmp_path / 'r')
    assert launch_graph.main(['--results', results, *options]) == 0
    expected = expected_commands({**given, 'results_dir': results})
    assert {executable: args for executable, (args, _) in started.items()} == expected
    assert f'duration:={given.get("duration", DEFAULT_DURATION)}' in started['experiment'][0]
    assert not started['experiment'][1]  # the experiment talks to the terminal
    assert all(to_log for executable, (_, to_log) in started.items() if executable != 'experiment')
    emulated = {'plant', 'emulated_rig'} & set(started)  # composed by default
    assert bool(emulated) is (given.get('rig', 'emulator') == 'emulator')


# -- the parent-death signal --------------------------------------------------------------------

def alive(pid: int) -> bool:
    """The process exists and is not a zombie."""
    try:
        with open(f'/proc/{pid}/stat') as stat:
            return stat.read().rsplit(')', 1)[1].split()[0] != 'Z'
    except FileNotFoundError:
        return False


def descendants(pid: int) -> set:
    """The pids of every child of ``pid``, their children, and so on."""
    found, todo = set(), [pid]
    while todo:
        parent = todo.pop()
        try:
            tasks = os.listdir(f'/proc/{parent}/task')
        except FileNotFoundError:
            continue
        for task in tasks:
            try:
                with open(f'/proc/{parent}/task/{task}/children') as children:
                    new = {int(child) for child in children.read().split()} - found
            except FileNotFoundError:
                continue
            found |= new
            todo += new
    return found


def wait_until(condition, timeout: float, period: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        time.sleep(period)
    return condition()


def test_a_child_gets_the_death_signal_through_exec():
    """The mechanism alone: a process that started `sleep` with the death signal is
    SIGKILLed; the sleep (an exec'd program, as the node is after ros2 run) ends."""
    code = ('import os, subprocess, sys; sys.path.insert(0, sys.argv[1]); import launch_graph; '
            "child = subprocess.Popen(['sleep', '60'], preexec_fn=launch_graph._die_with("
            'os.getpid())); print(child.pid, flush=True); child.wait()')
    parent = subprocess.Popen([sys.executable, '-c', code, str(ROOT / 'tools')],
                              stdout=subprocess.PIPE, text=True)
    child = int(parent.stdout.readline())
    assert alive(child)
    parent.send_signal(signal.SIGKILL)
    parent.wait(timeout=10.0)
    try:
        assert wait_until(lambda: not alive(child), timeout=5.0)
    finally:
        if alive(child):
            os.kill(child, signal.SIGKILL)


def four_runs(path):
    # Runs that settle well within 0.5 s (Ts 0.27-0.31 s), so each trial is ok.
    pd.DataFrame({'trial': [1, 2, 3, 4], 'm': [3.0, 10.0, 10.0, 3.0],
                  'Ps': [0.6, 0.4, 0.6, 0.6], 'd': [0.025, 0.05, 0.025, 0.05]}).to_csv(
        path, index=False)
    return path


def trials_done(results) -> int:
    path = results / 'trials.csv'
    try:
        return len(pd.read_csv(path)) if path.exists() else 0
    except (pd.errors.EmptyDataError, pd.errors.ParserError):  # being written
        return 0


def start_until_trials(command, log_path, trials: int):
    """Start the launcher ``command``; return (process, the pids of all its descendants seen)
    once ``trials`` trials are in the results (the folder after ``--results``)."""
    results = Path(command[command.index('--results') + 1])
    seen = set()
    output = log_path.open('w')
    launcher = subprocess.Popen(command, stdout=output, stderr=subprocess.STDOUT,
                                start_new_session=True)
    output.close()
    # Generous: a cold machine compiles and discovers slowly; the kill needs only a trial.
    assert wait_until(lambda: seen.update(descendants(launcher.pid))
                      or trials_done(results) >= trials or launcher.poll() is not None,
                      timeout=300.0, period=0.02)
    assert launcher.poll() is None, log_path.read_text()
    seen |= descendants(launcher.pid)
    return launcher, seen


def kill_leftovers(pids) -> None:
    for pid in pids:
        if alive(pid):
            os.kill(pid, signal.SIGKILL)


@pytest.mark.graph
@pytest.mark.usefixtures('own_ros_domain')
def test_a_killed_launcher_leaves_no_node_and_the_same_command_finishes_the_run(tmp_path):
    results = tmp_path / 'r'
    # Normal priority: SCHED_FIFO plant and controller, ping-ponging from their start, left the
    # experiment too little of a loaded 2-core machine to read their parameters within 5 s.
    command = [sys.executable, str(LAUNCHER), '--results', str(results),
               '--design', str(four_runs(tmp_path / 'design.csv')), '--duration', '0.5',
               '--realtime-priority', '0']
    launcher, seen = start_until_trials(command, tmp_path / 'launcher.log', 1)
    try:
        assert len(seen) >= 2  # plant and controller composed (one process), experiment
        launcher.send_signal(signal.SIGKILL)
        launcher.wait(timeout=10.0)
        killed = time.monotonic()
        assert wait_until(lambda: not any(alive(pid) for pid in seen), timeout=10.0), \
            [open(f'/proc/{pid}/cmdline').read() for pid in seen if alive(pid)]
        gone_after = time.monotonic() - killed
    finally:
        kill_leftovers(seen)
    assert trials_done(results) < 4  # killed mid-run
    resumes_every_trial_once(command, results)  # nothing of the killed graph in its way
    print(f'nodes gone {gone_after:.2f} s after the launcher was killed')


def resumes_every_trial_once(command, results) -> None:
    """The same command again: every trial of the four once, and ok. (The analysis after them
    is not what these tests are about: exit 5 if it fails.)"""
    again = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert again.returncode in (ExitStatus.OK, ExitStatus.ANALYSIS_FAILED), \
        again.stdout + again.stderr
    table = pd.read_csv(results / 'trials.csv')
    assert sorted(table['trial']) == [1, 2, 3, 4] and (table['status'] == 'ok').all(), table


@pytest.mark.graph
@pytest.mark.usefixtures('own_ros_domain')
def test_a_power_cut_mid_run_resumes_with_each_trial_once_and_every_record_readable(tmp_path):
    """SIGKILL of the launcher and every node at once (no node says goodbye to the graph: their
    endpoints stay until their lease ends), then the same command: the run resumes."""
    import pneu_recording as recording

    results = tmp_path / 'r'
    command = [sys.executable, str(LAUNCHER), '--results', str(results),
               '--design', str(four_runs(tmp_path / 'design.csv')), '--duration', '0.5',
               '--realtime-priority', '0']
    launcher, seen = start_until_trials(command, tmp_path / 'launcher.log', 2)
    try:
        for pid in (launcher.pid, *seen):  # the power cut
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        launcher.wait(timeout=10.0)
        assert wait_until(lambda: not any(alive(pid) for pid in seen), timeout=10.0)
    finally:
        kill_leftovers(seen)
    assert trials_done(results) < 4  # cut mid-run
    resumes_every_trial_once(command, results)
    files = sorted((results / 'mcap').glob('*.mcap'))
    assert [f.name for f in files] == [f'trial_{n:02d}.mcap' for n in (1, 2, 3, 4)]
    for path in files:  # every record readable, none left half-written
        recording.read_trial(path)
    assert not list((results / 'mcap').glob('*.partial'))
