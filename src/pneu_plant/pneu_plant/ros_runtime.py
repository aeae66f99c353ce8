"""Process start-up and spinning shared by the rig's nodes: SIGINT and SIGTERM both stop a node
cleanly.

rclpy's own handler shuts the context down from inside the signal, so a callback publishing at
that moment fails with "publisher's context is invalid"; raising from a Python handler instead
can land inside rclpy's C++ calls. Here the signals only set a flag; ``spin`` checks it between
callbacks (waiting at most ``POLL_PERIOD``), and each node's ``main`` then destroys the node and
shuts rclpy down in order (the Jazzy pattern). Long pure-Python work after the ROS part (the
experiment's analysis) runs inside ``stop_signals_interrupt`` so a stop does not wait for it.
"""

import contextlib
import signal
import threading

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

POLL_PERIOD = 0.05  # [s] longest a stop request waits for the executor
_stop = threading.Event()


def _request_stop(signum, frame):
    _stop.set()


def init(args=None) -> None:
    """``rclpy.init`` for a node process that stops cleanly on SIGINT and SIGTERM."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, _request_stop)
    signal.signal(signal.SIGTERM, _request_stop)


def stop_requested() -> bool:
    """True once SIGINT or SIGTERM arrived (or rclpy was shut down)."""
    return _stop.is_set() or not rclpy.ok()


def spin(node) -> None:
    """Run the node's callbacks until a stop is requested."""
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while not stop_requested():
            executor.spin_once(timeout_sec=POLL_PERIOD)
    finally:
        executor.remove_node(node)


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
