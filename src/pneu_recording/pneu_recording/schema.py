"""The type of a recorded topic as rosbag2 stores it: the ``ros2msg`` schema text and the type
description hash, both read from the message package's installed files.

``rosbag2_cpp/src/rosbag2_cpp/message_definitions/local_message_definition_source.cpp``: the
schema text (``get_full_text``).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

SEPARATOR = '=' * 80

_TYPE_NAME = re.compile(r'([A-Za-z][A-Za-z0-9_]*)/msg/([A-Za-z][A-Za-z0-9_]*)')
# local_message_definition_source.cpp: MSG_FIELD_TYPE_REGEX and PRIMITIVE_TYPES
_MSG_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PRIMITIVES = frozenset({'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16',
                         'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string'})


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
    """The full ``ros2msg`` schema text of a message type, as rosbag2's
    ``LocalMessageDefinitionSource::get_full_text`` builds it.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type``, e.g. ``sensor_msgs/msg/JointState``.

    Returns
    -------
    str
        The type's ``.msg`` file, then each dependency not seen yet, depth first in sorted
        order, after a line of 80 '=' and ``MSG: pkg/Type``.

    Raises
    ------
    ValueError
        Naming the type: not of the form ``pkg/msg/Type``, its package not installed, no
        ``.msg`` file.
    """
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
    """The type description hash of a message type (what rosbag2 stores as
    ``topic_type_hash``).

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type``.

    Returns
    -------
    str
        ``RIHS01_...``, from the ``Type.json`` the message package installs beside its ``.msg``.

    Raises
    ------
    ValueError
        Naming the file when it is missing or holds no hash of the type.
    """
    package, name = _checked_type(type_name)
    path = _share(package) / 'msg' / f'{name}.json'
    try:
        hashes = json.loads(path.read_text())['type_hashes']
        return next(entry['hash_string'] for entry in hashes if entry['type_name'] == type_name)
    except (OSError, ValueError, KeyError, TypeError, StopIteration) as error:
        raise ValueError(f'{path}: no type hash of {type_name} ({type(error).__name__}: '
                         f'{error})') from None
