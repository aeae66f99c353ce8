"""Helpers for the tests that start node graphs as processes."""

import os
import subprocess
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# Loop limits for tests about something else than the loop's speed: the answered fraction and
# the latency depend on the machine's load (the targets are met, or not, in bench/).
LOOSE_LOOP_LIMITS = ('-p', 'min_answered:=0.5', '-p', 'max_latency_p99:=0.5',
                     '-p', 'max_skipped:=0.05', '-p', 'max_watchdog_trips:=10')


def without_package(package: str, env=None) -> dict:
    """The environment with ``package`` removed from the workspace: its Python path and its
    ament prefix are gone, so any process that tries to import it fails."""
    env = dict(os.environ if env is None else env)
    for name in ('PYTHONPATH', 'AMENT_PREFIX_PATH'):
        parts = [p for p in env.get(name, '').split(os.pathsep)
                 if p and f'{os.sep}{package}' not in p.replace(ROOT.as_posix(), '')]
        env[name] = os.pathsep.join(parts)
    return env


def experiment(*ros_args, env=None, cwd=None):
    """Start `ros2 run pneu_experiment experiment --ros-args ...`, its output on a pipe."""
    return subprocess.Popen(['ros2', 'run', 'pneu_experiment', 'experiment', '--ros-args',
                             *ros_args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=env, cwd=cwd, start_new_session=True)


def read_until(process, needle: str, timeout: float) -> str:
    """``process``'s output until it holds ``needle`` (AssertionError on timeout or exit);
    returns everything read.

    Read from the pipe itself, never line by line through ``process.stdout``: its buffer can
    hold the needle's line while ``select`` waits on the empty pipe (two lines written at once
    left the fault tests waiting for the experiment's next output, 20 s later)."""
    import codecs
    import select

    descriptor = process.stdout.fileno()
    decoder = codecs.getincrementaldecoder('utf-8')('replace')
    text = ''
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if not select.select([descriptor], [], [], 0.1)[0]:
            if process.poll() is not None:
                break
            continue
        chunk = os.read(descriptor, 65536)
        if not chunk:
            break
        text += decoder.decode(chunk)
        if needle in text:
            return text
    raise AssertionError(f'{needle!r} not seen within {timeout} s; output:\n' + text)


def wait_for_log(path, needles, timeout: float = 60.0) -> None:
    """Wait until the log file ``path`` holds every one of ``needles`` (nodes write 'plant up',
    'controller up' once they are ready)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        text = Path(path).read_text(errors='replace') if Path(path).exists() else ''
        if all(needle in text for needle in needles):
            return
        time.sleep(0.1)
    raise AssertionError(f'{needles} not all in {path} within {timeout} s:\n{text}')
