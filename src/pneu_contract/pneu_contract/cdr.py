"""The 1 kHz streams as serialized CDR: no message objects on the hot path.

A ``Layout`` is the CDR of one message shape (the frame, the joint names and the sequence
lengths fixed; the stamp and some float64 fields variable). It is built once from a template:
``serialize_message`` of a message of that shape with sentinel values, whose offsets are then
found in the bytes. Publishing packs the stamp and the values between the template's bytes with
one precompiled ``struct.Struct``; reading checks that a message has the template's layout (its
length and every byte that is not a stamp, a value or alignment padding) and unpacks the fixed
offsets with one Struct.
A message of another layout (another joint, more joints, a name of another length, no effort, a
big-endian sender) is not the template's and goes to the slow path: ``deserialize_message`` and
the functions of ``pneu_contract.messages``. It is never misread.

What a publisher of the message object sends (Fast DDS, taken raw): the CDR with zero padding,
exactly as long as the message. ``serialize_message`` differs from that: it leaves whatever was
in its buffer in the alignment padding (seen: bytes of earlier strings) and returns its size
estimate, up to 8 bytes more than the message. The layouts therefore zero the padding, cut the
template to the message's length, and ignore the padding of what they read: the bytes on the
wire are those the message objects give.

Measured (bench/pingpong.py, 2 cores): a raw-CDR round trip costs each side about half the CPU
of one with message objects.
"""

from __future__ import annotations

import operator
import struct
from collections.abc import Callable

from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from pneu_contract import messages

_STAMP = struct.Struct('<iI')  # builtin_interfaces/Time: int32 sec, uint32 nanosec
_FLOAT64 = struct.Struct('<d')
_ENCAPSULATION = 4  # bytes: representation (CDR_LE = 00 01) and options; alignment starts after
_OPTIONS = (2, 4)  # the encapsulation options: padding at the end, not content (ignored)
_SIZES = {'boolean': 1, 'octet': 1, 'char': 1, 'int8': 1, 'uint8': 1, 'int16': 2, 'uint16': 2,
          'int32': 4, 'uint32': 4, 'float': 4, 'int64': 8, 'uint64': 8, 'double': 8}
# Sentinels: a stamp and values that appear nowhere else in a template's bytes.
_SENTINEL_STAMP_NS = 727_333_917 * 1_000_000_000 + 439_041_101
_SENTINELS = tuple(float.fromhex(f'0x1.{k}5a5a5a5a5a5ap+{300 + k}') for k in range(1, 8))


def _padding(message) -> tuple[int, list[tuple[int, int]]]:
    """(length, padding regions [start, end)) of ``message`` serialized as CDR_LE (XCDR1)."""
    padding = []
    offset = 0  # from the end of the encapsulation

    def align(size):
        nonlocal offset
        pad = -offset % size
        if pad:
            padding.append((_ENCAPSULATION + offset, _ENCAPSULATION + offset + pad))
        offset += pad

    def walk(kind: str, value):
        nonlocal offset
        if kind.startswith('sequence<'):
            align(4)
            offset += 4
            for item in value:
                walk(kind[len('sequence<'):-1], item)
        elif kind == 'string':
            align(4)
            offset += 4 + len(value.encode()) + 1
        elif kind in _SIZES:
            align(_SIZES[kind])
            offset += _SIZES[kind]
        elif '/' in kind:  # a nested message: its members align, not the message
            for name, member in value.get_fields_and_field_types().items():
                walk(member, getattr(value, name))
        else:
            raise ValueError(f'no CDR layout for the field type {kind!r}')

    walk('/', message)
    return _ENCAPSULATION + offset, padding


def _find_once(data: bytes, pattern: bytes, what: str) -> int:
    at = data.find(pattern)
    if at < 0 or data.find(pattern, at + 1) >= 0:
        raise ValueError(f'{what} is not once in the template (found at {at})')
    return at


class Layout:
    """The CDR of one message shape, with the stamp and ``count`` float64 values variable.

    Parameters
    ----------
    build : callable
        ``build(stamp_ns, *values)`` -> the message of this shape (stamp [ns], the values in
        their SI units); called once, with sentinels.
    count : int
        How many float64 values ``build`` takes.
    """

    def __init__(self, build: Callable, count: int):
        message = build(_SENTINEL_STAMP_NS, *_SENTINELS[:count])
        self.message_type = type(message)
        serialized = serialize_message(message)
        size, padding = _padding(message)
        # serialize_message's buffer is as long as its size estimate, which can exceed the
        # message (by 8 bytes for a command: alignment for its empty sequences); a publisher
        # sends the message alone.
        if size > len(serialized):
            raise ValueError(f'{self.message_type.__name__}: CDR walk gives {size} bytes, '
                             f'serialize_message {len(serialized)}')
        template = bytearray(serialized[:size])
        for start, end in padding:
            template[start:end] = bytes(end - start)
        seconds, nanoseconds = divmod(_SENTINEL_STAMP_NS, 1_000_000_000)
        self.stamp_at = _find_once(template, _STAMP.pack(seconds, nanoseconds), 'the stamp')
        self.values_at = tuple(_find_once(template, _FLOAT64.pack(value), f'value {i}')
                               for i, value in enumerate(_SENTINELS[:count]))
        variable = sorted([_OPTIONS, (self.stamp_at, self.stamp_at + _STAMP.size), *padding,
                           *((at, at + 8) for at in self.values_at)])
        fixed = []  # (start, end): where a message of this layout has the template's bytes
        start = 0
        for begin, end in variable:
            if begin > start:
                fixed.append((start, begin))
            start = max(start, end)
        if start < size:
            fixed.append((start, size))
        self.size = size
        self._compile(bytes(template), fixed)

    def _compile(self, template: bytes, fixed: list[tuple[int, int]]) -> None:
        """One Struct each for pack and read: at 1 kHz a per-field loop of pack_into and
        slice compares costs several times one precompiled call (issue 21)."""
        # (offset, code, placeholder arguments): the stamp, then the values
        fields = [(self.stamp_at, 'iI', [0, 0]), *((at, 'd', [0.0]) for at in self.values_at)]
        if [at for at, _, _ in fields] != sorted(at for at, _, _ in fields):
            raise ValueError(f'{self.message_type.__name__}: the stamp and the values are not '
                             f'in this order in the CDR')
        # pack: the whole message, the template's bytes before each field as an 's' span (an
        # 'x' pad would write zeros there). A value always has such a span before it (its
        # sequence's length at least), so the arguments are: head, seconds, nanoseconds,
        # span, value, span, value, ..., tail.
        packing, arguments, position = '<', [], 0
        for at, code, placeholders in fields:
            if at == position:
                raise ValueError(f'{self.message_type.__name__}: no fixed bytes before the '
                                 f'field at {at}')
            packing += f'{at - position}s{code}'
            arguments += [template[position:at], *placeholders]
            position = at + 8  # both the stamp and a float64 are 8 bytes
        packing += f'{self.size - position}s'
        arguments.append(template[position:])
        self._pack = struct.Struct(packing).pack
        self._arguments = arguments
        self._values = slice(4, 4 + 2 * len(self.values_at), 2)
        # read: the fixed spans compared in one go, the stamp to the last value in one unpack
        # ('x' skips what lies between them)
        self._fixed_of = operator.itemgetter(*(slice(start, end) for start, end in fixed),
                                             slice(0, 0))  # the empty slice keeps it a tuple
        self._fixed = (*(template[start:end] for start, end in fixed), b'')
        reading, position = '<', self.stamp_at
        for at, code, _ in fields:
            reading += f'{at - position}x{code}'
            position = at + 8
        self._unpack = struct.Struct(reading).unpack_from

    def pack(self, stamp_ns: int, *values: float) -> bytes:
        """The serialized message stamped ``stamp_ns`` [ns] with ``values`` (SI units).

        Returns
        -------
        bytes
            What ``publish`` sends (struct.error if the stamp's seconds exceed int32,
            ValueError for another number of values).
        """
        arguments = self._arguments
        arguments[1:3] = divmod(stamp_ns, 1_000_000_000)
        arguments[self._values] = values  # an extended slice: ValueError if not count values
        return self._pack(*arguments)

    def matches(self, data: bytes) -> bool:
        """True if ``data`` is a message of this layout (length, names, counts, frame)."""
        return len(data) == self.size and self._fixed_of(data) == self._fixed

    def read(self, data: bytes):
        """(stamp [ns], *values) of ``data``, or None if it is not of this layout."""
        if len(data) != self.size or self._fixed_of(data) != self._fixed:  # matches, inlined
            return None
        fields = self._unpack(data, self.stamp_at)
        return (fields[0] * 1_000_000_000 + fields[1], *fields[2:])


def _sensor_state(stamp_ns: int, position: float, force: float) -> JointState:
    """A driver's state without a velocity transducer (the driver double's)."""
    joint, _, _ = messages.state_messages(stamp_ns, position, 0.0, 0.0, 0.0, force)
    joint.velocity = []
    return joint


# The plant's streams: state (position [m], velocity [m/s], force [N]), a chamber pressure
# [Pa] (variance 0), the valve command [V], /clock.
STATE = Layout(lambda stamp_ns, x, v, force: messages.state_messages(
    stamp_ns, x, v, 0.0, 0.0, force)[0], 3)
PRESSURE = Layout(lambda stamp_ns, p: messages.state_messages(stamp_ns, 0.0, 0.0, p, p, 0.0)[1],
                  1)
COMMAND = Layout(messages.command_message, 1)
CLOCK = Layout(messages.clock_message, 0)
# A driver with no velocity transducer: state (position [m], force [N]).
SENSOR_STATE = Layout(_sensor_state, 2)


def pressure_layout(variance: float) -> Layout:
    """A chamber pressure [Pa] with a constant ``variance`` [Pa^2] (a driver's transducer)."""
    def build(stamp_ns, pressure):
        message = messages.state_messages(stamp_ns, 0.0, 0.0, pressure, pressure, 0.0)[1]
        message.variance = float(variance)
        return message

    return Layout(build, 1)


def state_values(data: bytes):
    """(stamp [ns], position [m], velocity [m/s], force [N]) of a serialized JointState, as
    ``messages.joint_state_values`` (ValueError without the piston's position; NaN for what is
    absent): at fixed offsets for the plant's and a sensor driver's layouts, else deserialized.
    """
    values = STATE.read(data)
    if values is not None:
        return values
    values = SENSOR_STATE.read(data)
    if values is not None:
        stamp_ns, position, force = values
        return stamp_ns, position, float('nan'), force
    return messages.joint_state_values(deserialize_message(data, JointState))


def command_values(data: bytes):
    """(answered stamp [ns], voltage [V], names the valve) of a serialized command, as
    ``messages.command_values``: at fixed offsets for the template's layout (one joint,
    ``valve``, with an effort), else deserialized (the gate judges what that gives)."""
    values = COMMAND.read(data)
    if values is not None:
        return values[0], values[1], True
    return messages.command_values(deserialize_message(data, JointState))
