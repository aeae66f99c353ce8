"""A ROS-free, rosbag2-compatible MCAP writer and reader for the rig's recordings (serialized CDR
in, arrays out).

The package is the API (``import pneu_recording as recording``), defined by ``__all__``. Its
modules: ``writer`` (``McapRecorder``, the rosbag2 metadata), ``reader`` (``read_trial`` and the
completeness checks), ``window`` (``trial_messages``, the trial window filter), ``qos`` and
``schema`` (what a channel stores of its QoS and its type).
"""

from pneu_recording.qos import (
    INFINITE_NS,
    QOS_DURATIONS,
    QOS_KEYS,
    QOS_POLICIES,
    SETPOINT_OFFERED_QOS,
    STREAM_OFFERED_QOS,
    qos_mapping,
)
from pneu_recording.reader import (
    MCAP_MAGIC,
    RecordingError,
    check_complete,
    read_trial,
    read_trials,
    trial_files,
)
from pneu_recording.schema import message_definition, type_hash
from pneu_recording.window import (
    TopicSpan,
    cdr_header_stamp,
    cdr_header_stamps,
    in_trial,
    trial_messages,
)
from pneu_recording.writer import (
    BAG_METADATA_VERSION,
    CHUNK_SIZE,
    LIBRARY,
    PARTIAL_SUFFIX,
    ROS_DISTRO,
    Channel,
    McapRecorder,
)

__all__ = [
    'BAG_METADATA_VERSION', 'CHUNK_SIZE', 'INFINITE_NS', 'LIBRARY', 'MCAP_MAGIC', 'PARTIAL_SUFFIX',
    'QOS_DURATIONS', 'QOS_KEYS', 'QOS_POLICIES', 'ROS_DISTRO', 'SETPOINT_OFFERED_QOS',
    'STREAM_OFFERED_QOS', 'Channel', 'McapRecorder', 'RecordingError', 'TopicSpan',
    'cdr_header_stamp', 'cdr_header_stamps', 'check_complete', 'in_trial', 'message_definition',
    'qos_mapping', 'read_trial', 'read_trials', 'trial_files', 'trial_messages', 'type_hash',
]
