"""The writer: serialized ROS 2 messages to one MCAP file per trial, as ``ros2 bag record -s
mcap`` of ROS 2 Jazzy writes it (rosbag2 0.26, storage plugin ``rosbag2_storage_mcap``), so
``ros2 bag info``/``play``, Foxglove and rosbags open it.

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
* ``rosbag2_storage/include/rosbag2_storage/yaml.hpp`` and ``bag_metadata.hpp``: the BagMetadata
  keys and their order (``convert<BagMetadata>::encode``), version 9; ``rosbag2_cpp/src/
  rosbag2_cpp/writers/sequential_writer.cpp``: what fills them (starting time and duration from
  the receive times, one file entry, ``ros_distro``).
* The QoS layout is in ``qos``, the schema text and type hash in ``schema``.

Where this writer differs, on purpose: it writes the ``rosbag2`` record once, when the file is
finished (rosbag2 also writes a provisional one when it opens the file; readers take the last);
chunk CRCs are on (rosbag2 turns them off for speed; the Python writer cannot keep the summary
CRC without them, and they let a reader detect a damaged chunk); ``publish_time`` is what the
caller passes (the rig passes the header stamp, the driver's sample time; rosbag2 passes the
middleware's source timestamp).

One file per trial, written to ``<name>.partial`` and renamed when finished, so a ``.mcap`` file
is always complete. Each file carries a ``trial`` metadata record (trial number, factors,
setpoint, ``start_stamp_ns``, ``duration`` and optionally ``complete``/``incomplete_reason``).
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import yaml
from mcap.writer import CompressionType, Writer

from pneu_recording.qos import INFINITE_NS, checked_qos, rosbag2_qos
from pneu_recording.schema import message_definition, type_hash

PARTIAL_SUFFIX = '.partial'
ROS_DISTRO = 'jazzy'  # the format written is Jazzy's, whatever the host runs
BAG_METADATA_VERSION = 9
CHUNK_SIZE = 1024 * 768  # [bytes] libmcap's DefaultChunkSize, which rosbag2 keeps
LIBRARY = 'pneu-rig recording (mcap-python)'

_TOPIC_NAME = re.compile(r'(/[A-Za-z_][A-Za-z0-9_]*)+')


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
            profiles = [checked_qos(topic, p) for p in channel.offered_qos]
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
            offered = [rosbag2_qos(profile) for profile in profiles]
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
        """Record one serialized (CDR) message.

        Parameters
        ----------
        topic : str
            One of the recorder's channels (ValueError otherwise, naming them).
        log_time_ns : int
            When the recorder received it [ns], in [0, 2^63).
        data : bytes
            The serialized (CDR) message.
        publish_time_ns : int
            When it was published [ns], in [0, 2^63) (the rig: its header stamp).
        """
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
        """Add a metadata record.

        Parameters
        ----------
        name : str
            The record's name (e.g. ``trial``); not ``rosbag2``, which ``close`` writes.
        data : mapping
            Its keys and values, both stored as ``str``.
        """
        if name == 'rosbag2':
            raise ValueError("the metadata record 'rosbag2' is the bag's own, written by close()")
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    def bag_metadata(self) -> dict:
        """The BagMetadata of what was written so far.

        Returns
        -------
        dict
            Keys in the order of rosbag2's yaml.hpp: ``version`` (9), ``storage_identifier``
            (``mcap``), ``duration`` ({``nanoseconds``}: last minus first receive time),
            ``starting_time`` ({``nanoseconds_since_epoch``}: first receive time, 2^63 - 1
            before any message), ``message_count``, ``topics_with_message_count`` (a list of
            {``topic_metadata``, ``message_count``}), ``compression_format`` and
            ``compression_mode`` (both ``''``), ``relative_file_paths`` (the file's name),
            ``files`` (one {``path``, ``starting_time``, ``duration``, ``message_count``}),
            ``custom_data`` (None) and ``ros_distro`` (``jazzy``).
        """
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

