"""The trial window: which of the messages a recorder received belong to a trial.

``in_trial`` is the project's one window rule: ``trial_messages`` applies it to what a
recorder received, and the experiment's ``TrialRecord`` to what it holds.
"""

from __future__ import annotations

import operator
import struct
from collections.abc import Iterable
from typing import NamedTuple


class TopicSpan(NamedTuple):
    """The stamps [ns] one topic covers in a trial: first and last (None without any), messages
    and distinct stamps (a state re-published while the plant waited counts once)."""

    first_ns: int | None
    last_ns: int | None
    count: int
    distinct: int


def cdr_header_stamp(data: bytes) -> int:
    """Header stamp of a serialized message whose first field is a std_msgs/Header.

    CDR: a 4-byte encapsulation header (byte 1 is 1 for little endian), then the stamp's int32
    sec and uint32 nanosec; reading them avoids deserializing every recorded message.

    Parameters
    ----------
    data : bytes
        The serialized (CDR) message.

    Returns
    -------
    int
        The stamp [ns since the epoch of the stamping clock].

    Raises
    ------
    ValueError
        If ``data`` is shorter than 12 bytes (it cannot start with a header).
    """
    if len(data) < 12:
        raise ValueError(f'a serialized message of {len(data)} bytes is too short to start with '
                         'a std_msgs/Header (at least 12 bytes)')
    endian = '<' if data[1] == 1 else '>'
    sec, nanosec = struct.unpack_from(f'{endian}iI', data, 4)
    return sec * 1_000_000_000 + nanosec


# The header stamp of a little-endian CDR message (after its 4-byte encapsulation header), read
# for a whole batch at once; any other message is read by cdr_header_stamp.
_LITTLE_STAMP = struct.Struct('<4xiI')
_ENDIANNESS = operator.itemgetter(1)  # the encapsulation byte that is 1 for little endian


def cdr_header_stamps(datas) -> list:
    """``cdr_header_stamp`` of each of a batch of serialized messages (a recorder's pass),
    little-endian ones unpacked in one go.

    Parameters
    ----------
    datas : sequence of bytes
        The serialized (CDR) messages, each starting with a std_msgs/Header.

    Returns
    -------
    list of int
        Their stamps [ns], in the same order.

    Raises
    ------
    ValueError
        As ``cdr_header_stamp``, for a message too short to start with a header.
    """
    try:
        if set(map(_ENDIANNESS, datas)) == {1}:
            return [sec * 1_000_000_000 + nanosec
                    for sec, nanosec in map(_LITTLE_STAMP.unpack_from, datas)]
    except (IndexError, struct.error):  # too short for a header: its error names the length
        pass
    return [cdr_header_stamp(data) for data in datas]


def in_trial(stamp_ns: int, start_ns: int, end_ns: int) -> bool:
    """Whether a message belongs to a trial: the start is inside, the end is not; the stamp
    decides, not the receive time.

    Parameters
    ----------
    stamp_ns : int
        The message's header stamp [ns].
    start_ns, end_ns : int
        The trial's first stamp and the stamp after its last [ns].

    Returns
    -------
    bool
        ``start_ns <= stamp_ns < end_ns``.
    """
    return start_ns <= stamp_ns < end_ns


def trial_messages(received: Iterable[tuple[str, int, bytes]], start_ns: int, end_ns: int,
                   stamped: Iterable[str]) -> tuple[list, dict[str, TopicSpan]]:
    """The messages of a trial [start_ns, end_ns), ready for ``McapRecorder.write``.

    The contract, for every caller:

    * A message of a ``stamped`` topic is kept when its header stamp lies in
      [start_ns, end_ns): the start is inside, the end is not. Its stamp, not its receive
      time, decides (a command is stamped with the state it answers), so every stream covers
      the same ticks whatever the transport delayed. A stamp before the start or at or after
      the end drops the message, silently; nothing is clipped or re-stamped.
    * Every receipt in the window is kept, repeated stamps included (a state re-published
      while the plant waited, and its answer): the recording holds what was received.
      ``TopicSpan.distinct`` counts each stamp once, for judging.
    * A message of a topic not in ``stamped`` (one without a header, e.g. the setpoint) is kept
      whatever its receive time, with the receive time as its publish time (as rosbag2 does
      when it has no send time).
    * The order received is kept.

    Parameters
    ----------
    received : iterable of (topic, receive time [ns], serialized message)
        Everything the recorder received, in the order received.
    start_ns, end_ns : int
        The trial's first stamp and the stamp after its last [ns].
    stamped : iterable of str
        The topics whose messages start with a std_msgs/Header.

    Returns
    -------
    messages : list of (topic, receive time [ns], serialized message, publish time [ns])
        The kept messages in the order received; the publish time is the header stamp (the
        receive time for an unstamped topic).
    spans : dict of str to TopicSpan
        topic -> ``TopicSpan`` of the kept messages, for every ``stamped`` topic (count 0 and
        first/last None when none was kept) and every other topic seen (its first/last None,
        distinct 0: it has no stamps).

    Raises
    ------
    ValueError
        A message of a ``stamped`` topic too short to hold a header (``cdr_header_stamp``).
    """
    stamped = set(stamped)
    kept = []
    stamps = {topic: [] for topic in stamped}
    counts = dict.fromkeys(stamped, 0)
    for topic, receive_ns, data in received:
        if topic in stamped:
            stamp_ns = cdr_header_stamp(data)
            if not in_trial(stamp_ns, start_ns, end_ns):
                continue
            stamps[topic].append(stamp_ns)
        else:
            stamp_ns = receive_ns
        counts[topic] = counts.get(topic, 0) + 1
        kept.append((topic, receive_ns, data, stamp_ns))
    spans = {}
    for topic, count in counts.items():
        seen = stamps.get(topic, [])
        spans[topic] = TopicSpan(min(seen, default=None), max(seen, default=None), count,
                                 len(set(seen)))
    return kept, spans
