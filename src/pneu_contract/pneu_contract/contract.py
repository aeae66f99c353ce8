"""The driver contract, ROS-free: what a valve driver (the plant emulator, or the driver of a
physical proportional valve and its transducers) and the nodes that talk to it agree on.

The README's "Writing a valve driver" page is this module in prose; ``pneu_contract.messages``
turns these values into ROS messages and QoS profiles.

Streams (names relative, so a namespace or remapping moves them all):

=========================  ==========================  ========  ==============================
topic                      type                        required  content
=========================  ==========================  ========  ==============================
``piston/joint_states``    sensor_msgs/JointState      yes       joint ``piston``: position [m]
                                                                 (required), velocity [m/s] and
                                                                 effort = A (P1 - P2) [N]
                                                                 (optional: empty or NaN)
``chamber1/pressure``      sensor_msgs/FluidPressure   no        P1 [Pa absolute]
``chamber2/pressure``      sensor_msgs/FluidPressure   no        P2 [Pa absolute]
``valve/command``          sensor_msgs/JointState      (input)   joint ``valve``: effort = coil
                                                                 voltage [V]; header.stamp = the
                                                                 stamp of the state it answers
``setpoint``               std_msgs/Float64            (input)   piston setpoint [m]
``/diagnostics``           diagnostic_msgs/            yes       1 Hz: rate, watchdog, latency,
                           DiagnosticArray                       clamped and invalid commands
=========================  ==========================  ========  ==============================

Stamps come from the driver's clock: any clock that runs at wall-clock pace and never goes
backwards (a physical driver's system clock; the emulator's plant time, which starts at 0). The
state and pressure messages of one sample share their stamp. A command echoes the stamp of the
state it was computed from, so ``driver time now - answered stamp`` is the loop latency, and a
command answering a state older than the watchdog timeout is stale.

Fail-safe (required of every driver, implemented once in ``CommandGate``):

* only a *valid* command feeds the watchdog: a finite voltage for the ``valve`` joint, answering
  (by its exact stamp) a state the driver published no longer than ``watchdog_timeout`` ago;
  NaN, inf, no effort, another joint, a stale stamp, a stamp from the future or one the driver
  never published are invalid;
* a valid command outside the valve's voltage range is clamped to it (and counted);
* no valid command for ``watchdog_timeout`` -> the valve is centred, whether the commands stopped
  or turned invalid, and the log says which;
* an inactive (deactivated) driver centres the valve.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field

STATE_TOPIC = 'piston/joint_states'
PRESSURE_TOPICS = ('chamber1/pressure', 'chamber2/pressure')
COMMAND_TOPIC = 'valve/command'
SETPOINT_TOPIC = 'setpoint'
DIAGNOSTICS_TOPIC = '/diagnostics'
CLOCK_TOPIC = '/clock'
# Emulator, lockstep: the recorder's acknowledgement (builtin_interfaces/Time): it holds every
# sample of every stream up to this stamp; the plant runs at most its record_window ahead.
RECORDED_TOPIC = 'recorder/recorded'
JOINT_NAME = 'piston'
VALVE_NAME = 'valve'
FRAME_ID = 'cylinder'

REQUIRED_STREAMS = (STATE_TOPIC,)


# The replies of the emulator's services, written by the plant and the controller and read by
# the experiment: one definition each.
def reset_reply(stamp_ns: int) -> str:
    """The plant's ``~/reset`` reply: the stamp [ns] of its reset state."""
    return f'reset at stamp_ns={int(stamp_ns)}'


def reset_stamp(reply: str) -> int | None:
    """The stamp [ns] a ``reset_reply`` names (None if it names none)."""
    head, found, number = reply.rpartition('stamp_ns=')
    return int(number) if found and number.isdigit() else None


def setpoint_reply(setpoint: float | None) -> str:
    """The controller's ``~/reset`` reply: the setpoint [m] it now holds (None: none yet)."""
    return f'setpoint={None if setpoint is None else float(setpoint)!r}'

OPTIONAL_STREAMS = PRESSURE_TOPICS
# Every topic of the rig and its type: one table, which check_driver, the recorder and the docs
# read. A driver publishes or takes DRIVER_TOPICS (check_driver checks their types).
TOPIC_TYPES = {
    STATE_TOPIC: 'sensor_msgs/msg/JointState',
    PRESSURE_TOPICS[0]: 'sensor_msgs/msg/FluidPressure',
    PRESSURE_TOPICS[1]: 'sensor_msgs/msg/FluidPressure',
    COMMAND_TOPIC: 'sensor_msgs/msg/JointState',
    SETPOINT_TOPIC: 'std_msgs/msg/Float64',
    DIAGNOSTICS_TOPIC: 'diagnostic_msgs/msg/DiagnosticArray',
    CLOCK_TOPIC: 'rosgraph_msgs/msg/Clock',
    RECORDED_TOPIC: 'builtin_interfaces/msg/Time',
}
DRIVER_TOPICS = (STATE_TOPIC, *PRESSURE_TOPICS, COMMAND_TOPIC, DIAGNOSTICS_TOPIC)

NOMINAL_STATE_RATE = 1000.0  # [Hz] the rig's transducer rate (the paper's 1 ms sample)
NOMINAL_PERIOD_NS = 1_000_000  # [ns]
DEFAULT_WATCHDOG_TIMEOUT = 0.05  # [s]: 50 samples; a servo loop that misses 50 answers is dead
DIAGNOSTICS_PERIOD = 1.0  # [s]

# /diagnostics: the keys of a driver's status (the experiment counts trips from DIAG_TRIPS).
DIAG_RATE = 'state rate [Hz]'
DIAG_WATCHDOG = 'watchdog'  # 'ok' or 'tripped'
DIAG_TRIPS = 'watchdog trips'
DIAG_LATENCY_P50 = 'latency p50 [ms]'
DIAG_LATENCY_P99 = 'latency p99 [ms]'  # driver time at receipt - answered stamp
DIAG_VALID = 'valid commands'
DIAG_CLAMPED = 'clamped commands'
DIAG_INVALID = 'invalid commands'
DIAG_CPU_PER_TICK = 'cpu per tick [us]'  # the process's CPU time per tick over the period
# The emulator's recorder window (lockstep): ticks held for the recorder, and the times the plant
# went on without it (the recorder stopped acknowledging for record_timeout).
DIAG_RECORD_HOLDS = 'recorder holds'
DIAG_RECORD_TIMEOUTS = 'recorder timeouts'
DIAGNOSTIC_KEYS = (DIAG_RATE, DIAG_WATCHDOG, DIAG_TRIPS, DIAG_VALID, DIAG_CLAMPED, DIAG_INVALID)


@dataclass(frozen=True)
class ValveRange:
    """Coil-voltage range of a proportional valve: ``minimum`` and ``maximum`` open the two
    paths fully, ``centre`` closes both (all in V).

    The paper's valve is 0-5 V with 2.5 V centre; common 5/3 proportional spool valves take
    0-10 V with 5 V centre.
    """

    minimum: float = 0.0
    centre: float = 2.5
    maximum: float = 5.0

    def __post_init__(self):
        values = {'valve_min_voltage': self.minimum, 'valve_centre_voltage': self.centre,
                  'valve_max_voltage': self.maximum}
        for name, value in values.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or not -50.0 <= value <= 50.0:
                raise ValueError(f'{name} = {value!r} V must be a finite voltage in [-50, 50] V')
        if not self.minimum < self.centre < self.maximum:
            raise ValueError(f'valve voltages must satisfy valve_min_voltage < '
                             f'valve_centre_voltage < valve_max_voltage, got {self.minimum!r} < '
                             f'{self.centre!r} < {self.maximum!r} V')
        # [V] the spans of the two paths, computed once (convert runs at 1 kHz); not fields
        object.__setattr__(self, '_span_up', self.maximum - self.centre)
        object.__setattr__(self, '_span_down', self.centre - self.minimum)

    def clamp(self, voltage: float) -> float:
        """``voltage`` [V] limited to [minimum, maximum]."""
        return min(max(voltage, self.minimum), self.maximum)

    def opening(self, voltage: float) -> float:
        """Commanded opening in [-1, 1] (+1: chamber 1 to supply) for a voltage [V]."""
        offset = self.clamp(voltage) - self.centre
        return offset / (self._span_up if offset >= 0.0 else self._span_down)

    def voltage(self, opening: float) -> float:
        """The voltage [V] that commands ``opening`` in [-1, 1] (inverse of ``opening``)."""
        opening = min(max(opening, -1.0), 1.0)
        return self.centre + opening * (self._span_up if opening >= 0.0 else self._span_down)

    def convert(self, voltage: float, to: ValveRange) -> float:
        """The voltage on valve ``to`` that gives the same opening as ``voltage`` on this one.

        ``to.voltage(self.opening(voltage))`` in one call (it runs at 1 kHz), the same floats:
        the opening is in [-1, 1] already (``to.voltage``'s limit changes nothing, NaN stays
        NaN), and an opening of -0.0 gives the centre from either span.
        """
        offset = min(max(voltage, self.minimum), self.maximum) - self.centre  # clamp, inlined
        if offset >= 0.0:
            return to.centre + offset / self._span_up * to._span_up
        return to.centre + offset / self._span_down * to._span_down


PAPER_VALVE = ValveRange(0.0, 2.5, 5.0)

# Verdicts of CommandGate.accept
VALID, CLAMPED = 'valid', 'clamped'
NOT_FINITE = 'no finite voltage'  # NaN, inf, or no effort for the valve
NOT_THE_VALVE = 'no valve joint'  # e.g. a JointState naming another joint
FROM_THE_FUTURE = 'answers a state not yet published'
STALE = 'stale'  # answers a state older than the watchdog timeout
NOT_PUBLISHED = 'answers no published state'  # a stamp the driver never published
INVALID = (NOT_FINITE, NOT_THE_VALVE, FROM_THE_FUTURE, STALE, NOT_PUBLISHED)


@dataclass
class CommandGate:
    """The fail-safe every driver applies between the command topic and the valve (ROS-free:
    the caller passes its clock readings in).

    Parameters
    ----------
    valve : ValveRange
        The valve's voltage range [V].
    watchdog_timeout : float
        Longest time [s] without a valid command before the valve is centred.

    Notes
    -----
    The driver reports each state it publishes (``published``, its stamp in ns); ``accept``
    classifies one command, and only valid (or clamped) ones set the held voltage and feed the
    watchdog. ``output`` is the voltage to apply now: the held one, or the centre once the
    watchdog expired. Counters say what was refused since the last ``take_counts``. Change the
    timeout with ``set_watchdog_timeout`` (``published`` keeps it in ns too).
    """

    valve: ValveRange = field(default_factory=ValveRange)
    watchdog_timeout: float = DEFAULT_WATCHDOG_TIMEOUT
    held: float = math.nan
    last_valid: float | None = None  # [s] clock reading of the last valid command
    tripped: bool = False
    counts: dict = field(default_factory=dict)  # verdict -> commands, since take_counts
    refused: dict = field(default_factory=dict)  # invalid verdict -> commands, since the last valid
    # Stamps [ns] published within the last watchdog_timeout, oldest first (a set to look up).
    _recent: collections.deque = field(default_factory=collections.deque, repr=False)
    _recent_set: set = field(default_factory=set, repr=False)
    # [ns] watchdog_timeout, computed once for published (1 kHz); set_watchdog_timeout sets both
    _timeout_ns: int = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        check_watchdog_timeout(self.watchdog_timeout)
        self._timeout_ns = int(self.watchdog_timeout * 1e9)
        self.held = self.valve.centre

    @property
    def newest_ns(self) -> int | None:
        """Stamp [ns] of the newest published state (None before the first)."""
        return self._recent[-1] if self._recent else None

    def published(self, stamp_ns: int) -> None:
        """Record that the driver published a state stamped ``stamp_ns`` [ns] (the same stamp
        again, a re-published state, is fine; a stamp going backwards forgets the older ones)."""
        recent, recent_set = self._recent, self._recent_set
        if recent and stamp_ns <= recent[-1]:
            if stamp_ns == recent[-1]:
                return
            recent.clear()
            recent_set.clear()
        recent.append(stamp_ns)
        recent_set.add(stamp_ns)
        oldest = stamp_ns - self._timeout_ns
        while recent[0] < oldest:
            recent_set.discard(recent.popleft())

    def accept(self, now: float, answered_ns: int, voltage: float,
               has_valve: bool = True) -> str:
        """Classify a command received at clock reading ``now`` [s].

        ``answered_ns``: the stamp the command answers [ns]; ``voltage`` [V] (NaN if none);
        ``has_valve``: the command names the ``valve`` joint.
        Returns the verdict (``VALID``, ``CLAMPED`` or one of ``INVALID``).
        """
        newest = self.newest_ns
        if not has_valve:
            verdict = NOT_THE_VALVE
        elif not math.isfinite(voltage):
            verdict = NOT_FINITE
        elif newest is None or answered_ns > newest:
            verdict = FROM_THE_FUTURE
        elif (newest - answered_ns) * 1e-9 > self.watchdog_timeout:
            verdict = STALE
        elif answered_ns not in self._recent_set:
            verdict = NOT_PUBLISHED
        else:
            clamped = self.valve.clamp(voltage)
            verdict = VALID if clamped == voltage else CLAMPED
            self.held = clamped
            self.last_valid = now
            self.refused.clear()
            self.counts[verdict] = self.counts.get(verdict, 0) + 1
            return verdict
        self.counts[verdict] = self.counts.get(verdict, 0) + 1
        self.refused[verdict] = self.refused.get(verdict, 0) + 1
        return verdict

    def expired(self, now: float) -> bool:
        """True when no valid command came for ``watchdog_timeout`` (or none ever)."""
        return self.last_valid is None or now - self.last_valid > self.watchdog_timeout

    def output(self, now: float) -> float:
        """The voltage [V] to apply at clock reading ``now``: held, or centred by the
        watchdog. Sets ``tripped`` when the watchdog acts on a loop that was running."""
        if self.expired(now):
            self.tripped = self.last_valid is not None
            return self.valve.centre
        self.tripped = False
        return self.held

    def restart(self, now: float) -> None:
        """Centre the valve and restart the watchdog's count from ``now`` (after a hold or a
        reset: time the loop did not run is not time without commands)."""
        self.held = self.valve.centre
        self.tripped = False
        self.refused.clear()
        if self.last_valid is not None:
            self.last_valid = now

    def set_watchdog_timeout(self, seconds: float) -> None:
        """Change the timeout [s] (ValueError outside (0, 10] s)."""
        check_watchdog_timeout(seconds)
        self.watchdog_timeout = seconds
        self._timeout_ns = int(seconds * 1e9)

    def take_counts(self) -> dict:
        """Commands per verdict since the last call (and reset them)."""
        counts, self.counts = self.counts, {}
        return counts

    def trip_reason(self) -> str:
        """Why the watchdog acts: silence, or commands that were all invalid."""
        if not self.refused:
            return f'no valve command for {self.watchdog_timeout:g} s'
        return (f'no valid valve command for {self.watchdog_timeout:g} s (refused: '
                + invalid_summary(self.refused) + ')')


def check_watchdog_timeout(seconds: float) -> None:
    """ValueError unless ``seconds`` is a finite timeout in (0, 10] s."""
    if isinstance(seconds, bool) or not isinstance(seconds, (int, float)) \
            or not (math.isfinite(seconds) and 0.0 < seconds <= 10.0):
        raise ValueError(f'watchdog_timeout = {seconds!r} s must be in (0, 10] s')


def invalid_summary(counts: dict) -> str:
    """'12 no finite voltage, 3 stale' for the invalid verdicts of ``counts`` ('' if none)."""
    return ', '.join(f'{counts[v]} {v}' for v in INVALID if counts.get(v))


def driver_status(gate: CommandGate, counts: dict, active: bool, state_rate: float, trips: int,
                  latencies_ns) -> tuple[str, str, dict]:
    """(level, summary, values) of a driver's /diagnostics status.

    ``counts``: commands per verdict in the period (``gate.take_counts()``); ``state_rate`` [Hz]
    over the period; ``trips``: watchdog trips so far; ``latencies_ns``: the period's loop
    latencies [ns]. Level ``error`` while the watchdog holds the valve centred, ``warn`` when
    commands were refused or clamped, else ``ok``.
    """
    values = {
        DIAG_RATE: state_rate,
        DIAG_WATCHDOG: 'tripped' if gate.tripped else 'ok',
        DIAG_TRIPS: trips,
        DIAG_VALID: counts.get(VALID, 0),
        DIAG_CLAMPED: counts.get(CLAMPED, 0),
        DIAG_INVALID: sum(counts.get(v, 0) for v in INVALID),
    }
    latencies = sorted(latencies_ns)
    if latencies:
        values[DIAG_LATENCY_P50] = latencies[len(latencies) // 2] / 1e6
        values[DIAG_LATENCY_P99] = latencies[int(0.99 * (len(latencies) - 1))] / 1e6
    refused = invalid_summary(counts)
    if active and gate.tripped:
        return 'error', gate.trip_reason() + ': valve centred', values
    if refused:
        return 'warn', 'commands refused: ' + refused, values
    if counts.get(CLAMPED):
        return 'warn', f'{counts[CLAMPED]} commands clamped', values
    return 'ok', 'running' if active else 'inactive', values
