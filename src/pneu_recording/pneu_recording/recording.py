"""MCAP recording and replay of the rig's topics, ROS-free (serialized CDR in, arrays out).

A trial file is what ``ros2 bag record -s mcap`` of ROS 2 Jazzy writes (rosbag2 0.26, storage
plugin ``rosbag2_storage_mcap``), so ``ros2 bag info``/``play``, Foxglove and rosbags open it.
Checked against the rosbag2 sources (paths in github.com/ros2/rosbag2):

* ``rosbag2_storage_mcap/src/mcap_storage.cpp``: profile ``ros2``; chunked, uncompressed
  (``open_impl`` sets ``compression = None`` over the library's zstd default; the chunk size
  stays the libmcap default, ``DefaultChunkSize = 1024 * 768`` in mcap ``types.hpp``); one
  ``ros2msg`` schema per type, one ``cdr`` channel per fully qualified topic with the metadata
  ``offered_qos_profiles`` and ``topic_type_hash`` (``create_topic``); ``log_time`` = receive
  time, ``publish_time`` = send time, ``sequence`` 0 (``write_lock_free``); a metadata record
  ``rosbag2`` whose single key ``serialized_metadata`` is the YAML of the BagMetadata itself
  (``update_metadata``; ``read_metadata`` decodes it as such, without the
  ``rosbag2_bagfile_information`` wrapper of ``metadata.yaml``).
* ``rosbag2_storage/src/rosbag2_storage/qos.cpp``: ``offered_qos_profiles`` is the YAML of the
  list of offered profiles (``serialize_rclcpp_qos_vector``), keys in the order of
  ``convert<Rosbag2QoS>::encode``, policies as the rmw strings (bag metadata version 9,
  ros2/rosbag2#1476), durations as ``sec``/``nsec`` (infinite: 9223372036 s 854775807 ns).
* ``rosbag2_storage/include/rosbag2_storage/yaml.hpp`` and ``bag_metadata.hpp``: the BagMetadata
  keys and their order (``convert<BagMetadata>::encode``), version 9; ``rosbag2_cpp/src/
  rosbag2_cpp/writers/sequential_writer.cpp``: what fills them (starting time and duration from
  the receive times, one file entry, ``ros_distro``).
* ``rosbag2_cpp/src/rosbag2_cpp/message_definitions/local_message_definition_source.cpp``: the
  schema text (``get_full_text``).

Where this writer differs, on purpose: it writes the ``rosbag2`` record once, when the file is
finished (rosbag2 also writes a provisional one when it opens the file; readers take the last);
chunk CRCs are on (rosbag2 turns them off for speed; the Python writer cannot keep the summary
CRC without them, and they let a reader detect a damaged chunk); ``publish_time`` is what the
caller passes (the rig passes the header stamp, the driver's sample time; rosbag2 passes the
middleware's source timestamp).

One file per trial, written to ``<name>.partial`` and renamed when finished, so a ``.mcap`` file
is always complete. Each file carries a ``trial`` metadata record (trial number, factors,
setpoint, ``start_stamp_ns``, ``duration`` and optionally ``complete``/``incomplete_reason``).
``read_trial`` replays both these files and the ones written before (relative topic names,
integer QoS, no ``rosbag2`` record).
"""

from __future__ import annotations

import json
import math
import os
import re
import struct
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import NamedTuple

import numpy as np
import yaml
from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from mcap_ros2.decoder import DecoderFactory

from pneu_contract.contract import (
    COMMAND_TOPIC,
    JOINT_NAME,
    NOMINAL_PERIOD_NS,
    PRESSURE_TOPICS,
    STATE_TOPIC,
    VALVE_NAME,
)

MCAP_MAGIC = b'\x89MCAP0\r\n'
PARTIAL_SUFFIX = '.partial'
ROS_DISTRO = 'jazzy'  # the format written is Jazzy's, whatever the host runs
BAG_METADATA_VERSION = 9
CHUNK_SIZE = 1024 * 768  # [bytes] libmcap's DefaultChunkSize, which rosbag2 keeps
LIBRARY = 'pneu-rig recording (mcap-python)'
INFINITE_NS = 2**63 - 1  # RMW_DURATION_INFINITE: {9223372036 s, 854775807 ns}
SEPARATOR = '=' * 80

# rmw's names of the policies (rmw/qos_string_conversions.c), 'unknown' as rosbag2 writes it.
QOS_POLICIES = MappingProxyType({
    'history': ('system_default', 'keep_last', 'keep_all', 'unknown'),
    'reliability': ('system_default', 'reliable', 'best_effort', 'unknown', 'best_available'),
    'durability': ('system_default', 'transient_local', 'volatile', 'unknown', 'best_available'),
    'liveliness': ('system_default', 'automatic', 'manual_by_topic', 'unknown', 'best_available'),
})
QOS_DURATIONS = ('deadline_ns', 'lifespan_ns', 'liveliness_lease_duration_ns')
QOS_KEYS = ('history', 'depth', 'reliability', 'durability', 'deadline_ns', 'lifespan_ns',
            'liveliness', 'liveliness_lease_duration_ns', 'avoid_ros_namespace_conventions')

# What the rig's own publishers offer (pneu_contract.messages.STREAM_QOS and SETPOINT_QOS), as
# the middleware reports an offer: unset durations infinite, unset liveliness automatic.
STREAM_OFFERED_QOS = MappingProxyType({
    'history': 'keep_last', 'depth': 1000, 'reliability': 'reliable', 'durability': 'volatile',
    'deadline_ns': INFINITE_NS, 'lifespan_ns': INFINITE_NS, 'liveliness': 'automatic',
    'liveliness_lease_duration_ns': INFINITE_NS, 'avoid_ros_namespace_conventions': False})
SETPOINT_OFFERED_QOS = MappingProxyType({
    **STREAM_OFFERED_QOS, 'depth': 1, 'durability': 'transient_local'})

_TOPIC_NAME = re.compile(r'(/[A-Za-z_][A-Za-z0-9_]*)+')
_TYPE_NAME = re.compile(r'([A-Za-z][A-Za-z0-9_]*)/msg/([A-Za-z][A-Za-z0-9_]*)')
# local_message_definition_source.cpp: MSG_FIELD_TYPE_REGEX and PRIMITIVE_TYPES
_MSG_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PRIMITIVES = frozenset({'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16',
                         'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string'})
_FALSE = frozenset({'false', '0', 'no'})


class RecordingError(ValueError):
    """A recording that cannot be replayed; ``path`` names the file, ``reason`` says why."""

    def __init__(self, path, reason: str):
        self.path = Path(path)
        self.reason = reason
        super().__init__(f'{self.path}: {reason}')


@dataclass(frozen=True)
class Channel:
    """One recorded topic.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type``, e.g. ``sensor_msgs/msg/JointState``.
    offered_qos : sequence of mapping
        The profile each publisher of the topic offers (keys ``QOS_KEYS``; see ``qos_mapping``).
    """

    type_name: str
    offered_qos: Sequence[Mapping]


class TopicSpan(NamedTuple):
    """The stamps [ns] one topic covers in a trial: first and last (None without any), messages
    and distinct stamps (a state re-published while the plant waited counts once)."""

    first_ns: int | None
    last_ns: int | None
    count: int
    distinct: int


# -- QoS ---------------------------------------------------------------------------------------
def qos_mapping(profile) -> dict:
    """The QoS mapping ``Channel`` takes, from an rclpy ``QoSProfile`` (or any object with its
    attributes: policies as enums named like rclpy's, durations with ``nanoseconds``).

    An unset duration (0, "use the middleware default") becomes infinite and an unset liveliness
    becomes automatic: what the middleware (and so rosbag2) reports for such a publisher's offer.
    """
    mapping = {}
    for key in QOS_POLICIES:
        value = getattr(profile, key)
        name = getattr(value, 'name', value)
        mapping[key] = str(name).lower()
    if mapping['liveliness'] == 'system_default':
        mapping['liveliness'] = 'automatic'
    mapping['depth'] = int(profile.depth)
    for key in QOS_DURATIONS:
        value = getattr(profile, key[:-3])
        nanoseconds = int(getattr(value, 'nanoseconds', value))
        mapping[key] = INFINITE_NS if nanoseconds == 0 else nanoseconds
    mapping['avoid_ros_namespace_conventions'] = bool(profile.avoid_ros_namespace_conventions)
    return {key: mapping[key] for key in QOS_KEYS}


def _checked_qos(topic: str, profile: Mapping) -> dict:
    if not isinstance(profile, Mapping) or set(profile) != set(QOS_KEYS):
        keys = sorted(profile) if isinstance(profile, Mapping) else type(profile).__name__
        raise ValueError(f'{topic}: an offered QoS profile is a mapping with the keys '
                         f'{list(QOS_KEYS)}, got {keys}')
    for key, allowed in QOS_POLICIES.items():
        if profile[key] not in allowed:
            raise ValueError(f'{topic}: QoS {key} = {profile[key]!r} is not one of '
                             f'{list(allowed)}')
    for key in ('depth', *QOS_DURATIONS):
        value = profile[key]
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= INFINITE_NS:
            raise ValueError(f'{topic}: QoS {key} = {value!r} must be an integer in '
                             f'[0, {INFINITE_NS}]')
    if not isinstance(profile['avoid_ros_namespace_conventions'], bool):
        raise ValueError(f'{topic}: QoS avoid_ros_namespace_conventions = '
                         f'{profile["avoid_ros_namespace_conventions"]!r} must be a bool')
    return dict(profile)


def _rosbag2_qos(profile: Mapping) -> dict:
    """One profile as ``convert<Rosbag2QoS>::encode`` (qos.cpp) lays it out."""

    def duration(nanoseconds: int) -> dict:
        seconds, rest = divmod(nanoseconds, 1_000_000_000)
        return {'sec': seconds, 'nsec': rest}

    return {'history': profile['history'], 'depth': profile['depth'],
            'reliability': profile['reliability'], 'durability': profile['durability'],
            'deadline': duration(profile['deadline_ns']),
            'lifespan': duration(profile['lifespan_ns']),
            'liveliness': profile['liveliness'],
            'liveliness_lease_duration': duration(profile['liveliness_lease_duration_ns']),
            'avoid_ros_namespace_conventions': profile['avoid_ros_namespace_conventions']}


class _YamlCppDumper(yaml.SafeDumper):
    """YAML laid out as yaml-cpp's ``YAML::Dump`` (rosbag2) does: sequences indented under their
    key, no anchors, ``~`` for null, ``""`` for the empty string."""

    def ignore_aliases(self, data):
        return True

    def increase_indent(self, flow=False, indentless=False):
        return super().increase_indent(flow, False)


_YamlCppDumper.add_representer(
    type(None), lambda dumper, _: dumper.represent_scalar('tag:yaml.org,2002:null', '~'))
_YamlCppDumper.add_representer(
    str, lambda dumper, text: dumper.represent_scalar('tag:yaml.org,2002:str', text,
                                                      style='"' if not text else None))


def _yaml(document) -> str:
    return yaml.dump(document, Dumper=_YamlCppDumper, sort_keys=False,
                     default_flow_style=False).rstrip('\n')


# -- types: definition and hash ----------------------------------------------------------------
def _share(package: str) -> Path:
    try:
        return Path(get_package_share_directory(package))
    except PackageNotFoundError:
        raise ValueError(f'message package {package!r} is not installed (not in the ament '
                         'index: is AMENT_PREFIX_PATH set?)') from None


def _checked_type(type_name: str) -> tuple[str, str]:
    match = _TYPE_NAME.fullmatch(type_name)
    if match is None:
        raise ValueError(f'message type {type_name!r} is not of the form pkg/msg/Type')
    return match.group(1), match.group(2)


def message_definition(type_name: str) -> str:
    """The full ``ros2msg`` schema text of ``pkg/msg/Type``, as rosbag2's
    ``LocalMessageDefinitionSource::get_full_text`` builds it: the type's ``.msg`` file, then
    each dependency not seen yet, depth first in sorted order, after a line of 80 '=' and
    ``MSG: pkg/Type``."""
    package, name = _checked_type(type_name)
    seen = set()

    def text_of(package: str, name: str) -> str:
        path = _share(package) / 'msg' / f'{name}.msg'
        try:
            return path.read_text()
        except OSError as error:
            raise ValueError(f'no definition of {package}/msg/{name}: {error}') from None

    def full_text(package: str, name: str) -> str:
        text = result = text_of(package, name)
        dependencies = set()
        for match in _MSG_FIELD_TYPE.finditer(text):
            field_type = match.group(1)
            if field_type not in _PRIMITIVES:
                dependencies.add(field_type if '/' in field_type else f'{package}/{field_type}')
        for dependency in sorted(dependencies):
            if dependency not in seen:
                seen.add(dependency)
                # pkg/Type, or pkg/msg/Type (load_message_spec takes both)
                dependency_package, _, dependency_name = dependency.rpartition('/')
                result += (f'\n{SEPARATOR}\nMSG: {dependency}\n'
                           + full_text(dependency_package.split('/')[0], dependency_name))
        return result

    return full_text(package, name)


def type_hash(type_name: str) -> str:
    """The ``RIHS01_...`` type description hash of ``pkg/msg/Type``, from the ``Type.json`` the
    message package installs beside its ``.msg`` (what rosbag2 stores as ``topic_type_hash``)."""
    package, name = _checked_type(type_name)
    path = _share(package) / 'msg' / f'{name}.json'
    try:
        hashes = json.loads(path.read_text())['type_hashes']
        return next(entry['hash_string'] for entry in hashes if entry['type_name'] == type_name)
    except (OSError, ValueError, KeyError, TypeError, StopIteration) as error:
        raise ValueError(f'{path}: no type hash of {type_name} ({type(error).__name__}: '
                         f'{error})') from None


# -- recording ---------------------------------------------------------------------------------
def cdr_header_stamp(data: bytes) -> int:
    """Header stamp [ns] of a serialized message whose first field is a std_msgs/Header.

    CDR: a 4-byte encapsulation header (byte 1 is 1 for little endian), then the stamp's int32
    sec and uint32 nanosec; reading them avoids deserializing every recorded message.
    """
    if len(data) < 12:
        raise ValueError(f'a serialized message of {len(data)} bytes is too short to start with '
                         'a std_msgs/Header (at least 12 bytes)')
    endian = '<' if data[1] == 1 else '>'
    sec, nanosec = struct.unpack_from(f'{endian}iI', data, 4)
    return sec * 1_000_000_000 + nanosec


def trial_messages(received: Iterable[tuple[str, int, bytes]], start_ns: int, end_ns: int,
                   stamped: Iterable[str]) -> tuple[list, dict[str, TopicSpan]]:
    """The messages of a trial [start_ns, end_ns), ready for ``McapRecorder.write``.

    Parameters
    ----------
    received : iterable of (topic, receive time [ns], serialized message)
        Everything the recorder received, in the order received.
    start_ns, end_ns : int
        The trial's first stamp and the stamp after its last [ns].
    stamped : iterable of str
        The topics whose messages start with a std_msgs/Header. Of these only the messages
        stamped in [start_ns, end_ns) are kept (a command is stamped with the state it answers),
        so every stream covers the same ticks; the others are kept whole.

    Returns
    -------
    messages : list of (topic, receive time [ns], serialized message, publish time [ns])
        In the order received; the publish time is the header stamp (the receive time for an
        unstamped topic, as rosbag2 does when it has no send time).
    spans : dict
        topic -> ``TopicSpan`` of the kept stamps, for every stamped topic and every topic seen.
    """
    stamped = set(stamped)
    kept = []
    stamps = {topic: [] for topic in stamped}
    counts = dict.fromkeys(stamped, 0)
    for topic, receive_ns, data in received:
        if topic in stamped:
            stamp_ns = cdr_header_stamp(data)
            if not start_ns <= stamp_ns < end_ns:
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


class McapRecorder:
    """Writes serialized ROS 2 messages to one MCAP file as rosbag2 (Jazzy) does.

    Parameters
    ----------
    path : path-like
        The finished file (``trial_07.mcap``); until ``close`` the data goes to
        ``<path>.partial``, so a crash never leaves a ``.mcap`` file that looks finished.
    channels : mapping
        Fully qualified topic (``/piston/joint_states``) -> ``Channel``. ValueError names the
        topic for a relative name, an unknown type or an invalid QoS profile, before any file is
        created.

    Notes
    -----
    Usable as a context manager: the file is finished on a normal exit and left as
    ``.partial`` when the block raises.
    """

    def __init__(self, path, channels: Mapping[str, Channel]):
        if not channels:
            raise ValueError('a recording needs at least one channel')
        prepared = {}
        for topic, channel in channels.items():
            if not isinstance(topic, str) or not _TOPIC_NAME.fullmatch(topic):
                raise ValueError(
                    f'topic {topic!r}: a recording needs fully qualified topic names, as rosbag2 '
                    "records them ('/' then tokens of letters, digits and '_', e.g. "
                    "'/piston/joint_states'); resolve it first (Node.resolve_topic_name)")
            profiles = [_checked_qos(topic, p) for p in channel.offered_qos]
            prepared[topic] = (channel.type_name, message_definition(channel.type_name),
                               type_hash(channel.type_name), profiles)
        self.path = Path(path)
        self.partial_path = self.path.with_name(self.path.name + PARTIAL_SUFFIX)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._stream = self.partial_path.open('wb')
        self._writer = Writer(self._stream, chunk_size=CHUNK_SIZE,
                              compression=CompressionType.NONE)
        self._writer.start(profile='ros2', library=LIBRARY)
        schemas, self._channels, self._topics = {}, {}, {}
        for topic, (type_name, definition, digest, profiles) in prepared.items():
            if type_name not in schemas:
                schemas[type_name] = self._writer.register_schema(
                    name=type_name, encoding='ros2msg', data=definition.encode())
            offered = [_rosbag2_qos(profile) for profile in profiles]
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding='cdr', schema_id=schemas[type_name],
                metadata={'offered_qos_profiles': _yaml(offered), 'topic_type_hash': digest})
            self._topics[topic] = {'name': topic, 'type': type_name,
                                   'serialization_format': 'cdr', 'offered_qos_profiles': offered,
                                   'type_description_hash': digest}
        self._counts = dict.fromkeys(self._channels, 0)
        self._first_ns = self._last_ns = None
        self._finished = False

    def write(self, topic: str, log_time_ns: int, data: bytes, publish_time_ns: int) -> None:
        """Record one serialized (CDR) message of ``topic``: ``log_time_ns`` is when the recorder
        received it, ``publish_time_ns`` when it was published (the rig: its header stamp)."""
        channel = self._channels.get(topic)
        if channel is None:
            raise ValueError(f'topic {topic!r} is not a channel of {self.partial_path} '
                             f'(channels: {list(self._channels)})')
        if self._finished:
            raise ValueError(f'{self.path} is finished: no more messages')
        log_time_ns, publish_time_ns = int(log_time_ns), int(publish_time_ns)
        if not (0 <= log_time_ns <= INFINITE_NS and 0 <= publish_time_ns <= INFINITE_NS):
            raise ValueError(f'{topic}: times must be in [0, 2^63) ns, got log time '
                             f'{log_time_ns}, publish time {publish_time_ns}')
        self._writer.add_message(channel, log_time=log_time_ns, data=data,
                                 publish_time=publish_time_ns, sequence=0)
        self._counts[topic] += 1
        if self._first_ns is None:
            self._first_ns = self._last_ns = log_time_ns
        else:
            self._first_ns = min(self._first_ns, log_time_ns)
            self._last_ns = max(self._last_ns, log_time_ns)

    def add_metadata(self, name: str, data: Mapping) -> None:
        """Add a metadata record ``name`` (e.g. ``trial``); values are stored as ``str(value)``."""
        if name == 'rosbag2':
            raise ValueError("the metadata record 'rosbag2' is the bag's own, written by close()")
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    def bag_metadata(self) -> dict:
        """The BagMetadata of what was written so far, keys as rosbag2's yaml.hpp orders them."""
        total = sum(self._counts.values())
        start = INFINITE_NS if self._first_ns is None else self._first_ns  # rosbag2's "none yet"
        duration = 0 if self._first_ns is None else self._last_ns - self._first_ns
        times = {'starting_time': {'nanoseconds_since_epoch': start},
                 'duration': {'nanoseconds': duration}}
        return {
            'version': BAG_METADATA_VERSION, 'storage_identifier': 'mcap',
            'duration': times['duration'], 'starting_time': times['starting_time'],
            'message_count': total,
            'topics_with_message_count': [{'topic_metadata': metadata,
                                           'message_count': self._counts[topic]}
                                          for topic, metadata in self._topics.items()],
            'compression_format': '', 'compression_mode': '',
            'relative_file_paths': [self.path.name],
            'files': [{'path': self.path.name, **times, 'message_count': total}],
            'custom_data': None, 'ros_distro': ROS_DISTRO,
        }

    def close(self) -> None:
        """Finish the file: the ``rosbag2`` record, the summary, fsync; then, and only then,
        give it its final name."""
        if self._finished:
            return
        self._writer.add_metadata('rosbag2', {'serialized_metadata': _yaml(self.bag_metadata())})
        self._writer.finish()
        self._stream.flush()
        os.fsync(self._stream.fileno())
        self._stream.close()
        os.replace(self.partial_path, self.path)
        self._finished = True

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, error_type, error, traceback) -> None:
        if error_type is None:
            self.close()
        elif not self._finished:
            self._stream.close()  # an interrupted trial stays a .partial file
            self._finished = True


# -- replay ------------------------------------------------------------------------------------
def _is_topic(topic: str, relative: str) -> bool:
    """``topic`` (fully qualified, or relative in recordings made before rosbag2's layout) is
    ``relative`` in some namespace."""
    return ('/' + topic.lstrip('/')).endswith('/' + relative)


def _value(values, index: int) -> float:
    return float(values[index]) if len(values) > index else math.nan


def _check_file(path: Path) -> None:
    """RecordingError unless ``path`` starts and ends with the MCAP magic."""
    try:
        size = path.stat().st_size
        with path.open('rb') as stream:
            head = stream.read(len(MCAP_MAGIC))
            stream.seek(max(size - len(MCAP_MAGIC), 0))
            tail = stream.read(len(MCAP_MAGIC))
    except OSError as error:
        raise RecordingError(path, f'cannot be read: {error.strerror or error}') from None
    if size == 0:
        raise RecordingError(path, 'is empty')
    if head != MCAP_MAGIC[:len(head)]:
        raise RecordingError(path, f'is not an MCAP file (it starts with {head!r}, not the MCAP '
                                   f'magic {MCAP_MAGIC!r})')
    if size < 2 * len(MCAP_MAGIC) or tail != MCAP_MAGIC:
        raise RecordingError(path, f'is truncated: it ends without the MCAP footer ({size} bytes;'
                                   ' the writer did not finish it)')


def _number(path: Path, metadata: dict, key: str, kind):
    try:
        value = kind(metadata[key])
    except ValueError:
        raise RecordingError(path, f'trial record: {key} = {metadata[key]!r} is not '
                                   f'{"an integer" if kind is int else "a number"}') from None
    if isinstance(value, float) and not (math.isfinite(value) and value > 0.0):
        raise RecordingError(path, f'trial record: {key} = {metadata[key]!r} must be a '
                                   'positive number')
    return value


def read_trial(path) -> tuple[dict, dict]:
    """Replay one trial file: (trial metadata, arrays).

    Returns
    -------
    metadata : dict of str
        The ``trial`` metadata record ({} if the file has none).
    arrays : dict of ndarray
        ``t`` [s from ``start_stamp_ns``], ``x`` [m], ``v`` [m/s], ``force`` [N] from the piston
        JointState (velocity and force NaN where not published); ``P1``, ``P2`` [Pa abs] aligned
        on the same stamps; ``u`` [V] per answered stamp; NaN where nothing was recorded. Cropped
        to the trial [start, start + duration) when the record gives them.

    Raises
    ------
    RecordingError
        Naming the file and what is wrong with it: not an MCAP file, truncated, damaged, no
        piston states (inside the trial), an invalid trial record.
    """
    path = Path(path)
    _check_file(path)
    metadata: dict = {}
    joints, pressures, commands = {}, ({}, {}), {}
    topic = None
    try:
        with path.open('rb') as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            for record in reader.iter_metadata():
                if record.name == 'trial':
                    metadata = dict(record.metadata)
            # File order, not log-time order: every array is keyed by stamp, and the messages of
            # one stamp are copies of each other (a re-published state and its answer), so the
            # sort the reader would do costs a third of the replay for nothing.
            for _, channel, _, message in reader.iter_decoded_messages(log_time_order=False):
                topic = channel.topic
                header = getattr(message, 'header', None)
                if header is None:
                    continue
                stamp_ns = header.stamp.sec * 1_000_000_000 + header.stamp.nanosec
                if _is_topic(topic, STATE_TOPIC) and JOINT_NAME in message.name:
                    i = list(message.name).index(JOINT_NAME)
                    if len(message.position) <= i:
                        raise RecordingError(path, f'{topic}: the piston state stamped '
                                                   f'{stamp_ns} ns carries no position')
                    joints[stamp_ns] = (float(message.position[i]), _value(message.velocity, i),
                                        _value(message.effort, i))
                elif _is_topic(topic, PRESSURE_TOPICS[0]):
                    pressures[0][stamp_ns] = message.fluid_pressure
                elif _is_topic(topic, PRESSURE_TOPICS[1]):
                    pressures[1][stamp_ns] = message.fluid_pressure
                elif _is_topic(topic, COMMAND_TOPIC) and VALVE_NAME in message.name:
                    commands[stamp_ns] = _value(message.effort, list(message.name).index(
                        VALVE_NAME))
    except RecordingError:
        raise
    except Exception as error:  # whatever the libraries make of a damaged file: name it
        where = f' (reading {topic})' if topic else ''
        raise RecordingError(path, f'is damaged{where}: {type(error).__name__}: '
                                   f'{error}') from error
    if not joints:
        raise RecordingError(path, f'has no piston states (no {JOINT_NAME!r} joint on a '
                                   f'{STATE_TOPIC} topic)')
    stamps = np.array(sorted(joints), dtype=np.int64)
    start = _number(path, metadata, 'start_stamp_ns', int) if 'start_stamp_ns' in metadata \
        else int(stamps[0])
    if 'duration' in metadata:  # the trial is [start, start + duration) of plant time
        end = start + int(round(_number(path, metadata, 'duration', float) * 1e9))
        stamps = stamps[(stamps >= start) & (stamps < end)]
        if not len(stamps):
            raise RecordingError(path, f'has no piston states inside the trial [{start}, {end}) '
                                       'ns of its trial record')
    values = np.array([joints[s] for s in stamps])
    arrays = {
        't': (stamps - start) * 1e-9,
        'x': values[:, 0], 'v': values[:, 1], 'force': values[:, 2],
        'P1': np.array([pressures[0].get(s, np.nan) for s in stamps]),
        'P2': np.array([pressures[1].get(s, np.nan) for s in stamps]),
        'u': np.array([commands.get(s, np.nan) for s in stamps]),
    }
    return metadata, arrays


def check_complete(metadata: Mapping, arrays: Mapping,
                   period_ns: int = NOMINAL_PERIOD_NS) -> str | None:
    """Why a replayed trial is partial, or None if it is complete.

    Partial: its trial record says so (``complete`` false, ``incomplete_reason`` why), or its
    piston states do not cover the trial's ``duration`` from ``start_stamp_ns``: the first later
    than one nominal period ``period_ns`` [ns] after the start, or the last earlier than one
    period before the last nominal sample (end - period). Only the ends are judged, so a
    physical rig's record without a 1 ms grid is judged by its last stamp too.
    """
    if str(metadata.get('complete', 'true')).strip().lower() in _FALSE:
        return (metadata.get('incomplete_reason') or 'its trial record marks it incomplete')
    if 'duration' not in metadata:
        return None  # nothing to judge the coverage by
    duration_ns = int(round(float(metadata['duration']) * 1e9))
    offsets = np.round(np.asarray(arrays['t'], dtype=float) * 1e9).astype(np.int64)
    if not len(offsets):
        return 'no piston states inside the trial'
    if offsets[0] > period_ns:
        return (f'the piston states start {offsets[0] * 1e-9:.6g} s after the trial start '
                f'(at most {period_ns * 1e-9:g} s)')
    if offsets[-1] < duration_ns - 2 * period_ns:
        return (f'the piston states end at {offsets[-1] * 1e-9:.6g} s of the '
                f'{duration_ns * 1e-9:g} s trial')
    return None


def trial_files(specs, partial: bool = False) -> list[Path]:
    """The trial files of folders (sorted) and the single files named.

    With ``partial``, a folder's interrupted ``.mcap.partial`` files are listed too (the
    analysis names them as left out; a fit has no use for them). RecordingError names a folder
    without trial files, or a name that is neither file nor folder.
    """
    files = []
    for spec in specs:
        path = Path(spec)
        if path.is_dir():
            patterns = ['*.mcap'] + ([f'*.mcap{PARTIAL_SUFFIX}'] if partial else [])
            found = sorted(f for pattern in patterns for f in path.glob(pattern))
            if not found:
                raise RecordingError(path, 'no .mcap files in this folder')
            files += found
        elif path.is_file():
            files.append(path)
        else:
            raise RecordingError(path, 'no such file or folder')
    return files


def read_trials(paths) -> tuple[list, list]:
    """Replay many trial files; one bad file does not fail the others.

    Returns
    -------
    readable : list of (path, metadata, arrays)
        The complete trials (``read_trial``'s values).
    problems : list of (path, reason)
        The files left out and why: a ``.partial`` file (interrupted while it was written), a
        file ``read_trial`` rejects, a trial ``check_complete`` finds partial.
    """
    readable, problems = [], []
    for path in map(Path, paths):
        if path.name.endswith(PARTIAL_SUFFIX):
            problems.append((path, 'is a .partial file: the trial was interrupted while its file '
                                   'was written'))
            continue
        try:
            metadata, arrays = read_trial(path)
        except RecordingError as error:
            problems.append((path, error.reason))
            continue
        reason = check_complete(metadata, arrays)
        if reason is None:
            readable.append((path, metadata, arrays))
        else:
            problems.append((path, f'partial: {reason}'))
    return readable, problems
