"""How a 1 kHz node asks for the processor: precise timer wake-ups, SCHED_FIFO and pinning
where the system permits them, and the garbage collector's pauses measured."""

from __future__ import annotations

import gc
import os
import sys
import time

from pneu_runtime.params import Param, _one_line

PR_SET_TIMERSLACK = 29  # prctl(2)


TIMER_SLACK_NS = 1


def tighten_timer_slack(slack_ns: int = TIMER_SLACK_NS) -> bool:
    """Let this thread's timed waits (and those of threads it starts from now on) end on time.

    Linux lets a normal thread's timed wait end up to 50 us late, to batch wake-ups; a wait set
    wait, even with a zero timeout, then costs about 100 us of wall time instead of 15-20 us
    (measured: bench/pingpong.py; a real-time thread has no slack at all). Unprivileged; a
    no-op (False) where prctl is not available."""
    if not sys.platform.startswith('linux'):
        return False
    try:
        import ctypes

        return ctypes.CDLL(None, use_errno=True).prctl(PR_SET_TIMERSLACK, slack_ns, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def scheduling_params() -> list[Param]:
    """``realtime_priority`` and ``cpu``: how a 1 kHz node asks for the processor."""
    return [Param('realtime_priority', DEFAULT_REALTIME_PRIORITY,
                  'SCHED_FIFO priority of every thread of the process (0: normal scheduling); '
                  'skipped with a log line where the system does not permit it', 0, 98,
                  read_only=True),
            Param('cpu', -1, 'Pin every thread of the process to this core (-1: any core)',
                  -1, 1023, read_only=True)]


DEFAULT_REALTIME_PRIORITY = 0


def _threads() -> list[int]:
    try:
        return [int(name) for name in os.listdir('/proc/self/task')]
    except OSError:
        return [0]


def apply_scheduling(node, priority: int, cpu: int = -1) -> list[str]:
    """Run every thread of this process (the middleware's too: they receive the messages) under
    SCHED_FIFO at ``priority`` (0: leave it) and on core ``cpu`` (-1: any); threads started
    later inherit both. What the system does not permit is skipped with one log line each;
    returns those lines."""
    skipped = []
    if cpu >= 0:
        try:
            for thread in _threads():
                os.sched_setaffinity(thread, {cpu})
        except (OSError, AttributeError) as error:
            skipped.append(f'cpu = {cpu}: not pinned ({_one_line(error)}); running on any core')
    if priority > 0:
        try:
            for thread in _threads():
                os.sched_setscheduler(thread, os.SCHED_FIFO, os.sched_param(priority))
        except (OSError, AttributeError) as error:
            skipped.append(f'realtime_priority = {priority}: SCHED_FIFO not permitted here '
                           f'({_one_line(error)}); running at normal priority')
    for line in skipped:
        node.get_logger().warn(line)
    applied = ([f'SCHED_FIFO priority {priority}'] if priority > 0 and not skipped else []) \
        + ([f'pinned to core {cpu}'] if cpu >= 0 and not skipped else [])
    if applied:
        node.get_logger().info('scheduling: ' + ', '.join(applied))
    return skipped


class GcPauses:
    """The longest pause of Python's cyclic garbage collector [s] since the last reading (it
    stops the loop while it runs)."""

    def __init__(self):
        self._started = None
        self._longest = 0.0
        gc.callbacks.append(self._callback)

    def _callback(self, phase, info):
        if phase == 'start':
            self._started = time.perf_counter()
        elif self._started is not None:
            self._longest = max(self._longest, time.perf_counter() - self._started)
            self._started = None

    def longest(self, reset: bool = True) -> float:
        """The longest pause [s] since the last reset."""
        longest = self._longest
        if reset:
            self._longest = 0.0
        return longest

