"""The executor-free loop of a 1 kHz node: a small wait set for the streams, the rest polled."""

from __future__ import annotations

import time

from rclpy.executors import SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.subscription import Subscription


class StreamLoop:
    """A node's loop in which the 1 kHz streams cost no executor pass and little else.

    Two wait sets, each sized once (again only when the node's entities change):

    * the streams' own, which a pass waits on: only the ``streams`` subscriptions, so a wake-up
      re-adds two or three handles, not the 15-25 entities of a node with parameter and
      lifecycle services (each add a Python->C call, 1-2 us on this machine);
    * a full one (every subscription, timer, client and service of the node), polled with a zero
      timeout at most every ``POLL_INTERVAL``: services, clients, timers and other subscriptions
      wait at most that long for their pass (lifecycle, parameters and resets come between
      trials, a timer is the 1 Hz /diagnostics). A ready timer the poll runs itself, one a
      poll; only when it finds another entity ready does a SingleThreadedExecutor pass run it
      (it builds its own wait set and a timeout timer every call: hundreds of microseconds,
      near a millisecond in a loaded 1 kHz loop), and the next pass polls again, until none is.

    The messages of the streams are taken directly and handed to their callbacks (a few
    microseconds each, as ``rclpy.wait_for_message`` takes its one). The QoS event handlers
    (one per endpoint, ~3 us each to add and check) are left to an executor pass at least every
    ``HOUSEKEEPING_PERIOD``. A node without streams waits on the full wait set itself, so its
    services and replies are handled as they come.

    ``batch_period`` > 0 (a recorder that acknowledges nothing) waits on no stream at all: each
    pass sleeps until the next poll, ``batch_period`` after the previous one, and the poll
    drains every queue in one go (the queues must hold that period's messages); a stream's
    ``batch_callback`` gets the whole pass's messages at once.

    Nodes composed in one process (``others``: the plant and the controller of the emulator)
    share one loop: its full wait set and executor hold every node's entities, and ``streams``
    may belong to any of them.

    Parameters
    ----------
    node : rclpy.node.Node
        The node; its entities may change (the full wait set is sized again when they do).
    streams : sequence of rclpy.subscription.Subscription
        Subscriptions of ``node`` (or of ``others``) whose messages are taken without the
        executor.
    others : sequence of rclpy.node.Node
        More nodes of the same context served by this loop.
    """

    HOUSEKEEPING_PERIOD = 1.0  # [s]
    # [s] the longest a service, client or timer waits for its pass (batch_period instead, when
    # set; a future's done-callbacks wait for housekeeping: callers poll future.done()). A poll
    # re-adds every entity (~30 for a composed plant and controller, most of them parameter and
    # lifecycle services): at 10 ms it costs about 10 us a tick; services come between trials.
    POLL_INTERVAL = 0.010

    def __init__(self, node, streams=(), others=()):
        self.node = node
        self.nodes = (node, *others)
        self.executor = SingleThreadedExecutor(context=node.context)
        for member in self.nodes:
            self.executor.add_node(member)
        self.batch_period = 0.0  # [s]
        self._context = node.context.handle
        self._streams = {}  # handle pointer -> (subscription, callback, with info, batch)
        self._stream_set = None  # the streams' wait set
        self._full_set, self._full_shape = None, None
        self._poll_due = 0.0  # [s] monotonic: the first pass polls
        self._housekept = time.monotonic()
        for subscription in streams:
            self.add_stream(subscription)

    def add_stream(self, subscription, batch_callback=None) -> None:
        """Take ``subscription``'s messages directly from now on (it must belong to the node).
        ``batch_callback``: called with the list of (message, info) pairs taken in one pass
        (info: ``source_timestamp`` and ``received_timestamp`` [ns]) instead of the
        subscription's callback once a message (an executor pass that takes a message first
        still calls that)."""
        with_info = subscription._callback_type is Subscription.CallbackType.WithMessageInfo
        self._streams[subscription.handle.pointer] = (subscription, subscription.callback,
                                                      with_info, batch_callback)
        self._stream_set = rclpy_implementation.WaitSet(len(self._streams), 0, 0, 0, 0, 0,
                                                        self._context)

    def spin_once(self, timeout: float) -> bool:
        """Wait at most ``timeout`` [s] for the streams; take every waiting stream message (its
        callback runs); poll the rest when due (``_poll``). Returns True if anything was
        handled."""
        now = time.monotonic()
        if not self._streams:
            return self._poll(timeout)
        if self.poll_when_due():
            return True
        wait = max(min(timeout, self._poll_due - now), 0.0)
        if self.batch_period > 0.0:
            time.sleep(wait)
            return self.poll_when_due()
        wait_set = self._stream_set
        wait_set.clear_entities()
        for subscription, _, _, _ in self._streams.values():
            wait_set.add_subscription(subscription.handle)
        wait_set.wait(int(wait * 1e9))
        return bool(self.take_streams(wait_set.get_ready_entities('subscription')))

    def take_local(self) -> bool:
        """Take one message from each stream, without a wait set and without polling the rest
        (``poll_when_due``); for nodes composed in one process (``others``), whose answers to
        each other are there at once: Fast DDS delivers within the process in the publishing
        call, so a state published and answered in the same process costs no wake-up and no
        wait-set pass. One a stream: a state and its answer are one each, and a take that finds
        nothing costs as much as one that does; anything more waits for the next call or pass.
        A loop of one node does nothing (its peers' messages come from other processes, later).
        Returns True if a message was taken."""
        if len(self.nodes) == 1:
            return False
        return bool(self.take_streams(with_messages=True, limit=1))

    def poll_when_due(self) -> bool:
        """Poll the rest (services, clients, timers, other subscriptions) if it is due, without
        waiting; True if anything was handled. ``spin_once`` polls this way; a loop that does
        not call it each pass (the composed rig, once its tick is answered) calls this itself."""
        return time.monotonic() >= self._poll_due and self._poll(0.0)

    def _poll(self, timeout: float) -> bool:
        """Wait at most ``timeout`` [s] on the full wait set; take the streams that are ready,
        run one ready timer, and run an executor pass if anything else is (or housekeeping is
        due). True if anything was handled. The next poll is due at once if anything besides
        the streams and that timer was ready (an executor pass runs one callback), else after
        ``POLL_INTERVAL`` (``batch_period``)."""
        subscriptions = [entity for node in self.nodes for entity in node.subscriptions]
        timers = [entity for node in self.nodes for entity in node.timers]
        clients = [entity for node in self.nodes for entity in node.clients]
        services = [entity for node in self.nodes for entity in node.services]
        shape = (len(subscriptions), len(timers), len(clients), len(services))
        if not any(shape):  # rcl refuses to wait on nothing
            time.sleep(timeout)
            return False
        if shape != self._full_shape:
            self._full_set = rclpy_implementation.WaitSet(shape[0], 0, *shape[1:], 0,
                                                          self._context)
            self._full_shape = shape
        wait_set = self._full_set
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
        ran_timer, timers_left = self._run_timer(timers, wait_set.get_ready_entities('timer'))
        other = (len(ready) > len(handled) or wait_set.get_ready_entities('service')
                 or wait_set.get_ready_entities('client'))
        now = time.monotonic()
        # One costly thing a poll: after a timer, an executor pass waits for the next poll.
        passing = other or now - self._housekept > self.HOUSEKEEPING_PERIOD
        if passing and not ran_timer:
            self._housekept = now
            self.executor.spin_once(timeout_sec=0.0)
        self._poll_due = (now if other or timers_left or (passing and ran_timer)
                          else now + (self.batch_period or self.POLL_INTERVAL))
        return bool(handled or ran_timer or other)

    @staticmethod
    def _run_timer(timers, ready) -> tuple[bool, bool]:
        """Run the first of the ``ready`` timers (handle pointers) directly, as an executor
        does (``call_timer``, then its callback), but without an executor pass, whose cost
        (see the class) would make the next 1 kHz tick late once a second (the 1 Hz
        /diagnostics). One a poll: another one ready waits for the next (due at once), so two
        nodes' timers do not stall one tick together. Returns (one ran, more are ready)."""
        ran = False
        for timer in timers:
            if timer.handle.pointer not in ready:
                continue
            with timer.handle:
                if not timer.handle.is_timer_ready():  # rcl reports cancelled timers ready
                    continue
                if ran:
                    return True, True
                timer.handle.call_timer()
            timer.callback()
            ran = True
        return ran, False

    def take_streams(self, ready=None, with_messages: bool = False, limit=None) -> list:
        """Take every message waiting on the streams (those in ``ready``, a list of handle
        pointers; default all; at most ``limit`` from each), in the order they were added, and
        run their callbacks; return the pointers taken from (``with_messages``: only those that
        held a message)."""
        taken_from = []
        for pointer, (subscription, callback, with_info, batch) in self._streams.items():
            if ready is not None and pointer not in ready:
                continue
            taken = take_messages(subscription, with_info=True, limit=limit)
            if taken or not with_messages:
                taken_from.append(pointer)
            if batch is not None:
                if taken:
                    batch(taken)
            elif with_info:
                for message, info in taken:
                    callback(message, info)
            else:
                for message, _ in taken:
                    callback(message)
        return taken_from

    def close(self) -> None:
        for member in self.nodes:
            self.executor.remove_node(member)
        self.executor.shutdown(timeout_sec=0.0)


def take_messages(subscription, with_info: bool = False, limit=None) -> list:
    """Every message waiting on ``subscription``, oldest first, taken without an executor (as
    ``rclpy.wait_for_message`` takes its one): a few microseconds a message, where an executor
    pass costs hundreds on a loaded machine, too slow to keep up with a 1 kHz stream. The
    subscription must not be in an executor too.

    Parameters
    ----------
    subscription : rclpy.subscription.Subscription
        Taken from.
    with_info : bool
        Return (message, info) pairs.
    limit : int or None
        Take at most this many (None: all).

    Returns
    -------
    list
        The messages (bytes for a raw subscription), or (message, info) pairs with
        ``with_info``; info holds ``source_timestamp`` and ``received_timestamp`` [ns].
    """
    taken = []
    handle, message_type, raw = subscription.handle, subscription.msg_type, subscription.raw
    with handle:
        while limit is None or len(taken) < limit:
            item = handle.take_message(message_type, raw)
            if item is None:
                break
            taken.append(item if with_info else item[0])
    return taken
