"""The reader: a trial file replayed as arrays, and the checks that a trial is whole.

``read_trial`` replays both the files ``McapRecorder`` writes and the ones written before the
rosbag2 layout (relative topic names, integer QoS, no ``rosbag2`` record).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from pneu_contract.contract import (
    COMMAND_TOPIC,
    JOINT_NAME,
    NOMINAL_PERIOD_NS,
    PRESSURE_TOPICS,
    STATE_TOPIC,
    VALVE_NAME,
)
from pneu_recording.writer import PARTIAL_SUFFIX

MCAP_MAGIC = b'\x89MCAP0\r\n'
_FALSE = frozenset({'false', '0', 'no'})


class RecordingError(ValueError):
    """A recording that cannot be replayed; ``path`` names the file, ``reason`` says why."""

    def __init__(self, path, reason: str):
        self.path = Path(path)
        self.reason = reason
        super().__init__(f'{self.path}: {reason}')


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


def _take(path: Path, samples: dict, topic: str, message) -> None:
    """File one decoded message under its stamp in ``samples`` (``joints``: (x, v, force),
    ``P1``, ``P2``: pressure, ``u``: command); messages without a header are not samples."""
    header = getattr(message, 'header', None)
    if header is None:
        return
    stamp_ns = header.stamp.sec * 1_000_000_000 + header.stamp.nanosec
    if _is_topic(topic, STATE_TOPIC) and JOINT_NAME in message.name:
        i = list(message.name).index(JOINT_NAME)
        if len(message.position) <= i:
            raise RecordingError(path, f'{topic}: the piston state stamped {stamp_ns} ns '
                                       'carries no position')
        samples['joints'][stamp_ns] = (float(message.position[i]), _value(message.velocity, i),
                                       _value(message.effort, i))
    elif _is_topic(topic, PRESSURE_TOPICS[0]):
        samples['P1'][stamp_ns] = message.fluid_pressure
    elif _is_topic(topic, PRESSURE_TOPICS[1]):
        samples['P2'][stamp_ns] = message.fluid_pressure
    elif _is_topic(topic, COMMAND_TOPIC) and VALVE_NAME in message.name:
        samples['u'][stamp_ns] = _value(message.effort, list(message.name).index(VALVE_NAME))


def _samples(path: Path) -> tuple[dict, dict]:
    """The ``trial`` metadata record ({} without one) and the samples of ``_take``."""
    metadata: dict = {}
    samples = {'joints': {}, 'P1': {}, 'P2': {}, 'u': {}}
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
                _take(path, samples, topic, message)
    except RecordingError:
        raise
    except Exception as error:  # whatever the libraries make of a damaged file: name it
        where = f' (reading {topic})' if topic else ''
        raise RecordingError(path, f'is damaged{where}: {type(error).__name__}: '
                                   f'{error}') from error
    return metadata, samples


def _trial_stamps(path: Path, metadata: dict, joints: dict) -> tuple[int, np.ndarray]:
    """The trial's start [ns] and its piston-state stamps [ns], sorted and cropped to
    [start, start + duration) when the trial record gives a duration."""
    stamps = np.array(sorted(joints), dtype=np.int64)
    start = _number(path, metadata, 'start_stamp_ns', int) if 'start_stamp_ns' in metadata \
        else int(stamps[0])
    if 'duration' in metadata:  # the trial is [start, start + duration) of plant time
        end = start + int(round(_number(path, metadata, 'duration', float) * 1e9))
        stamps = stamps[(stamps >= start) & (stamps < end)]
        if not len(stamps):
            raise RecordingError(path, f'has no piston states inside the trial [{start}, {end}) '
                                       'ns of its trial record')
    return start, stamps


def read_trial(path) -> tuple[dict, dict]:
    """Replay one trial file.

    Parameters
    ----------
    path : path-like
        A ``.mcap`` trial file.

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
    metadata, samples = _samples(path)
    joints = samples['joints']
    if not joints:
        raise RecordingError(path, f'has no piston states (no {JOINT_NAME!r} joint on a '
                                   f'{STATE_TOPIC} topic)')
    start, stamps = _trial_stamps(path, metadata, joints)
    values = np.array([joints[s] for s in stamps])
    arrays = {
        't': (stamps - start) * 1e-9,
        'x': values[:, 0], 'v': values[:, 1], 'force': values[:, 2],
        **{key: np.array([samples[key].get(s, np.nan) for s in stamps])
           for key in ('P1', 'P2', 'u')},
    }
    return metadata, arrays


def check_complete(metadata: Mapping, arrays: Mapping,
                   period_ns: int = NOMINAL_PERIOD_NS) -> str | None:
    """Why a replayed trial is partial, or None if it is complete.

    Partial: its trial record says so (``complete`` false, ``incomplete_reason`` why), or its
    piston states do not cover the trial's ``duration`` from ``start_stamp_ns``: the first later
    than one nominal period after the start, or the last earlier than one period before the
    last nominal sample (end - period). Only the ends are judged, so a physical rig's record
    without a 1 ms grid is judged by its last stamp too.

    Parameters
    ----------
    metadata : mapping
        The trial record (``read_trial``'s first value).
    arrays : mapping
        ``read_trial``'s arrays; only ``t`` [s] is used.
    period_ns : int, optional
        The nominal sample period [ns].

    Returns
    -------
    str or None
        The reason, or None for a complete trial (also when the record gives no duration to
        judge by).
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

    Parameters
    ----------
    specs : iterable of path-like
        Folders and files.
    partial : bool, optional
        List a folder's interrupted ``.mcap.partial`` files too (the analysis names them as left
        out; a fit has no use for them).

    Returns
    -------
    list of Path
        In the order of ``specs``, each folder's files sorted.

    Raises
    ------
    RecordingError
        Naming a folder without trial files, or a name that is neither file nor folder.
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

    Parameters
    ----------
    paths : iterable of path-like
        Trial files (e.g. ``trial_files``'s).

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
