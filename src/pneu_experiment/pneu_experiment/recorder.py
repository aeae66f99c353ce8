"""The experiment's recorder: it subscribes to every stream with the QoS its publishers offer
(as rosbag2 adapts), keeps each trial's serialized messages in memory as received (nothing is
deserialized or written in the 1 kHz loop), notes what the stall checks need, and writes the
trial's MCAP file after it.

Lockstep on the emulator, the recorder subscribes reliably and acknowledges on
``recorder/recorded`` the newest stamp up to which it holds every sample of every stream; the
plant runs at most its ``record_window`` ahead of that, so the record is complete by
construction, however loaded the machine: a recorder starved of CPU makes the plant wait
instead of losing samples. Realtime and physical rigs cannot wait for a recorder: there it
subscribes best effort, and a lost sample is a counted, reported loss; nothing answers to it
there, so it drains its deep queues every ``BATCH_PERIOD`` instead of waking for each message.
"""

from __future__ import annotations

import time
from pathlib import Path

from builtin_interfaces.msg import Time
from rclpy.serialization import serialize_message
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Float64

import pneu_recording as recording
from pneu_contract import contract, messages
from pneu_experiment.trial_record import TrialRecord

STATE, COMMAND, SETPOINT = messages.STATE_TOPIC, messages.COMMAND_TOPIC, messages.SETPOINT_TOPIC
PRESSURES = messages.PRESSURE_TOPICS
_CLASSES = {'sensor_msgs/msg/JointState': JointState,
            'sensor_msgs/msg/FluidPressure': FluidPressure, 'std_msgs/msg/Float64': Float64}
RECORDED = (STATE, *PRESSURES, COMMAND, SETPOINT)  # the topics of a trial's record
TOPICS = {topic: (_CLASSES[contract.TOPIC_TYPES[topic]], contract.TOPIC_TYPES[topic])
          for topic in RECORDED}  # topic -> (message class, type name)
PERIOD_NS = contract.NOMINAL_PERIOD_NS
# Acknowledge after this many new ticks (or ACK_PERIOD): a tenth of the plant's default 100 ms
# window, so the plant is never held by the acknowledgement's own pace.
ACK_TICKS = 10
ACK_PERIOD = 0.02  # [s]
# Realtime (no acknowledgements): the streams are drained this often, not on every message. A
# pass has a fixed cost (the full wait set of ~30 entities, a take from each emptied queue, the
# trial's stall and plausibility checks) that a longer period spreads over more messages: at
# 20 ms, 20 of each stream. RECORDER_DEPTH holds 10 s of each stream, and the stall checks work
# in tenths of seconds (stall_timeout 0.5 s).
BATCH_PERIOD = 0.02  # [s]
# Stamps that advance this much more than their receipts, from one state to the next, are a
# driver clock stepped forward (a driver that stalled, or ticks it skipped, advance stamps and
# receipts alike).
CLOCK_JUMP_NS = 500_000_000


class Contiguous:
    """The newest stamp up to which every tick of one stream's 1 ms grid has come (from a
    first stamp on), whatever order the samples come in."""

    def __init__(self, first_ns: int):
        self.high_ns = first_ns - PERIOD_NS
        self._ahead = set()

    def add(self, stamp_ns: int) -> None:
        if stamp_ns <= self.high_ns:
            return
        self._ahead.add(stamp_ns)
        while self.high_ns + PERIOD_NS in self._ahead:
            self.high_ns += PERIOD_NS
            self._ahead.discard(self.high_ns)


def clock_step(previous, received_before, stamps, receipts):
    """The first step of the driver's clock in one pass of states (``Recorder.stamp_step``).

    Parameters
    ----------
    previous, received_before : int or None
        The stamp and receive time [ns] of the state before the pass (None: none; a receive
        time None: a new window, no pace to compare).
    stamps, receipts : sequence of int
        The pass's stamps and receive times [ns], oldest first.

    Returns
    -------
    tuple of (int, int) or None
        (the stamp before the step [ns], the step [ns]: back, negative, beyond one period;
        forward, how far the stamps ran ahead of their receipts), or None: no step.
    """
    for stamp_ns, receive_ns in zip(stamps, receipts, strict=True):
        if previous is not None:
            if stamp_ns < previous:
                return previous, stamp_ns - previous - PERIOD_NS
            ahead = (0 if received_before is None
                     else (stamp_ns - previous) - (receive_ns - received_before))
            if ahead > CLOCK_JUMP_NS:
                return previous, ahead
        previous, received_before = stamp_ns, receive_ns
    return None


class Recorder:
    """Subscriptions, the trial record and the acknowledgements of one experiment node.

    Parameters
    ----------
    node : rclpy.node.Node
        The experiment node.
    loop : pneu_runtime.loop.StreamLoop
        Its loop: the streams are taken without an executor pass.
    """

    def __init__(self, node, loop):
        self.node, self.loop = node, loop
        self.resolved = {topic: node.resolve_topic_name(topic) for topic in TOPICS}
        self.offered = {}  # topic -> offered QoS profiles seen when the recording started
        self.record = None
        self.latest_state = None  # (stamp_ns, CDR bytes) of the newest state
        self._latest_receive_ns = None  # [ns] when it was received (None: no pace to compare)
        self.last_state_wall = self.last_new_state_wall = None  # [s] monotonic
        self.latest_answered_ns = -1  # the newest state stamp a command answered
        self.stamp_step = None  # (at stamp [ns], step [ns]): the driver's clock stepped
        self._ack_publisher = None
        self._acked = (None, 0.0)  # (stamp [ns], wall [s]) of the last acknowledgement
        self._grid = {}  # lockstep: topic -> Contiguous, while a window is open

    def start(self, acknowledge: bool) -> None:
        """Subscribe to every stream (once). ``acknowledge``: lockstep on the emulator
        (reliable subscriptions, acknowledgements on ``recorder/recorded``)."""
        if self.offered:
            return
        if acknowledge:
            self._ack_publisher = self.node.create_publisher(
                Time, messages.RECORDED_TOPIC, messages.RECORDED_QOS)
        else:
            self.loop.batch_period = BATCH_PERIOD
        for topic, (message_type, _) in TOPICS.items():
            self.offered[topic] = [info.qos_profile for info in
                                   self.node.get_publishers_info_by_topic(self.resolved[topic])]
            if topic == SETPOINT:  # the experiment's own: written per trial as it was sent
                continue
            record_batch = self._callback_for(topic)
            self.loop.add_stream(self.node.create_subscription(
                message_type, topic, lambda data, info, record=record_batch: record([(data, info)]),
                messages.recording_qos(self.offered[topic], reliable=acknowledge), raw=True),
                record_batch)

    def _callback_for(self, topic: str):
        """The callback of one pass's (CDR bytes, info) pairs of ``topic``."""
        def record_batch(taken: list):
            now_ns = time.time_ns()  # only for a middleware that gives no receive time
            datas, receipts = [], []
            for data, info in taken:  # one walk of the pass (no pairs built to be unzipped)
                datas.append(data)
                receipts.append(info.get('received_timestamp') or now_ns)
            self.add(topic, datas, receipts)

        return record_batch

    def add(self, topic: str, datas, receipts) -> None:
        """Keep the messages of one pass of ``topic``; note what the stall checks need (once a
        pass, not once a message).

        Parameters
        ----------
        topic : str
            One of ``RECORDED``.
        datas : sequence of bytes
            The messages as serialized (CDR), oldest first.
        receipts : sequence of int
            Their receive times [ns, the recorder's clock].
        """
        stamps = recording.cdr_header_stamps(datas)
        if topic == STATE:
            self._note_states(stamps, receipts, datas[-1])
        elif topic == COMMAND:
            self.latest_answered_ns = max(self.latest_answered_ns, *stamps)
        if self.record is not None:
            self.record.extend(topic, receipts, stamps, datas)
        if self._ack_publisher is not None:
            self._acknowledge(topic, stamps)

    def _note_states(self, stamps: list, receipts, newest: bytes) -> None:
        """The stall checks' view of the states of one pass (their stamps and receive times
        [ns]; the newest one's bytes): when one came, when a new one came, a driver clock that
        stepped (``stamp_step``: (stamp before it [ns], the step [ns]: back, negative, beyond one
        period; forward, how far the stamps ran ahead of their receipts))."""
        now = time.monotonic()
        self.last_state_wall = now
        previous = self.latest_state[0] if self.latest_state else None
        # A new state came unless every stamp is the one before it, i.e. the previous pass's.
        if previous is None or stamps.count(previous) != len(stamps):
            self.last_new_state_wall = now
        if self.stamp_step is None:  # the first step is the one told; none is looked for after
            self.stamp_step = clock_step(previous, self._latest_receive_ns, stamps, receipts)
        self.latest_state, self._latest_receive_ns = (stamps[-1], newest), receipts[-1]

    def _acknowledge(self, topic: str, stamps: list) -> None:
        """Lockstep: publish the newest stamp [ns] up to which every stream is held (outside
        a window: the newest state), given the ``stamps`` of one pass of ``topic``."""
        if self._grid:
            if topic in self._grid:
                grid = self._grid[topic]
                for stamp_ns in stamps:
                    grid.add(stamp_ns)
            held_ns = min(grid.high_ns for grid in self._grid.values())
        elif topic == STATE:
            held_ns = stamps[-1]
        else:
            return
        acked_ns, acked_wall = self._acked
        now = time.monotonic()
        if acked_ns is None or held_ns >= acked_ns + ACK_TICKS * PERIOD_NS or (
                held_ns > acked_ns and now - acked_wall > ACK_PERIOD):
            self._ack_publisher.publish(messages.time_message(held_ns))
            self._acked = (held_ns, now)

    @property
    def acknowledged_ns(self) -> int | None:
        """The newest stamp [ns] acknowledged to the plant (None: none, or no window)."""
        return self._acked[0] if self._ack_publisher is not None else None

    def open(self, start_ns: int, duration: float, grid_topics=()) -> TrialRecord:
        """Open the trial window [start_ns, start_ns + duration) [ns, s]; ``grid_topics``: the
        streams whose ticks the acknowledgements wait for (lockstep)."""
        self.record = TrialRecord(start_ns, start_ns + int(round(duration * 1e9)))
        self.stamp_step = None
        if self._ack_publisher is not None:
            self._grid = {topic: Contiguous(start_ns) for topic in grid_topics}
        if self.latest_state is not None:  # the current state counts as this trial's first
            stamp_ns, data = self.latest_state
            if stamp_ns >= start_ns:  # (when it came: a pause since is not the clock's pace)
                self.add(STATE, [data], [self._latest_receive_ns or time.time_ns()])
            else:  # the states before the window (another trial's) set no pace
                self._latest_receive_ns = None
        return self.record

    def close(self) -> TrialRecord:
        """The trial's record; the recorder keeps listening, with no window open."""
        record, self.record, self._grid = self.record, None, {}
        return record

    def write_mcap(self, path: Path, record: TrialRecord, metadata: dict,
                   setpoint: float) -> None:
        """The trial's messages as a rosbag2-compatible MCAP file (written to ``.partial``
        and renamed when complete), with the ``trial`` metadata and the step as it was sent."""
        channels = {self.resolved[topic]: recording.Channel(
            type_name, [recording.qos_mapping(q) for q in self.offered.get(topic, [])])
            for topic, (_, type_name) in TOPICS.items()}
        recorder = recording.McapRecorder(path, channels)
        recorder.add_metadata('trial', metadata)
        first = record.in_window(STATE)  # the step as it was sent: with the window's first state
        sent_ns = first[0][0] if first else time.time_ns()
        recorder.write(self.resolved[SETPOINT], sent_ns,
                       serialize_message(messages.setpoint_message(setpoint)), record.start_ns)
        received = sorted(((self.resolved[topic], receive_ns, data)
                           for topic in TOPICS if topic != SETPOINT
                           for receive_ns, _, data in record.messages.get(topic, [])),
                          key=lambda message: message[1])
        stamped = [self.resolved[topic] for topic in TOPICS if topic != SETPOINT]
        kept, _ = recording.trial_messages(received, record.start_ns, record.end_ns, stamped)
        for topic, receive_ns, data, publish_ns in kept:
            recorder.write(topic, receive_ns, data, publish_ns)
        recorder.close()
