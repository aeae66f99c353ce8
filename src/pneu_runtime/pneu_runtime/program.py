"""Process start-up and spinning shared by the rig's nodes: ``--help`` without starting a node,
start-up errors in one line (exit status 2), and SIGINT/SIGTERM that stop a node cleanly.

rclpy's own signal handler shuts the context down from inside the signal, so a callback
publishing at that moment fails with "publisher's context is invalid"; raising from a Python
handler instead can land inside rclpy's C++ calls. Here the signals only set a flag; ``spin``
checks it between callbacks (waiting at most ``POLL_PERIOD``), and ``NodeProgram.main`` then
destroys the node and shuts rclpy down in order (the Jazzy pattern). Long pure-Python work after
the ROS part (the experiment's analysis) runs inside ``stop_signals_interrupt`` so a stop does not
wait for it.
"""

from __future__ import annotations

import contextlib
import gc
import re
import signal
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.signals import SignalHandlerOptions

from pneu_runtime.loop import StreamLoop
from pneu_runtime.params import Param, StartupError, _one_line, check_startup_nodes
from pneu_runtime.scheduling import tighten_timer_slack
from pneu_runtime.status import ExitStatus

POLL_PERIOD = 0.05  # [s] longest a stop request waits for the executor


_stop = threading.Event()
_ok_due = 0.0  # [s] monotonic: when stop_requested next asks rclpy.ok()


RCLError = rclpy_implementation.RCLError


@dataclass
class NodeProgram:
    """The command line of one node executable: help, start-up checks, then the Jazzy
    ``try: spin / except / finally: destroy, try_shutdown`` pattern.

    ``run(node)`` does the node's work (default: spin until stopped) and returns the exit status;
    ``interrupted_status`` is the status of a run stopped by SIGINT/SIGTERM (0 for a server,
    130 for a job such as the experiment, whose caller must tell an interrupted run from a
    finished one). A process of several nodes (``nodes``: {node name: its parameters}, in
    place of ``node_name``'s ``params``) checks its arguments against each
    (``check_startup_nodes``); ``build()`` then returns one object whose ``destroy_node()``
    destroys them all.
    """

    executable: str
    node_name: str
    summary: str
    params: Sequence[Param]
    examples: Sequence[str] = ()
    interrupted_status: int = 0
    nodes: Mapping[str, Sequence[Param]] | None = None

    def help(self) -> str:
        lines = [f'usage: ros2 run {self.executable} [-h] [--ros-args [-p NAME:=VALUE]... '
                 '[--params-file FILE]]', '', self.summary.strip()]
        for name, params in (self.nodes or {'': self.params}).items():
            lines += ['', f'parameters of {name} (-p {name}:NAME:=VALUE for it alone):'
                      if name else 'parameters:', *(p.help_line() for p in params)]
        if self.examples:
            lines += ['', 'examples:'] + [f'  {e}' for e in self.examples]
        return '\n'.join(lines)

    def main(self, build: Callable, args=None, run: Callable | None = None) -> int:
        """Start the node ``build()`` makes and run it; return the exit status."""
        argv = list(sys.argv[1:] if args is None else args)
        user_args = argv[:argv.index('--ros-args')] if '--ros-args' in argv else argv
        if '-h' in user_args or '--help' in user_args:
            print(self.help())
            return 0
        try:
            check_startup_nodes(self.nodes or {self.node_name: self.params}, argv)
        except StartupError as error:
            print(f'{self.node_name}: {_one_line(error)}', file=sys.stderr)
            return ExitStatus.USAGE
        try:
            init(args)
        except RCLError as error:  # arguments rcl cannot parse
            print(f'{self.node_name}: {_rcl_reason(error)}', file=sys.stderr)
            return ExitStatus.USAGE
        node = None
        status = 0
        try:
            try:
                node = build()
            except (ParameterException, ValueError, OSError) as error:
                # Bad parameters or files met while building: a start-up error, not a crash.
                raise StartupError(str(error)) from None
            settle_memory()
            status = run(node) if run is not None else spin(node)
        except (KeyboardInterrupt, ExternalShutdownException):
            status = self.interrupted_status
        except StartupError as error:  # also raised by run() for what it finds unusable
            print(f'{self.node_name}: {_one_line(error)}', file=sys.stderr)
            status = ExitStatus.USAGE
        finally:
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
        if status == 0 and stop_signalled():
            status = self.interrupted_status
        return status or 0


def _rcl_reason(error: Exception) -> str:
    """rcl's message without its prefix and source locations."""
    text = _one_line(error).removeprefix('failed to initialize rcl: ')
    return re.sub(r', at \S+:\d+', '', text)


def settle_memory() -> None:
    """After start-up: move what exists to the permanent generation, so the cyclic garbage
    collector's passes in the loop only scan what the loop allocates (a full pass over the
    imported libraries stalls a 1 kHz loop by milliseconds)."""
    gc.collect()
    gc.freeze()


def _request_stop(signum, frame):
    _stop.set()


def init(args=None) -> None:
    """``rclpy.init`` for a node process that stops cleanly on SIGINT and SIGTERM, with the
    precise timer wake-ups of ``tighten_timer_slack`` (set first: the middleware's threads,
    started by ``rclpy.init``, inherit it)."""
    tighten_timer_slack()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, _request_stop)
    signal.signal(signal.SIGTERM, _request_stop)


def stop_signalled() -> bool:
    """True once SIGINT or SIGTERM arrived."""
    return _stop.is_set()


def stop_requested() -> bool:
    """True once SIGINT or SIGTERM arrived (or rclpy was shut down: seen within
    ``POLL_PERIOD``; ``rclpy.ok`` takes the default context and its lock, about 10 us a call in a
    1 kHz loop that asks every pass)."""
    global _ok_due
    if _stop.is_set():
        return True
    now = time.monotonic()
    if now < _ok_due:
        return False
    _ok_due = now + POLL_PERIOD
    return not rclpy.ok()


def spin(node, streams=()) -> int:
    """Run the node's callbacks until a stop is requested; return 0. ``streams``: the
    subscriptions of 1 kHz streams, taken by a ``StreamLoop`` without an executor pass each."""
    loop = StreamLoop(node, streams)
    try:
        while not stop_requested():
            loop.spin_once(POLL_PERIOD)
    finally:
        loop.close()
    return 0


@contextlib.contextmanager
def stop_signals_interrupt():
    """Inside this block SIGINT and SIGTERM raise KeyboardInterrupt at once (and a stop requested
    before it raises on entry); the flag-setting handlers are back afterwards.

    Only for work that makes no rclpy calls: there is no callback to finish, and a stop should
    not wait seconds for a computation.
    """
    stop_signals = (signal.SIGINT, signal.SIGTERM)
    previous = {signum: signal.getsignal(signum) for signum in stop_signals}

    def interrupt(signum, frame):
        _stop.set()
        raise KeyboardInterrupt

    for signum in stop_signals:
        signal.signal(signum, interrupt)
    try:
        if _stop.is_set():
            raise KeyboardInterrupt
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)

