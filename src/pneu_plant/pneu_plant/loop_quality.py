"""The plant node's helpers: what its /diagnostics report of its loop besides the contract's
keys, how it publishes its 1 kHz streams (raw CDR: ``pneu_contract.cdr``), its log texts."""

from __future__ import annotations

import collections
import heapq
import time

from lifecycle_msgs.msg import State
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, JointState

from pneu_contract import cdr, contract, messages
from pneu_runtime.scheduling import GcPauses

LATENCY_WINDOW = 60_000  # commands (one minute at 1 kHz)
DIAG_PUBLISHED = 'states published'
DIAG_ANSWERED = 'states answered'
DIAG_IN_TIME = 'answered before the next tick'
DIAG_PERIOD_ERROR_P99 = 'tick period error p99 [ms]'
DIAG_PERIOD_ERROR_MAX = 'tick period error max [ms]'
DIAG_GC_PAUSE_MAX = 'gc pause max [ms]'
LIFECYCLE_LABELS = {State.PRIMARY_STATE_UNCONFIGURED: 'unconfigured',
                    State.PRIMARY_STATE_INACTIVE: 'inactive', State.PRIMARY_STATE_ACTIVE: 'active',
                    State.PRIMARY_STATE_FINALIZED: 'finalized'}


def verdict_warning(verdict: str, voltage: float, answered_ns: int, valve) -> str:
    """The warning of a clamped or refused command of ``voltage`` [V] answering the state
    stamped ``answered_ns`` [ns]; ``valve`` is the ValveRange."""
    if verdict == contract.CLAMPED:
        return (f'valve command {voltage:.3f} V outside [{valve.minimum:g}, {valve.maximum:g}] '
                f'V: clamped')
    return (f'refused valve commands ({verdict}: {voltage} V answering '
            f't = {answered_ns * 1e-9:.3f} s)')


class LoopQuality:
    """The loop's figures over one /diagnostics period (and the latencies of the last
    ``LATENCY_WINDOW`` commands): ticks, answers, latencies, tick period errors, GC pauses and
    the process's CPU time per tick."""

    def __init__(self):
        self.latencies_ns = collections.deque(maxlen=LATENCY_WINDOW)
        self.gc_pauses = GcPauses()
        self._stamp_ns = None  # of the state published last
        self.start_period()

    def start_period(self) -> None:
        self.period_latencies_ns = []
        self.errors_ns = []  # wall time between two realtime ticks - 1 ms
        self.ticks = self.published = self.answered = self.in_time = 0
        self.start = time.monotonic()
        self.cpu_start = time.process_time()

    def publish(self, stamp_ns: int) -> None:
        """A state stamped ``stamp_ns`` [ns] published: a tick's, an activation's or a reset's
        (each can be answered); the same state again (lockstep re-publishes) counts once."""
        if stamp_ns != self._stamp_ns:
            self._stamp_ns = stamp_ns
            self.published += 1

    def answer(self, in_time: bool) -> None:
        """A state answered for the first time (``in_time``: before the next tick)."""
        self.answered += 1
        self.in_time += in_time

    def latency(self, latency_ns: int) -> None:
        self.latencies_ns.append(latency_ns)
        self.period_latencies_ns.append(latency_ns)

    def values(self, end_period: bool) -> dict:
        """The period's figures by /diagnostics key (``end_period``: and start a new period).

        Returns
        -------
        dict
            ``DIAG_PUBLISHED``, ``DIAG_ANSWERED``, ``DIAG_IN_TIME`` (counts),
            ``DIAG_GC_PAUSE_MAX`` [ms], ``contract.DIAG_CPU_PER_TICK`` [us] (the process's CPU
            time over the period per tick; absent without ticks) and, with realtime ticks,
            ``DIAG_PERIOD_ERROR_P99`` and ``DIAG_PERIOD_ERROR_MAX`` [ms].
        """
        values = {DIAG_PUBLISHED: self.published, DIAG_ANSWERED: self.answered,
                  DIAG_IN_TIME: self.in_time,
                  DIAG_GC_PAUSE_MAX: self.gc_pauses.longest(reset=end_period) * 1e3}
        if self.ticks:
            values[contract.DIAG_CPU_PER_TICK] = ((time.process_time() - self.cpu_start)
                                                  / self.ticks * 1e6)
        if self.errors_ns:
            # The top of the sorted magnitudes, down to the p99's place: a third of a full sort
            # (this runs between two ticks, in the loop).
            count = len(self.errors_ns)
            top = heapq.nlargest(count - int(0.99 * (count - 1)), map(abs, self.errors_ns))
            values[DIAG_PERIOD_ERROR_P99] = top[-1] / 1e6
            values[DIAG_PERIOD_ERROR_MAX] = top[0] / 1e6
        return values

    def latency_text(self) -> str:
        """'median 0.4 ms, p99 0.9 ms over the last N commands' ('' without any)."""
        if not self.latencies_ns:
            return ''
        ordered = sorted(self.latencies_ns)
        median = ordered[len(ordered) // 2] / 1e6
        p99 = ordered[int(0.99 * (len(ordered) - 1))] / 1e6
        return (f'loop latency over the last {len(ordered)} commands: median {median:.3f} ms, '
                f'p99 {p99:.3f} ms')


class StatePublishers:
    """The plant's state, both chamber pressures and (lockstep) /clock, published as raw CDR
    from the contract's templates: no message objects in the 1 kHz loop."""

    def __init__(self, node, clock: bool):
        self.joint = node.create_publisher(JointState, messages.STATE_TOPIC, messages.STREAM_QOS)
        self.chambers = [node.create_publisher(FluidPressure, topic, messages.STREAM_QOS)
                         for topic in messages.PRESSURE_TOPICS]
        self.clock = (node.create_publisher(Clock, messages.CLOCK_TOPIC, 10) if clock else None)

    def publish(self, stamp_ns: int, position: float, velocity: float, pressure_1: float,
                pressure_2: float, force: float) -> None:
        """One sample stamped ``stamp_ns`` [ns] (SI units: m, m/s, Pa absolute, N)."""
        # The state first: it is what the controller waits for.
        self.joint.publish(cdr.STATE.pack(stamp_ns, position, velocity, force))
        self.chambers[0].publish(cdr.PRESSURE.pack(stamp_ns, pressure_1))
        self.chambers[1].publish(cdr.PRESSURE.pack(stamp_ns, pressure_2))
        if self.clock is not None:
            self.clock.publish(cdr.CLOCK.pack(stamp_ns))
