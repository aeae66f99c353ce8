"""The raw-CDR layouts against rclpy's own serialization: the bytes (every stream, edge values),
the reads (the template's layout at fixed offsets, anything else deserialized), and the bytes a
publisher of the message objects puts on the wire."""

import math
import random
import struct
import time

import numpy as np
import pytest
import rclpy
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from pneu_contract import cdr, messages
from pneu_runtime.loop import take_messages

MAX_SEC = 2 ** 31 - 1
STAMPS = [pytest.param(0, id='zero'), pytest.param(1_234_567_890_123, id='ordinary'),
          pytest.param(-1, id='negative-1ns'), pytest.param(-5_500_000_000, id='negative'),
          pytest.param(MAX_SEC * 1_000_000_000 + 999_999_999, id='largest')]
VALUES = [pytest.param((0.1, -0.25, 12.5), id='ordinary'),
          pytest.param((math.nan, math.nan, math.nan), id='nan'),
          pytest.param((math.inf, -math.inf, -0.0), id='inf-negative-zero'),
          pytest.param((5e-324, 1.7976931348623157e308, -1e-300), id='extremes')]


def _sensor(stamp_ns, x, force):
    joint = messages.state_messages(stamp_ns, x, 0.0, 0.0, 0.0, force)[0]
    joint.velocity = []
    return joint


# stream -> (layout, the equivalent message of (stamp, values), values it takes)
STREAMS = {
    'state': (cdr.STATE, lambda s, v: messages.state_messages(s, v[0], v[1], 0, 0, v[2])[0], 3),
    'pressure': (cdr.PRESSURE,
                 lambda s, v: messages.state_messages(s, 0, 0, v[0], v[0], 0)[1], 1),
    'command': (cdr.COMMAND, lambda s, v: messages.command_message(s, v[0]), 1),
    'clock': (cdr.CLOCK, lambda s, v: messages.clock_message(s), 0),
    'sensor-state': (cdr.SENSOR_STATE, lambda s, v: _sensor(s, v[0], v[1]), 2),
}


def wire_form(message) -> bytes:
    """serialize_message of ``message`` as a publisher sends it: the message's length, zero
    padding (serialize_message leaves stale bytes there and returns its size estimate)."""
    size, padding = cdr._padding(message)
    data = bytearray(serialize_message(message)[:size])
    for start, end in padding:
        data[start:end] = bytes(end - start)
    return bytes(data)


def same(a: float, b: float) -> bool:
    return struct.pack('<d', a) == struct.pack('<d', b)


@pytest.mark.parametrize('stream', STREAMS)
@pytest.mark.parametrize('stamp_ns', STAMPS)
@pytest.mark.parametrize('values', VALUES)
def test_bytes_are_serialize_message_of_the_equivalent_message(stream, stamp_ns, values):
    layout, build, count = STREAMS[stream]
    message = build(stamp_ns, values)
    assert layout.pack(stamp_ns, *values[:count]) == wire_form(message)


@pytest.mark.parametrize('stream', STREAMS)
@pytest.mark.parametrize('stamp_ns', STAMPS)
@pytest.mark.parametrize('values', VALUES)
def test_raw_read_equals_deserialize(stream, stamp_ns, values):
    layout, build, count = STREAMS[stream]
    data = serialize_message(build(stamp_ns, values))[:layout.size]  # stale padding kept
    read = layout.read(data)
    assert read[0] == messages.stamp_to_ns(_stamp(deserialize_message(data,
                                                                      layout.message_type)))
    assert read[0] == stamp_ns
    assert all(same(a, b) for a, b in zip(read[1:], values[:count], strict=True))


def _stamp(message):
    return message.clock if hasattr(message, 'clock') else message.header.stamp


def test_a_stamp_beyond_int32_seconds_is_refused():
    """serialize_message wraps such seconds silently; the layouts refuse them."""
    with pytest.raises(struct.error):
        cdr.STATE.pack((MAX_SEC + 1) * 1_000_000_000, 0.0, 0.0, 0.0)


# -- the precompiled Structs against the per-field reference they replaced (issue 21) --------

def _template(stream) -> bytes:
    layout, build, count = STREAMS[stream]
    return wire_form(build(0, (0.0, 0.0, 0.0)))


def reference_pack(layout, template: bytes, stamp_ns, *values) -> bytes:
    """Layout.pack as it was: each field patched into a copy of the template."""
    buffer = bytearray(template)
    struct.Struct('<iI').pack_into(buffer, layout.stamp_at, *divmod(stamp_ns, 1_000_000_000))
    for at, value in zip(layout.values_at, values, strict=True):
        struct.Struct('<d').pack_into(buffer, at, value)
    return bytes(buffer)


def _variable(stream) -> set:
    """Byte offsets a reader ignores or takes: options, stamp, values, alignment padding."""
    layout, build, count = STREAMS[stream]
    offsets = {2, 3, *range(layout.stamp_at, layout.stamp_at + 8)}
    offsets.update(i for at in layout.values_at for i in range(at, at + 8))
    for start, end in cdr._padding(build(0, (0.0, 0.0, 0.0)))[1]:
        offsets.update(range(start, end))
    return offsets


def reference_read(layout, template: bytes, variable: set, data):
    """Layout.read as it was: length and every fixed byte compared, fields unpacked one by one."""
    if len(data) != len(template) or any(data[i] != template[i] for i in range(len(data))
                                         if i not in variable):
        return None
    seconds, nanoseconds = struct.unpack_from('<iI', data, layout.stamp_at)
    return (seconds * 1_000_000_000 + nanoseconds,
            *(struct.unpack_from('<d', data, at)[0] for at in layout.values_at))


_NAN_PAYLOAD = struct.unpack('<d', struct.pack('<Q', 0x7ff4_0000_dead_beef))[0]  # signalling
EDGE_VALUES = [
    pytest.param(math.nan, id='nan'), pytest.param(-math.nan, id='negative-nan'),
    pytest.param(_NAN_PAYLOAD, id='nan-payload'), pytest.param(math.inf, id='inf'),
    pytest.param(-math.inf, id='-inf'), pytest.param(-0.0, id='negative-zero'),
    pytest.param(5e-324, id='subnormal'), pytest.param(-1.7976931348623157e308, id='-max'),
    pytest.param(3, id='int'), pytest.param(True, id='bool'),
    pytest.param(np.float64(0.1), id='numpy-float64'), pytest.param(np.float32(0.1), id='float32'),
]
EDGE_STAMPS = [
    pytest.param(0, id='zero'), pytest.param(-1, id='-1ns'),
    pytest.param(MAX_SEC * 1_000_000_000 + 999_999_999, id='int32-max-s'),
    pytest.param(-(MAX_SEC + 1) * 1_000_000_000, id='int32-min-s'),
    pytest.param(2 ** 62, id='huge'), pytest.param(-(MAX_SEC + 1) * 1_000_000_000 - 1,
                                                   id='below-int32-min-s'),
    pytest.param((MAX_SEC + 1) * 1_000_000_000, id='above-int32-max-s'),
    pytest.param(np.int64(1_234_567_890_123), id='numpy-int64'),
    pytest.param(1.5e9, id='float-stamp'),
]


def _outcome(call):
    """(bytes, None) or (None, (error type, message)) of ``call()``."""
    try:
        return call(), None
    except (struct.error, ValueError, TypeError) as error:
        return None, (type(error), str(error))


@pytest.mark.parametrize('stream', STREAMS)
@pytest.mark.parametrize('stamp_ns', EDGE_STAMPS)
@pytest.mark.parametrize('value', EDGE_VALUES)
def test_pack_gives_the_reference_bytes_or_its_error(stream, stamp_ns, value):
    """The same bytes, or the same error and message (int32 seconds exceeded: struct.error)."""
    layout, _, count = STREAMS[stream]
    values = (value, -0.25, value)[:count]
    expected = _outcome(lambda: reference_pack(layout, _template(stream), stamp_ns, *values))
    assert _outcome(lambda: layout.pack(stamp_ns, *values)) == expected
    # a failed pack leaves nothing behind for the next one
    assert layout.pack(7, *values) == reference_pack(layout, _template(stream), 7, *values)


@pytest.mark.parametrize('stream, number', [
    pytest.param(stream, number, id=f'{stream}-{number}-values')
    for stream, (_, _, count) in STREAMS.items() for number in (count - 1, count + 1)
    if number >= 0])
def test_another_number_of_values_is_a_value_error_and_leaves_nothing_behind(stream, number):
    layout, _, count = STREAMS[stream]
    with pytest.raises(ValueError):
        layout.pack(5, *[1.0] * number)
    values = (0.5, 1.5, 2.5)[:count]
    assert layout.pack(5, *values) == reference_pack(layout, _template(stream), 5, *values)


@pytest.mark.parametrize('stream', STREAMS)
def test_read_and_matches_agree_with_the_reference_for_every_changed_byte(stream):
    """Each byte in turn changed, the message cut or lengthened, bytearray and memoryview: a
    changed fixed byte (name, count, frame, length) is not the layout, anything else is read."""
    layout, _, count = STREAMS[stream]
    template, variable = _template(stream), _variable(stream)
    data = layout.pack(-1, *(math.nan, -0.0, math.inf)[:count])
    candidates = [data, data[:-1], data + b'\0', b'', bytearray(data), memoryview(data)]
    for i in range(len(data)):
        for flip in (0x01, 0xff):
            changed = bytearray(data)
            changed[i] ^= flip
            candidates.append(bytes(changed))
    for candidate in candidates:
        expected = reference_read(layout, template, variable, candidate)
        got = layout.read(candidate)
        assert (got is None) == (expected is None) == (not layout.matches(candidate))
        if got is not None:
            assert got[0] == expected[0]
            assert all(same(a, b) for a, b in zip(got[1:], expected[1:], strict=True))
    assert sum(layout.matches(c) for c in candidates) == 3 + 2 * len(variable)


def _command(names, efforts, frame=messages.FRAME_ID, positions=()):
    message = JointState(name=list(names), effort=list(efforts), position=list(positions))
    message.header.stamp.sec, message.header.frame_id = 3, frame
    return message


# Commands that are not the template's layout: each must be read as deserialize reads it.
OTHER_COMMANDS = [
    pytest.param(_command(['vaIve'], [2.0]), id='another-joint-same-length'),
    pytest.param(_command(['piston'], [2.0]), id='another-joint'),
    pytest.param(_command(['valves'], [2.0]), id='longer-name'),
    pytest.param(_command(['valv'], [2.0]), id='shorter-name'),
    pytest.param(_command(['valve'], []), id='empty-effort'),
    pytest.param(_command(['valve', 'other'], [1.0, 4.0]), id='more-joints'),
    pytest.param(_command(['other', 'valve'], [1.0, 4.0]), id='valve-second'),
    pytest.param(_command(['valve'], [1.0, 4.0]), id='two-efforts'),
    pytest.param(_command(['valve'], [2.0], positions=[0.5]), id='with-position'),
    pytest.param(_command(['valve'], [2.0], frame='base'), id='another-frame'),
    pytest.param(_command([], []), id='no-joint'),
]


@pytest.mark.parametrize('message', OTHER_COMMANDS)
def test_a_command_of_another_layout_goes_the_slow_path_and_is_never_misread(message):
    data = wire_form(message)
    assert cdr.COMMAND.read(data) is None
    expected = messages.command_values(message)
    got = cdr.command_values(data)
    assert got[0] == expected[0] and got[2] == expected[2]
    assert same(got[1], expected[1])


@pytest.mark.parametrize('message', [
    pytest.param(_command(['valve'], [2.0]), id='stale-padding-and-estimate-tail'),
    pytest.param(_command(['valve'], [math.nan]), id='nan-stale-padding'),
])
def test_serialize_message_bytes_are_read_as_their_message(message):
    """Stale padding is ignored; the 8-byte tail of serialize_message's estimate is another
    length, so it is deserialized: either way the values are the message's."""
    data = serialize_message(message)
    assert cdr.command_values(data) == pytest.approx(messages.command_values(message),
                                                     nan_ok=True)


def test_padding_content_is_ignored():
    data = bytearray(cdr.STATE.pack(7, 0.1, 0.2, 0.3))
    for start, end in cdr._padding(messages.state_messages(7, 0, 0, 0, 0, 0)[0])[1]:
        data[start:end] = b'\xff' * (end - start)
    assert cdr.STATE.read(bytes(data)) == (7, 0.1, 0.2, 0.3)


@pytest.mark.parametrize('message', [
    pytest.param(messages.state_messages(9, 0.1, 0.2, 0, 0, 3.0)[0], id='plant'),
    pytest.param(_sensor(9, 0.1, 3.0), id='no-velocity'),
    pytest.param(JointState(name=['rod', 'piston'], position=[1.0, 0.1]), id='second-joint'),
])
def test_state_values_equal_joint_state_values(message):
    expected = messages.joint_state_values(message)
    got = cdr.state_values(wire_form(message))
    assert all(same(a, b) for a, b in zip(got, expected, strict=True))


def test_a_state_without_the_piston_is_refused_as_joint_state_values_refuses_it():
    with pytest.raises(ValueError, match='piston'):
        cdr.state_values(wire_form(JointState(name=['rod'], position=[1.0])))


@pytest.mark.graph
def test_the_wire_carries_the_layouts_bytes():
    """Message objects published through Fast DDS and taken raw are the layouts' bytes."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=random.Random().randrange(200, 233))
    try:
        node = rclpy.create_node('cdr_wire', context=context)
        publisher = node.create_publisher(JointState, 'cdr_wire', messages.STREAM_QOS)
        subscription = node.create_subscription(JointState, 'cdr_wire', lambda m: None,
                                                messages.SENSOR_QOS, raw=True)
        deadline = time.monotonic() + 10.0
        while publisher.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        sent = [(messages.state_messages(5, 0.1, math.nan, 0, 0, -2.0)[0],
                 cdr.STATE.pack(5, 0.1, math.nan, -2.0)),
                (messages.command_message(-7, 2.5), cdr.COMMAND.pack(-7, 2.5)),
                (_sensor(11, 0.2, 1.0), cdr.SENSOR_STATE.pack(11, 0.2, 1.0))]
        for message, _ in sent:
            publisher.publish(message)
        taken = []
        while len(taken) < len(sent) and time.monotonic() < deadline:
            time.sleep(0.01)
            taken += take_messages(subscription)
        assert taken == [expected for _, expected in sent]
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
