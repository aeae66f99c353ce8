"""Process start-up shared by the rig's nodes: rclpy with SIGINT and SIGTERM both ending spin.

rclpy's own handler shuts the context down from the signal, so a callback that is publishing at
that moment fails with "publisher's context is invalid". Here both signals raise
KeyboardInterrupt in the main thread instead: spin unwinds, and each node's ``main`` destroys
its node and shuts rclpy down in order (the Jazzy pattern).
"""

import signal

import rclpy
from rclpy.signals import SignalHandlerOptions


def _interrupt(signum, frame):
    raise KeyboardInterrupt(signal.Signals(signum).name)


def init(args=None) -> None:
    """``rclpy.init`` for a node process that stops cleanly on SIGINT and SIGTERM."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGTERM, _interrupt)
