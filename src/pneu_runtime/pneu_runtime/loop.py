"""The executor-free loop of a 1 kHz node: one wait set, stream messages taken directly."""

from __future__ import annotations

import time

from rclpy.executors import SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.subscription import Subscription


class StreamLoop:
    """A node's loop in which the 1 kHz streams cost no executor pass.

    One wait set, sized once, holds the node's subscriptions, timers, clients and services.
    When it wakes, the messages of the ``streams`` subscriptions are taken directly and handed
    to their callbacks (a few microseconds each, as ``rclpy.wait_for_message`` takes its one);
    only when something else is ready (a service, a timer, another subscription) does a
    SingleThreadedExecutor pass run it. The QoS event handlers (one per endpoint, ~3 us each
    to add and check, every wake) are left to an executor pass at least every
    ``HOUSEKEEPING_PERIOD``.
    A SingleThreadedExecutor pass per message costs 150-250 us on this machine (it builds a wait
    set and a timeout timer every call): a ping-pong with it makes about 1800 round trips a
    second, with this loop about twice as many (bench/pingpong.py).

    Parameters
    ----------
    node : rclpy.node.Node
        The node; its entities may change (the wait set is sized again when they do).
    streams : sequence of rclpy.subscription.Subscription
        Subscriptions of ``node`` whose messages are taken without the executor.
    """

    HOUSEKEEPING_PERIOD = 1.0  # [s]

    def __init__(self, node, streams=()):
        self.node = node
        self._housekept = time.monotonic()
        self.streams = {subscription.handle.pointer: subscription for subscription in streams}
        self.executor = SingleThreadedExecutor(context=node.context)
        self.executor.add_node(node)
        self._shape = None
        self._wait_set = None
        self._context = node.context.handle

    def _entities(self):
        node = self.node
        return (list(node.subscriptions), list(node.timers), list(node.clients),
                list(node.services))

    def _sized_wait_set(self, entities):
        shape = tuple(len(group) for group in entities)
        if shape != self._shape:
            self._wait_set = rclpy_implementation.WaitSet(shape[0], 0, *shape[1:], 0,
                                                          self._context)
            self._shape = shape
        return self._wait_set

    def spin_once(self, timeout: float) -> bool:
        """Wait at most ``timeout`` [s] for anything of the node; take every waiting stream
        message (its callback runs) and run one executor pass if anything else is ready.
        Returns True if anything was handled."""
        entities = self._entities()
        subscriptions, timers, clients, services = entities
        wait_set = self._sized_wait_set(entities)
        wait_set.clear_entities()
        for subscription in subscriptions:
            wait_set.add_subscription(subscription.handle)
        for timer in timers:
            wait_set.add_timer(timer.handle)
        for client in clients:
            wait_set.add_client(client.handle)
        for service in services:
            wait_set.add_service(service.handle)
        wait_set.wait(max(int(timeout * 1e9), 0))
        ready = wait_set.get_ready_entities('subscription')
        handled = self.take_streams(ready)
        other = (len(ready) > len(handled) or wait_set.get_ready_entities('timer')
                 or wait_set.get_ready_entities('service')
                 or wait_set.get_ready_entities('client'))
        now = time.monotonic()
        if other or now - self._housekept > self.HOUSEKEEPING_PERIOD:
            self._housekept = now
            self.executor.spin_once(timeout_sec=0.0)
        return bool(handled or other)

    def take_streams(self, ready=None) -> list:
        """Take every message waiting on the streams (those in ``ready``, a list of handle
        pointers; default all) and run their callbacks; return the pointers taken from."""
        taken_from = []
        for pointer, subscription in self.streams.items():
            if ready is not None and pointer not in ready:
                continue
            taken_from.append(pointer)
            callback = subscription.callback
            with_info = subscription._callback_type is Subscription.CallbackType.WithMessageInfo
            for message, info in take_messages(subscription, with_info=True):
                if with_info:  # info: source and received timestamps [ns]
                    callback(message, info)
                else:
                    callback(message)
        return taken_from

    def add_stream(self, subscription) -> None:
        """Take ``subscription``'s messages directly from now on (it must belong to the
        node)."""
        self.streams[subscription.handle.pointer] = subscription

    def close(self) -> None:
        self.executor.remove_node(self.node)
        self.executor.shutdown(timeout_sec=0.0)



def take_messages(subscription, with_info: bool = False) -> list:
    """Every message waiting on ``subscription``, oldest first, taken without an executor (as
    ``rclpy.wait_for_message`` takes its one): a few microseconds a message, where an executor
    pass costs hundreds on a loaded machine, too slow to keep up with a 1 kHz stream. The
    subscription must not be in an executor too.

    Returns
    -------
    list
        The messages (bytes for a raw subscription), or (message, info) pairs with
        ``with_info``; info holds ``source_timestamp`` and ``received_timestamp`` [ns].
    """
    taken = []
    handle, message_type, raw = subscription.handle, subscription.msg_type, subscription.raw
    with handle:
        while True:
            item = handle.take_message(message_type, raw)
            if item is None:
                return taken
            taken.append(item if with_info else item[0])
