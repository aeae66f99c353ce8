"""A trial file read back with the ``mcap`` library alone (no project code): every field
rosbag2 (Jazzy, rosbag2_storage_mcap) writes, as its sources lay it out.

References (github.com/ros2/rosbag2): rosbag2_storage_mcap/src/mcap_storage.cpp (channels,
messages, the ``rosbag2`` record), rosbag2_storage/src/rosbag2_storage/qos.cpp (the QoS YAML),
rosbag2_storage/include/rosbag2_storage/yaml.hpp (the BagMetadata YAML, version 9).
"""

import json
from pathlib import Path

import pytest
import yaml
from ament_index_python.packages import get_package_share_directory
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import serialize_message

import pneu_recording as recording
from pneu_contract import messages

TICKS = 50
START_NS = 2_000_000_000
TICK_NS = 1_000_000
CLOCK_NS = 1_700_000_000_000_000_000  # the recorder's receive clock
LATENCY_NS = {'/piston/joint_states': 40_000, '/chamber1/pressure': 41_000,
              '/chamber2/pressure': 42_000, '/valve/command': 350_000}
TYPES = {'/piston/joint_states': 'sensor_msgs/msg/JointState',
         '/chamber1/pressure': 'sensor_msgs/msg/FluidPressure',
         '/chamber2/pressure': 'sensor_msgs/msg/FluidPressure',
         '/valve/command': 'sensor_msgs/msg/JointState',
         '/setpoint': 'std_msgs/msg/Float64'}
QOS_KEYS = ['history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
            'liveliness', 'liveliness_lease_duration', 'avoid_ros_namespace_conventions']
INFINITE = {'sec': 9223372036, 'nsec': 854775807}
STREAM_QOS = {'history': 'keep_last', 'depth': 1000, 'reliability': 'reliable',
              'durability': 'volatile', 'deadline': INFINITE, 'lifespan': INFINITE,
              'liveliness': 'automatic', 'liveliness_lease_duration': INFINITE,
              'avoid_ros_namespace_conventions': False}
SETPOINT_QOS = {**STREAM_QOS, 'depth': 1, 'durability': 'transient_local'}
BAG_KEYS = ['version', 'storage_identifier', 'duration', 'starting_time', 'message_count',
            'topics_with_message_count', 'compression_format', 'compression_mode',
            'relative_file_paths', 'files', 'custom_data', 'ros_distro']
TOPIC_KEYS = ['name', 'type', 'serialization_format', 'offered_qos_profiles',
              'type_description_hash']


def installed_hash(type_name):
    """The RIHS01 hash in the JSON the message package installs."""
    package, _, name = type_name.partition('/msg/')
    path = Path(get_package_share_directory(package)) / 'msg' / f'{name}.json'
    hashes = json.loads(path.read_text())['type_hashes']
    return next(h['hash_string'] for h in hashes if h['type_name'] == type_name)


@pytest.fixture(scope='module')
def trial_file(tmp_path_factory):
    """A trial written by the recorder; returns (path, what was written per topic)."""
    path = tmp_path_factory.mktemp('bag') / 'trial_09.mcap'
    channels = {topic: recording.Channel(type_name, [recording.STREAM_OFFERED_QOS])
                for topic, type_name in TYPES.items() if topic != '/setpoint'}
    channels['/setpoint'] = recording.Channel(TYPES['/setpoint'],
                                              [recording.SETPOINT_OFFERED_QOS])
    written = {topic: [] for topic in TYPES}  # (log time, publish time)
    with recording.McapRecorder(path, channels) as recorder:
        recorder.add_metadata('trial', {'trial': 9, 'start_stamp_ns': START_NS,
                                        'duration': TICKS * 1e-3})
        setpoint = serialize_message(messages.setpoint_message(0.1))
        recorder.write('/setpoint', CLOCK_NS, setpoint, CLOCK_NS)
        written['/setpoint'].append((CLOCK_NS, CLOCK_NS))
        for k in range(TICKS):
            stamp = START_NS + k * TICK_NS
            joint, chamber_1, chamber_2 = messages.state_messages(stamp, 1e-3 * k, 0.0, 3e5,
                                                                  1e5, 1.0)
            command = messages.command_message(stamp, 2.5)
            for topic, message in zip(LATENCY_NS, (joint, chamber_1, chamber_2, command),
                                      strict=True):
                receive = CLOCK_NS + stamp + LATENCY_NS[topic]
                recorder.write(topic, receive, serialize_message(message), stamp)
                written[topic].append((receive, stamp))
    return path, written


@pytest.fixture(scope='module')
def raw(trial_file):
    path, _ = trial_file
    with path.open('rb') as stream:
        reader = make_reader(stream)
        header = reader.get_header()
        summary = reader.get_summary()
        metadata = {record.name: dict(record.metadata) for record in reader.iter_metadata()}
        messages_read = [(channel.topic, message)
                         for _, channel, message in reader.iter_messages(log_time_order=False)]
    return header, summary, metadata, messages_read


def test_the_header_is_the_ros2_profile(raw):
    header, _, _, _ = raw
    assert header.profile == 'ros2'
    assert header.library == recording.LIBRARY


def test_chunks_are_uncompressed_as_rosbag2_writes_by_default(raw):
    _, summary, _, _ = raw
    assert summary.chunk_indexes and {c.compression for c in summary.chunk_indexes} == {''}


def test_schemas_are_ros2msg_with_the_full_definition(raw):
    _, summary, _, _ = raw
    schemas = {schema.name: schema for schema in summary.schemas.values()}
    assert set(schemas) == set(TYPES.values())  # one schema per type
    for name, schema in schemas.items():
        assert schema.encoding == 'ros2msg'
        package, _, type_ = name.partition('/msg/')
        own = (Path(get_package_share_directory(package)) / 'msg' / f'{type_}.msg').read_text()
        assert schema.data.decode().startswith(own)
    joint_state = schemas['sensor_msgs/msg/JointState'].data.decode()
    assert [line for line in joint_state.splitlines() if line.startswith('MSG: ')] == [
        'MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time']
    assert f'\n{"=" * 80}\nMSG: std_msgs/Header\n' in joint_state


def test_the_dependencies_come_depth_first_in_sorted_order():
    # LocalMessageDefinitionSource::get_full_text: DiagnosticArray's dependencies are
    # {diagnostic_msgs/DiagnosticStatus, std_msgs/Header}; DiagnosticStatus brings KeyValue.
    text = recording.message_definition('diagnostic_msgs/msg/DiagnosticArray')
    assert [line for line in text.splitlines() if line.startswith('MSG: ')] == [
        'MSG: diagnostic_msgs/DiagnosticStatus', 'MSG: diagnostic_msgs/KeyValue',
        'MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time']


def test_channels_carry_the_rosbag2_metadata(raw):
    _, summary, _, _ = raw
    channels = {channel.topic: channel for channel in summary.channels.values()}
    assert set(channels) == set(TYPES)
    for topic, channel in channels.items():
        assert topic.startswith('/')
        assert channel.message_encoding == 'cdr'
        assert summary.schemas[channel.schema_id].name == TYPES[topic]
        assert set(channel.metadata) == {'offered_qos_profiles', 'topic_type_hash'}
        assert channel.metadata['topic_type_hash'] == installed_hash(TYPES[topic])
        assert channel.metadata['topic_type_hash'].startswith('RIHS01_')
        text = channel.metadata['offered_qos_profiles']
        assert not text.endswith('\n')  # YAML::Dump ends without one
        profiles = yaml.safe_load(text)
        assert [list(profile) for profile in profiles] == [QOS_KEYS]
        assert profiles == [SETPOINT_QOS if topic == '/setpoint' else STREAM_QOS]


def test_log_time_is_the_receive_time_and_publish_time_the_stamp(trial_file, raw):
    _, written = trial_file
    _, _, _, messages_read = raw
    for topic in TYPES:
        got = [(m.log_time, m.publish_time) for t, m in messages_read if t == topic]
        assert got == written[topic]
        assert {m.sequence for t, m in messages_read if t == topic} == {0}  # as rosbag2 Jazzy


def test_the_rosbag2_record_is_the_bag_metadata_jazzy_writes(trial_file, raw):
    path, written = trial_file
    _, summary, metadata, _ = raw
    assert set(metadata) == {'trial', 'rosbag2'}
    assert list(metadata['rosbag2']) == ['serialized_metadata']
    bag = yaml.safe_load(metadata['rosbag2']['serialized_metadata'])
    assert 'rosbag2_bagfile_information' not in bag  # that wrapper is metadata.yaml's only
    assert list(bag) == BAG_KEYS
    receive_times = [log for pairs in written.values() for log, _ in pairs]
    total = len(receive_times)
    assert bag['version'] == 9 and bag['storage_identifier'] == 'mcap'
    assert bag['ros_distro'] == 'jazzy'
    assert bag['message_count'] == total == summary.statistics.message_count
    assert bag['starting_time'] == {'nanoseconds_since_epoch': min(receive_times)}
    assert bag['duration'] == {'nanoseconds': max(receive_times) - min(receive_times)}
    assert bag['compression_format'] == '' and bag['compression_mode'] == ''
    assert bag['relative_file_paths'] == [path.name]
    assert bag['files'] == [{'path': path.name, 'starting_time': bag['starting_time'],
                             'duration': bag['duration'], 'message_count': total}]
    assert bag['custom_data'] is None
    topics = {entry['topic_metadata']['name']: entry for entry in bag['topics_with_message_count']}
    assert set(topics) == set(TYPES)
    channels = {channel.topic: channel for channel in summary.channels.values()}
    for topic, entry in topics.items():
        assert list(entry) == ['topic_metadata', 'message_count']
        assert entry['message_count'] == len(written[topic])
        topic_metadata = entry['topic_metadata']
        assert list(topic_metadata) == TOPIC_KEYS
        assert topic_metadata['type'] == TYPES[topic]
        assert topic_metadata['serialization_format'] == 'cdr'
        assert topic_metadata['type_description_hash'] == installed_hash(TYPES[topic])
        # version 9: the profiles themselves (a YAML sequence), not a string of YAML
        assert topic_metadata['offered_qos_profiles'] == yaml.safe_load(
            channels[topic].metadata['offered_qos_profiles'])


def test_mcap_ros2_decodes_every_message(trial_file):
    path, written = trial_file
    with path.open('rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        decoded = [(channel.topic, message) for _, channel, _, message
                   in reader.iter_decoded_messages(log_time_order=False)]
    assert len(decoded) == sum(len(pairs) for pairs in written.values())
    for topic, message in decoded:
        if topic == '/setpoint':
            assert message.data == 0.1
        else:
            stamp = message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec
            assert START_NS <= stamp < START_NS + TICKS * TICK_NS
            assert message.header.frame_id == messages.FRAME_ID
