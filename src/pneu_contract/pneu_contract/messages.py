"""The one place where ROS messages and the rig's domain values meet, and the QoS of each stream
(the topics, units and rules are in ``pneu_contract.contract``).

QoS:

* publishers of state and commands: reliable, keep last 1000, volatile (``STREAM_QOS``). A
  physical driver may publish its sensor streams best effort (the sensor-data profile) instead.
* subscribers of state and commands: best effort (``SENSOR_QOS``, ``LATEST_QOS``), which matches
  reliable and best-effort publishers alike. A lost sample costs lockstep one re-published state
  (the plant re-publishes a state left unanswered) and realtime nothing (the next sample comes a
  millisecond later).
* the controller reads the state with depth 1 (``LATEST_QOS``): it answers the newest state, not
  a queue of stale ones.
* a recorder subscribes best effort with a deep queue (``recording_qos``), whatever is offered,
  in realtime and on a physical rig: reliable recorder subscriptions to the 1 kHz streams (as
  rosbag2 would choose for reliable publishers) make the plant's and controller's middleware
  threads handle the recorder's heartbeats and acknowledgements in the loop, which broke its
  answered fraction and latency in bench/bench_realtime.py. A sample lost on the way leaves the
  trial's record incomplete, and the experiment runs the trial again.
* lockstep on the emulator: the recorder subscribes reliably (``recording_qos(...,
  reliable=True)``) and acknowledges what it holds on ``RECORDED_TOPIC`` (reliable, keep last 1:
  only the newest acknowledgement matters); the plant runs at most its ``record_window`` ahead,
  which the publishers' 1000-deep history covers, so a lockstep record loses nothing, however
  loaded the machine (the plant waits instead).
* the setpoint is reliable and transient-local with depth 1, so a controller started later still
  gets it.
"""

from __future__ import annotations

import math

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.duration import Infinite
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Float64

from pneu_contract.contract import (  # noqa: F401 (re-exported: the nodes' one import)
    CLOCK_TOPIC,
    COMMAND_TOPIC,
    DIAGNOSTICS_TOPIC,
    FRAME_ID,
    JOINT_NAME,
    PRESSURE_TOPICS,
    RECORDED_TOPIC,
    SETPOINT_TOPIC,
    STATE_TOPIC,
    VALVE_NAME,
)

STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                        reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)
LATEST_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)
SETPOINT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
RECORDED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
# What a ROS-conventional driver offers for its sensor streams (best effort, depth 5).
SENSOR_DATA_QOS = qos_profile_sensor_data
RECORDER_DEPTH = 10_000  # 10 s of a 1 kHz stream: a recorder starved of CPU catches up


def recording_qos(offered, reliable: bool = False) -> QoSProfile:
    """A recorder's subscription QoS for a topic whose publishers offer ``offered`` (a list of
    QoSProfile): keep last ``RECORDER_DEPTH``; transient local only if every publisher is. Best
    effort (it matches every publisher and costs the publishers no acknowledgements: see the
    module docstring), unless ``reliable`` (lockstep, where every publisher is the emulator's
    reliable one and the recorder window bounds what is in flight)."""
    offered = list(offered)
    latched = bool(offered) and all(
        q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=RECORDER_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def as_reported(qos: QoSProfile) -> QoSProfile:
    """``qos`` as the graph reports an endpoint's profile (``get_publishers_info_by_topic``):
    unset durations infinite, system-default liveliness automatic. Compare a profile read from
    the graph with this one, not with ``qos``: ``qos_check_compatible`` takes an unset deadline
    for none at all and finds an infinite one incompatible with it."""
    def duration(value):
        return value if value.nanoseconds else Infinite

    liveliness = (LivelinessPolicy.AUTOMATIC if qos.liveliness == LivelinessPolicy.SYSTEM_DEFAULT
                  else qos.liveliness)
    return QoSProfile(history=qos.history, depth=qos.depth, reliability=qos.reliability,
                      durability=qos.durability, lifespan=duration(qos.lifespan),
                      deadline=duration(qos.deadline), liveliness=liveliness,
                      liveliness_lease_duration=duration(qos.liveliness_lease_duration))


def stamp_to_ns(stamp) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _set_stamp(header, stamp_ns: int) -> None:
    header.stamp.sec, header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)


def state_messages(stamp_ns: int, position: float, velocity: float, pressure_1: float,
                   pressure_2: float, force: float):
    """The three messages of one sample: (JointState, FluidPressure P1, FluidPressure P2)."""
    joint = JointState()
    _set_stamp(joint.header, stamp_ns)
    joint.header.frame_id = FRAME_ID
    joint.name = [JOINT_NAME]
    joint.position = [float(position)]
    joint.velocity = [float(velocity)]
    joint.effort = [float(force)]
    chambers = []
    for pressure in (pressure_1, pressure_2):
        message = FluidPressure()
        message.header = joint.header
        message.fluid_pressure = float(pressure)
        message.variance = 0.0
        chambers.append(message)
    return joint, chambers[0], chambers[1]


def joint_state_values(message: JointState):
    """(stamp [ns], position [m], velocity [m/s], force [N]) of the piston; ValueError if the
    message does not carry the piston's position. Velocity and force are NaN when absent."""
    if JOINT_NAME not in message.name:
        raise ValueError(f'joint state has no {JOINT_NAME!r} joint (names: {list(message.name)})')
    index = list(message.name).index(JOINT_NAME)

    def field(values):
        return float(values[index]) if len(values) > index else math.nan

    if len(message.position) <= index:
        raise ValueError(f'joint state carries no position for {JOINT_NAME!r}')
    return (stamp_to_ns(message.header.stamp), field(message.position), field(message.velocity),
            field(message.effort))


def pressure_value(message: FluidPressure):
    """(stamp [ns], pressure [Pa absolute])."""
    return stamp_to_ns(message.header.stamp), float(message.fluid_pressure)


def command_message(answered_stamp_ns: int, voltage: float) -> JointState:
    """A valve command of ``voltage`` [V] answering the state stamped ``answered_stamp_ns``."""
    message = JointState()
    _set_stamp(message.header, answered_stamp_ns)
    message.header.frame_id = FRAME_ID
    message.name = [VALVE_NAME]
    message.effort = [float(voltage)]
    return message


def command_values(message: JointState):
    """(answered stamp [ns], voltage [V], names the valve); the voltage is NaN when the message
    carries none for the valve."""
    voltage = math.nan
    has_valve = VALVE_NAME in message.name
    if has_valve:
        index = list(message.name).index(VALVE_NAME)
        if len(message.effort) > index:
            voltage = float(message.effort[index])
    return stamp_to_ns(message.header.stamp), voltage, has_valve


def setpoint_message(position: float) -> Float64:
    """A setpoint [m]."""
    return Float64(data=float(position))


def time_message(stamp_ns: int) -> Time:
    """builtin_interfaces/Time of ``stamp_ns`` (the recorder's acknowledgement)."""
    seconds, nanoseconds = divmod(int(stamp_ns), 1_000_000_000)
    return Time(sec=seconds, nanosec=nanoseconds)


def clock_message(stamp_ns: int) -> Clock:
    """/clock at ``stamp_ns``."""
    message = Clock()
    message.clock.sec, message.clock.nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return message


LEVELS = {'ok': DiagnosticStatus.OK, 'warn': DiagnosticStatus.WARN,
          'error': DiagnosticStatus.ERROR, 'stale': DiagnosticStatus.STALE}


def diagnostics_message(stamp, name: str, hardware_id: str, level: str, summary: str,
                        values: dict) -> DiagnosticArray:
    """A DiagnosticArray with one status (``level``: ok, warn, error or stale); ``stamp`` is a
    builtin_interfaces/Time (the node's clock)."""
    status = DiagnosticStatus(level=LEVELS[level], name=name, message=summary,
                              hardware_id=hardware_id)
    status.values = [KeyValue(key=str(k), value=_text(v)) for k, v in values.items()]
    array = DiagnosticArray(status=[status])
    array.header.stamp = stamp
    return array


def diagnostics_values(array: DiagnosticArray) -> list[tuple[str, str, str, dict]]:
    """(name, level, message, values) of each status of a DiagnosticArray."""
    names = {v: k for k, v in LEVELS.items()}
    return [(s.name, names.get(s.level, str(s.level)), s.message,
             {kv.key: kv.value for kv in s.values}) for s in array.status]


def _text(value) -> str:
    if isinstance(value, float):
        return f'{value:.6g}'
    return str(value)
