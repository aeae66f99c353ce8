"""MCAP recording and replay: the trial round trip, recordings made before the rosbag2 layout,
the same-range helper, the QoS mapping, and clear errors for bad recordings."""

import struct

import numpy as np
import pytest
from mcap.writer import CompressionType, Writer
from rclpy.duration import Infinite
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message

import pneu_recording as recording
from pneu_contract import cdr, messages

TICK_NS = 1_000_000
START_NS = 5 * TICK_NS
RECEIVE_OFFSET_NS = 1_700_000_000_000_000_000  # the recorder's clock, unrelated to the stamps
TOPICS = {'/' + messages.STATE_TOPIC: 'sensor_msgs/msg/JointState',
          '/' + messages.PRESSURE_TOPICS[0]: 'sensor_msgs/msg/FluidPressure',
          '/' + messages.PRESSURE_TOPICS[1]: 'sensor_msgs/msg/FluidPressure',
          '/' + messages.COMMAND_TOPIC: 'sensor_msgs/msg/JointState'}
STAMPED = tuple(TOPICS)
CHANNELS = {**{topic: recording.Channel(type_name, [recording.STREAM_OFFERED_QOS])
               for topic, type_name in TOPICS.items()},
            '/' + messages.SETPOINT_TOPIC: recording.Channel(
                'std_msgs/msg/Float64', [recording.SETPOINT_OFFERED_QOS])}
STATE, P1, P2, COMMAND = STAMPED


def received_trial(ticks, skip_pressure_at=None, first_tick=0):
    """What a recorder receives over ``ticks`` ticks: (topic, receive time, CDR) in order."""
    received = [('/setpoint', RECEIVE_OFFSET_NS, serialize_message(messages.setpoint_message(0.1)))]
    for k in range(first_tick, first_tick + ticks):
        stamp = START_NS + k * TICK_NS
        joint, chamber_1, chamber_2 = messages.state_messages(stamp, 1e-3 * k, 0.1, 2e5 + k,
                                                              1e5, 0.5 * k)
        receive = RECEIVE_OFFSET_NS + stamp
        received.append((STATE, receive + 10, serialize_message(joint)))
        if k != skip_pressure_at:
            received.append((P1, receive + 20, serialize_message(chamber_1)))
        received.append((P2, receive + 30, serialize_message(chamber_2)))
        command = messages.command_message(stamp, 2.5 + 0.01 * k)
        received.append((COMMAND, receive + 400, serialize_message(command)))
    return received


def write_trial(path, ticks, skip_pressure_at=None, duration_ticks=None, trial=None):
    trial = trial or {}
    duration_ticks = duration_ticks or ticks
    kept, _ = recording.trial_messages(received_trial(ticks, skip_pressure_at), START_NS,
                                       START_NS + ticks * TICK_NS, STAMPED)
    recorder = recording.McapRecorder(path, CHANNELS)
    recorder.add_metadata('trial', {'trial': 7, 'm': 3.0, 'start_stamp_ns': START_NS,
                                    'duration': duration_ticks * 1e-3, **trial})
    for message in kept:
        recorder.write(*message)
    assert not path.exists()  # only a finished file gets its final name
    recorder.close()


# What the recorder wrote before it followed rosbag2: relative topic names, integer QoS, no
# rosbag2 record, zstd chunks, a sequence number per message.
OLD_QOS_TEMPLATE = ('- history: 1\n  depth: {depth}\n  reliability: 1\n  durability: {durability}\n'
                    '  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n'
                    '    sec: 9223372036\n    nsec: 854775807\n  liveliness: 1\n'
                    '  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n'
                    '  avoid_ros_namespace_conventions: false\n')


def write_old_style_trial(path, ticks, duration_ticks):
    with path.open('wb') as stream:
        writer = Writer(stream, compression=CompressionType.ZSTD)
        writer.start(profile='ros2', library='pneu-rig')
        schemas, channels = {}, {}
        for topic, channel in CHANNELS.items():
            if channel.type_name not in schemas:
                schemas[channel.type_name] = writer.register_schema(
                    name=channel.type_name, encoding='ros2msg',
                    data=recording.message_definition(channel.type_name).encode())
            latched = topic.endswith('setpoint')
            channels[topic] = writer.register_channel(
                topic=topic.lstrip('/'), message_encoding='cdr',
                schema_id=schemas[channel.type_name],
                metadata={'offered_qos_profiles': OLD_QOS_TEMPLATE.format(
                    depth=1 if latched else 1000, durability=1 if latched else 2)})
        writer.add_metadata('trial', {'trial': '7', 'm': '3.0', 'start_stamp_ns': str(START_NS),
                                      'duration': str(duration_ticks * 1e-3)})
        for sequence, (topic, _, data) in enumerate(received_trial(ticks), start=1):
            stamp = recording.cdr_header_stamp(data) if topic != '/setpoint' else START_NS
            writer.add_message(channels[topic], log_time=stamp, data=data, publish_time=stamp,
                               sequence=sequence)
        writer.finish()


def check_the_trial_arrays(metadata, arrays, ticks, lost_pressure=None):
    assert metadata['trial'] == '7' and float(metadata['m']) == 3.0
    np.testing.assert_allclose(arrays['t'], np.arange(ticks) * 1e-3, rtol=0, atol=1e-12)
    np.testing.assert_allclose(arrays['x'], 1e-3 * np.arange(ticks), rtol=0, atol=1e-15)
    np.testing.assert_allclose(arrays['v'], 0.1)
    np.testing.assert_allclose(arrays['force'], 0.5 * np.arange(ticks))
    np.testing.assert_allclose(arrays['u'], 2.5 + 0.01 * np.arange(ticks))
    np.testing.assert_allclose(arrays['P2'], 1e5)
    expected_p1 = 2e5 + np.arange(ticks, dtype=float)
    if lost_pressure is not None:
        expected_p1[lost_pressure] = np.nan
    np.testing.assert_allclose(arrays['P1'], expected_p1)  # NaN where the sample was lost


def test_a_trial_survives_the_round_trip(tmp_path):
    path = tmp_path / 'trial_07.mcap'
    write_trial(path, 20, skip_pressure_at=4, duration_ticks=15)
    metadata, arrays = recording.read_trial(path)
    check_the_trial_arrays(metadata, arrays, 15, lost_pressure=4)  # cropped to the duration
    assert recording.check_complete(metadata, arrays) is None


def test_recordings_made_before_the_rosbag2_layout_still_replay(tmp_path):
    path = tmp_path / 'trial_07.mcap'
    write_old_style_trial(path, 20, duration_ticks=15)
    metadata, arrays = recording.read_trial(path)
    check_the_trial_arrays(metadata, arrays, 15)
    assert recording.check_complete(metadata, arrays) is None


def test_header_stamp_is_read_without_deserializing():
    joint, _, _ = messages.state_messages(3_000_000_123, 0.0, 0.0, 1e5, 1e5, 0.0)
    assert recording.cdr_header_stamp(serialize_message(joint)) == 3_000_000_123
    with pytest.raises(ValueError, match='6 bytes is too short'):
        recording.cdr_header_stamp(b'\x00\x01\x00\x00\x01\x02')


def test_every_stream_of_a_trial_covers_the_same_ticks():
    # Ticks -3..12 received; the trial is ticks 0..9: the late messages of the previous trial
    # and the first of the next one go, the setpoint (no header) stays, and a state
    # re-published while the plant waited counts once in the distinct stamps.
    received = received_trial(16, first_tick=-3)
    received.insert(20, received[17])  # a re-published state of tick 1
    start, end = START_NS, START_NS + 10 * TICK_NS
    kept, spans = recording.trial_messages(received, start, end, STAMPED)
    for topic in STAMPED:
        stamps = [stamp for t, _, _, stamp in kept if t == topic]
        duplicates = 1 if topic == STATE else 0
        assert spans[topic] == recording.TopicSpan(start, end - TICK_NS, 10 + duplicates, 10)
        assert sorted(set(stamps)) == list(range(start, end, TICK_NS))
    assert spans['/setpoint'] == recording.TopicSpan(None, None, 1, 0)
    receive_times = [receive for _, receive, _, _ in kept]
    assert receive_times == [r for t, r, d in received if t == '/setpoint'
                             or start <= recording.cdr_header_stamp(d) < end]  # order kept
    for topic, receive, data, publish in kept:
        assert publish == (receive if topic == '/setpoint' else recording.cdr_header_stamp(data))


def test_a_stream_without_messages_in_the_trial_is_reported():
    received = [m for m in received_trial(10) if m[0] != P2]
    _, spans = recording.trial_messages(received, START_NS, START_NS + 10 * TICK_NS, STAMPED)
    assert spans[P2] == recording.TopicSpan(None, None, 0, 0)


@pytest.mark.parametrize('profile, expected', [
    pytest.param(messages.STREAM_QOS, recording.STREAM_OFFERED_QOS, id='stream'),
    pytest.param(messages.SETPOINT_QOS, recording.SETPOINT_OFFERED_QOS, id='setpoint'),
    pytest.param(messages.SENSOR_DATA_QOS,
                 {**recording.STREAM_OFFERED_QOS, 'depth': 5, 'reliability': 'best_effort'},
                 id='sensor-data'),
    pytest.param(QoSProfile(depth=3, deadline=Infinite, lifespan=Infinite),
                 {**recording.STREAM_OFFERED_QOS, 'depth': 3}, id='infinite-stays-infinite'),
])
def test_qos_mapping_of_rclpy_profiles(profile, expected):
    mapping = recording.qos_mapping(profile)
    assert mapping == dict(expected)
    assert list(mapping) == list(recording.QOS_KEYS)


@pytest.mark.parametrize('topic, channel, message', [
    pytest.param('piston/joint_states', CHANNELS['/piston/joint_states'],
                 "topic 'piston/joint_states': a recording needs fully qualified", id='relative'),
    pytest.param('/piston//joint_states', CHANNELS['/piston/joint_states'],
                 'fully qualified', id='empty-token'),
    pytest.param('/piston/joint_states', recording.Channel('JointState', []),
                 "'JointState' is not of the form pkg/msg/Type", id='type-name'),
    pytest.param('/piston/joint_states', recording.Channel('no_such_msgs/msg/Thing', []),
                 "'no_such_msgs' is not installed", id='unknown-package'),
    pytest.param('/piston/joint_states', recording.Channel(
        'sensor_msgs/msg/JointState', [{**recording.STREAM_OFFERED_QOS, 'history': 3}]),
        "/piston/joint_states: QoS history = 3 is not one of", id='integer-policy'),
    pytest.param('/piston/joint_states', recording.Channel(
        'sensor_msgs/msg/JointState', [{'depth': 10}]),
        'a mapping with the keys', id='missing-keys'),
    pytest.param('/piston/joint_states', recording.Channel(
        'sensor_msgs/msg/JointState', [{**recording.STREAM_OFFERED_QOS, 'depth': -1}]),
        'QoS depth = -1 must be an integer', id='negative-depth'),
])
def test_the_recorder_refuses_a_bad_channel_before_creating_a_file(tmp_path, topic, channel,
                                                                   message):
    path = tmp_path / 'trial_01.mcap'
    with pytest.raises(ValueError, match=message.replace('(', r'\(').replace('[', r'\[')):
        recording.McapRecorder(path, {topic: channel})
    assert list(tmp_path.iterdir()) == []


def test_the_recorder_refuses_an_unknown_topic_and_its_own_record(tmp_path):
    recorder = recording.McapRecorder(tmp_path / 'trial_01.mcap', CHANNELS)
    with pytest.raises(ValueError, match="topic 'piston/joint_states' is not a channel"):
        recorder.write('piston/joint_states', 1, b'\x00\x01\x00\x00', 1)
    with pytest.raises(ValueError, match="'rosbag2' is the bag's own"):
        recorder.add_metadata('rosbag2', {'x': 1})
    recorder.close()


def test_an_interrupted_trial_stays_a_partial_file(tmp_path):
    path = tmp_path / 'trial_01.mcap'
    with pytest.raises(KeyboardInterrupt), recording.McapRecorder(path, CHANNELS) as recorder:
        recorder.write(*recording.trial_messages(received_trial(3), 0, 2**62, STAMPED)[0][1])
        raise KeyboardInterrupt
    assert not path.exists()
    partial = tmp_path / 'trial_01.mcap.partial'
    assert partial.exists()
    readable, problems = recording.read_trials([partial])
    assert readable == [] and problems == [
        (partial, 'is a .partial file: the trial was interrupted while its file was written')]


# -- bad recordings ----------------------------------------------------------------------------
def _good_file(path):
    write_trial(path, 10)
    return path.read_bytes()


def make_empty(path):
    path.write_bytes(b'')


def make_ten_bytes(path):
    path.write_bytes(b'0123456789')


def make_text(path):
    path.write_text('trial,Ts,OS\n1,0.5,3.2\n')


def make_binary(path):
    path.write_bytes(np.random.default_rng(12).bytes(4096))


def make_truncated(path):
    data = _good_file(path)
    path.write_bytes(data[:len(data) // 2])


def make_first_ten_bytes(path):
    data = _good_file(path)
    path.write_bytes(data[:10])


def make_damaged(path):
    data = bytearray(_good_file(path))
    data[200:1200] = np.random.default_rng(3).bytes(1000)  # the chunk; both magics intact
    path.write_bytes(bytes(data))


def make_without_states(path):
    kept, _ = recording.trial_messages(received_trial(10), 0, 2**62, STAMPED)
    with recording.McapRecorder(path, CHANNELS) as recorder:
        for message in kept:
            if message[0] != STATE:
                recorder.write(*message)


def make_states_outside_the_trial(path):
    write_trial(path, 10, trial={'start_stamp_ns': START_NS + 20 * TICK_NS})


def make_bad_trial_record(path):
    write_trial(path, 10, trial={'duration': 'eight seconds'})


def make_a_folder(path):
    path.mkdir()


@pytest.mark.parametrize('make, reason', [
    pytest.param(make_empty, 'is empty', id='empty'),
    pytest.param(make_ten_bytes, "is not an MCAP file (it starts with b'01234567'", id='10-bytes'),
    pytest.param(make_text, 'is not an MCAP file', id='text'),
    pytest.param(make_binary, 'is not an MCAP file', id='binary'),
    pytest.param(make_truncated, 'is truncated: it ends without the MCAP footer', id='truncated'),
    pytest.param(make_first_ten_bytes, 'is truncated', id='first-10-bytes'),
    pytest.param(make_damaged, 'is damaged', id='damaged'),
    pytest.param(make_without_states, "has no piston states (no 'piston' joint", id='no-states'),
    pytest.param(make_states_outside_the_trial, 'has no piston states inside the trial',
                 id='states-outside-the-trial'),
    pytest.param(make_bad_trial_record, "trial record: duration = 'eight seconds' is not a "
                                        'number', id='bad-trial-record'),
    pytest.param(make_a_folder, 'cannot be read', id='folder'),
])
def test_a_bad_recording_gets_a_clear_error(tmp_path, make, reason):
    path = tmp_path / 'trial_03.mcap'
    make(path)
    with pytest.raises(recording.RecordingError) as raised:
        recording.read_trial(path)
    assert str(raised.value).startswith(f'{path}: ')
    assert reason in raised.value.reason
    assert isinstance(raised.value, ValueError)


# -- complete or partial -----------------------------------------------------------------------
def arrays_at(offsets_ms):
    return {'t': np.asarray(offsets_ms, dtype=float) * 1e-3}


@pytest.mark.parametrize('metadata, offsets_ms, expected', [
    pytest.param({'duration': '0.01'}, range(10), None, id='complete'),
    pytest.param({'duration': '0.01'}, range(9), None, id='last-tick-missing-within-slack'),
    pytest.param({'duration': '0.01'}, range(8), 'the piston states end at 0.007 s of the 0.01 s '
                                                 'trial', id='ends-early'),
    pytest.param({'duration': '0.01'}, range(2, 10), 'the piston states start 0.002 s after',
                 id='starts-late'),
    pytest.param({'duration': '0.01'}, [0.3, 2.1, 3.4, 5.2, 6.9, 8.05], None,
                 id='physical-rig-judged-by-its-last-stamp'),
    pytest.param({'duration': '0.01'}, [0.3, 2.1, 3.4, 5.2, 6.9, 7.95], 'end at 0.00795 s',
                 id='physical-rig-ends-early'),
    pytest.param({'duration': '0.01', 'complete': 'false', 'incomplete_reason': 'stopped by user'},
                 range(10), 'stopped by user', id='marked-incomplete'),
    pytest.param({'duration': '0.01', 'complete': 'False'}, range(10),
                 'its trial record marks it incomplete', id='marked-incomplete-no-reason'),
    pytest.param({'duration': '0.01', 'complete': 'true'}, range(10), None, id='marked-complete'),
    pytest.param({}, range(3), None, id='no-duration-nothing-to-judge'),
])
def test_check_complete(metadata, offsets_ms, expected):
    reason = recording.check_complete(metadata, arrays_at(offsets_ms))
    if expected is None:
        assert reason is None
    else:
        assert expected in reason


def test_one_bad_file_does_not_fail_a_folder(tmp_path):
    good, short, broken = (tmp_path / f'trial_0{i}.mcap' for i in (1, 2, 3))
    partial = tmp_path / 'trial_04.mcap.partial'
    write_trial(good, 10)
    write_trial(short, 5, duration_ticks=10)  # the record stops half-way through the trial
    make_truncated(broken)
    partial.write_bytes(b'\x89MCAP0\r\n')
    readable, problems = recording.read_trials([good, short, broken, partial])
    assert [path for path, _, _ in readable] == [good]
    assert [path for path, _ in problems] == [short, broken, partial]
    reasons = [reason for _, reason in problems]
    assert reasons[0] == 'partial: the piston states end at 0.004 s of the 0.01 s trial'
    assert reasons[1].startswith('is truncated') and reasons[2].startswith('is a .partial file')


MS = 1_000_000  # [ns]


def _little_endian(stamp_ns):
    """A serialized JointState (little endian, as rclpy writes it) stamped ``stamp_ns``."""
    return cdr.STATE.pack(stamp_ns, 0.0, 0.0, 0.0)


def _big_endian(stamp_ns):
    """A big-endian CDR header (encapsulation 0x0000) stamped ``stamp_ns``, then a payload."""
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    return bytes([0, 0, 0, 0]) + struct.pack('>iI', sec, nanosec) + b'\x00' * 8


@pytest.mark.parametrize('datas', [
    pytest.param([_little_endian(k * MS + 7) for k in range(20)], id='little endian'),
    pytest.param([_big_endian(5 * MS), _big_endian(6 * MS)], id='big endian'),
    pytest.param([_little_endian(3 * MS), _big_endian(4 * MS), _little_endian(-2 * MS)],
                 id='mixed, negative'),
    pytest.param([_little_endian(0)], id='one'),
])
def test_a_pass_of_stamps_is_read_as_each_message_alone(datas):
    assert recording.cdr_header_stamps(datas) == [recording.cdr_header_stamp(data)
                                                  for data in datas]


@pytest.mark.parametrize('datas', [pytest.param([_little_endian(0), b''], id='empty'),
                                   pytest.param([b'\x00\x01' + b'\x00' * 8], id='10 bytes')])
def test_a_message_too_short_for_a_header_is_an_error_naming_its_length(datas):
    with pytest.raises(ValueError, match='bytes is too short'):
        recording.cdr_header_stamps(datas)
