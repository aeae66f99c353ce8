"""MCAP recording and replay of the rig's topics, ROS-free (serialized CDR in, arrays out).

Files are written as rosbag2 writes them (profile ``ros2``, ``ros2msg`` schemas with the full
message definition, ``cdr`` channels with ``offered_qos_profiles`` metadata, which the
``mcap-ros2-support`` writer leaves out), so ``ros2 bag info``/Foxglove open them. One file per
trial, closed when the trial ends: a crash loses at most the trial in progress. Each file carries
a ``trial`` metadata record (trial number, factors, setpoint, start stamp).
"""

from __future__ import annotations

import re
import struct
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from mcap_ros2.decoder import DecoderFactory

SEPARATOR = '=' * 80
PRIMITIVES = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
              'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'}

# QoS as rosbag2 stores it (YAML list of offered profiles), for the rig's two QoS kinds.
_QOS_TEMPLATE = ('- history: 1\n  depth: {depth}\n  reliability: 1\n  durability: {durability}\n'
                 '  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n'
                 '    sec: 9223372036\n    nsec: 854775807\n  liveliness: 1\n'
                 '  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n'
                 '  avoid_ros_namespace_conventions: false\n')
STREAM_QOS_YAML = _QOS_TEMPLATE.format(depth=1000, durability=2)  # reliable, volatile
LATCHED_QOS_YAML = _QOS_TEMPLATE.format(depth=1, durability=1)  # reliable, transient local


def _msg_file(type_name: str) -> Path:
    package, _, name = type_name.partition('/msg/')
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory(package)) / 'msg' / f'{name}.msg'


def _dependencies(text: str, package: str) -> list[str]:
    found = []
    for raw in text.splitlines():
        line = raw.split('#', 1)[0].strip()
        if not line:
            continue
        tokens = line.split()
        if len(tokens) < 2 or '=' in line:  # a constant, not a field
            continue
        base = re.sub(r'\[.*\]$', '', tokens[0])
        base = re.sub(r'<=\d+', '', base)
        if base in PRIMITIVES:
            continue
        if base == 'Header':
            base = 'std_msgs/Header'
        elif '/' not in base:
            base = f'{package}/{base}'
        found.append(base if '/msg/' in base else base.replace('/', '/msg/'))
    return found


def message_definition(type_name: str) -> str:
    """The full ``ros2msg`` definition of ``pkg/msg/Type``, dependencies appended as rosbag2
    does (each after a line of 80 '=' and ``MSG: pkg/Type``)."""
    root = _msg_file(type_name).read_text()
    parts, seen = [root], {type_name}
    queue = _dependencies(root, type_name.split('/')[0])
    while queue:
        dependency = queue.pop(0)
        if dependency in seen:
            continue
        seen.add(dependency)
        text = _msg_file(dependency).read_text()
        parts.append(f'{SEPARATOR}\nMSG: {dependency.replace("/msg/", "/")}\n{text}')
        queue += _dependencies(text, dependency.split('/')[0])
    return '\n'.join(parts)


def cdr_header_stamp(data: bytes) -> int:
    """Header stamp [ns] of a serialized message whose first field is a std_msgs/Header.

    CDR: a 4-byte encapsulation header (byte 1 is 1 for little endian), then the stamp's int32
    sec and uint32 nanosec; reading them avoids deserializing every recorded message.
    """
    endian = '<' if data[1] == 1 else '>'
    sec, nanosec = struct.unpack_from(f'{endian}iI', data, 4)
    return sec * 1_000_000_000 + nanosec


def missing_ticks(stamps_by_topic: dict, start_ns: int, end_ns: int, tick_ns: int) -> dict:
    """Ticks of the trial [start_ns, end_ns) each topic has no message for.

    ``stamps_by_topic``: topic -> the stamps seen (for a command, the stamp it answers). Returns
    topic -> number of missing ticks, for the topics that miss any.
    """
    expected = set(range(int(start_ns), int(end_ns), int(tick_ns)))
    missing = {topic: len(expected - set(stamps)) for topic, stamps in stamps_by_topic.items()}
    return {topic: count for topic, count in missing.items() if count}


class McapRecorder:
    """Writes serialized ROS 2 messages to one MCAP file."""

    def __init__(self, path, channels: dict[str, tuple[str, str]]):
        """``channels``: topic -> (type name ``pkg/msg/Type``, offered QoS YAML)."""
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._partial = self.path.with_suffix('.mcap.partial')
        self._stream = self._partial.open('wb')
        self._writer = Writer(self._stream, compression=CompressionType.ZSTD)
        self._writer.start(profile='ros2', library='pneu-rig')
        self._channels = {}
        schemas = {}
        for topic, (type_name, qos) in channels.items():
            if type_name not in schemas:
                schemas[type_name] = self._writer.register_schema(
                    name=type_name, encoding='ros2msg',
                    data=message_definition(type_name).encode())
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding='cdr', schema_id=schemas[type_name],
                metadata={'offered_qos_profiles': qos})
        self._sequence = 0

    def write(self, topic: str, log_time_ns: int, data: bytes, publish_time_ns: int) -> None:
        self._sequence += 1
        self._writer.add_message(self._channels[topic], log_time=int(log_time_ns), data=data,
                                 publish_time=int(publish_time_ns), sequence=self._sequence)

    def add_metadata(self, name: str, data: dict) -> None:
        self._writer.add_metadata(name, {k: str(v) for k, v in data.items()})

    def close(self) -> None:
        """Finish the file; only a finished file gets its final name."""
        self._writer.finish()
        self._stream.close()
        self._partial.replace(self.path)


def read_trial(path) -> tuple[dict, dict]:
    """Replay one trial file: (trial metadata, arrays).

    Arrays: ``t`` [s from the trial start], ``x`` [m], ``v`` [m/s], ``force`` [N] from the
    piston JointState; ``P1``, ``P2`` [Pa abs] (aligned on the same stamps); ``u`` [V] per
    answered stamp (NaN where none was recorded).
    """
    path = Path(path)
    metadata: dict = {}
    joints, pressures, commands = {}, ({}, {}), {}
    with path.open('rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for record in reader.iter_metadata():
            if record.name == 'trial':
                metadata = dict(record.metadata)
        # File order, not log-time order: every array is keyed by stamp, and the messages of one
        # stamp are copies of each other (a re-published state and its answer), so the sort
        # the reader would do costs a third of the replay for nothing.
        for _, channel, _, message in reader.iter_decoded_messages(log_time_order=False):
            topic = channel.topic.lstrip('/')
            stamp = getattr(getattr(message, 'header', None), 'stamp', None)
            stamp_ns = stamp.sec * 1_000_000_000 + stamp.nanosec if stamp is not None else None
            if topic.endswith('joint_states') and 'piston' in message.name:
                i = list(message.name).index('piston')
                joints[stamp_ns] = (message.position[i], message.velocity[i], message.effort[i])
            elif topic.endswith('chamber1/pressure'):
                pressures[0][stamp_ns] = message.fluid_pressure
            elif topic.endswith('chamber2/pressure'):
                pressures[1][stamp_ns] = message.fluid_pressure
            elif topic.endswith('valve/command') and 'valve' in message.name:
                commands[stamp_ns] = message.effort[list(message.name).index('valve')]
    if not joints:
        raise ValueError(f'{path}: no piston joint states recorded')
    stamps = np.array(sorted(joints), dtype=np.int64)
    start = int(metadata.get('start_stamp_ns', stamps[0]))
    if 'duration' in metadata:  # the trial is [start, start + duration) of plant time
        end = start + int(round(float(metadata['duration']) * 1e9))
        stamps = stamps[(stamps >= start) & (stamps < end)]
    values = np.array([joints[s] for s in stamps])
    arrays = {
        't': (stamps - start) * 1e-9,
        'x': values[:, 0], 'v': values[:, 1], 'force': values[:, 2],
        'P1': np.array([pressures[0].get(s, np.nan) for s in stamps]),
        'P2': np.array([pressures[1].get(s, np.nan) for s in stamps]),
        'u': np.array([commands.get(s, np.nan) for s in stamps]),
    }
    return metadata, arrays
