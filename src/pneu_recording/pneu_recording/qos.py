"""The QoS profiles a recording stores, as rosbag2 (Jazzy) lays them out.

``rosbag2_storage/src/rosbag2_storage/qos.cpp``: ``offered_qos_profiles`` is the YAML of the
list of offered profiles (``serialize_rclcpp_qos_vector``), keys in the order of
``convert<Rosbag2QoS>::encode``, policies as the rmw strings (bag metadata version 9,
ros2/rosbag2#1476), durations as ``sec``/``nsec`` (infinite: 9223372036 s 854775807 ns).
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

INFINITE_NS = 2**63 - 1  # RMW_DURATION_INFINITE: {9223372036 s, 854775807 ns}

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


def qos_mapping(profile) -> dict:
    """The QoS mapping ``Channel`` takes, from an rclpy ``QoSProfile``.

    An unset duration (0, "use the middleware default") becomes infinite and an unset liveliness
    becomes automatic: what the middleware (and so rosbag2) reports for such a publisher's offer.

    Parameters
    ----------
    profile : rclpy.qos.QoSProfile
        Or any object with its attributes: policies as enums named like rclpy's (or their
        names), ``depth``, durations with ``nanoseconds`` (or integers [ns]).

    Returns
    -------
    dict
        The keys of ``QOS_KEYS``, in that order: ``history``, ``reliability``, ``durability``,
        ``liveliness`` (str, rmw's lower-case names), ``depth`` (int), ``deadline_ns``,
        ``lifespan_ns``, ``liveliness_lease_duration_ns`` (int [ns], ``INFINITE_NS`` when
        unset) and ``avoid_ros_namespace_conventions`` (bool).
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


def checked_qos(topic: str, profile: Mapping) -> dict:
    """An offered QoS profile, checked.

    Parameters
    ----------
    topic : str
        The topic, for the message.
    profile : mapping
        The keys of ``QOS_KEYS`` (``qos_mapping``'s layout).

    Returns
    -------
    dict
        ``profile`` as a dict.

    Raises
    ------
    ValueError
        Naming the topic, the key and the allowed values.
    """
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


def rosbag2_qos(profile: Mapping) -> dict:
    """One profile as rosbag2 stores it (``convert<Rosbag2QoS>::encode``, qos.cpp).

    Parameters
    ----------
    profile : mapping
        A checked profile (``checked_qos``).

    Returns
    -------
    dict
        ``history``, ``depth``, ``reliability``, ``durability``, ``deadline``, ``lifespan``,
        ``liveliness``, ``liveliness_lease_duration``, ``avoid_ros_namespace_conventions``, in
        that order; durations as {``sec``, ``nsec``}.
    """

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
