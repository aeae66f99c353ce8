"""The rig's topic contract and the one place where messages and domain values meet.

Every node of the graph (and a physical valve driver replacing the plant node) uses these names,
types, QoS and conversions. Topic names are relative, so a namespace or remapping moves them all.

=========================  ==========================  ======================================
topic                      type                        content
=========================  ==========================  ======================================
``piston/joint_states``    sensor_msgs/JointState      name ``[piston]``: position [m],
                                                       velocity [m/s], effort = A (P1 - P2) [N]
``chamber1/pressure``      sensor_msgs/FluidPressure   P1 [Pa absolute]
``chamber2/pressure``      sensor_msgs/FluidPressure   P2 [Pa absolute]
``valve/command``          sensor_msgs/JointState      name ``[valve]``: effort = coil voltage
                                                       [V]; header.stamp = stamp of the state
                                                       it answers
``setpoint``               std_msgs/Float64            piston setpoint [m]
``/clock``                 rosgraph_msgs/Clock         plant time (lockstep mode only)
=========================  ==========================  ======================================

The three state messages of one tick carry the same header stamp, the plant's time. The command
echoes the stamp of the state it was computed from: lockstep uses it to know the answer has
come, and ``plant time now - answered stamp`` is the loop latency.

QoS: reliable, keep last 1000, volatile for state and command: a lost message would stall the
lockstep loop, and a sample a slow reliable reader missed can be re-sent for a second (1000
ticks) after it was published. The controller subscribes with ``LATEST_QOS`` (depth 1): it
answers the newest state. A recorder keeps its own, deeper queue (the experiment node's
``RECORDER_QOS``, 10 s) and checks every trial for missing ticks. The setpoint is reliable and
transient-local with depth 1, so a controller started later still gets it.
"""

from __future__ import annotations

import math

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Float64

STATE_TOPIC = 'piston/joint_states'
PRESSURE_TOPICS = ('chamber1/pressure', 'chamber2/pressure')
COMMAND_TOPIC = 'valve/command'
SETPOINT_TOPIC = 'setpoint'
CLOCK_TOPIC = '/clock'
JOINT_NAME = 'piston'
VALVE_NAME = 'valve'
FRAME_ID = 'cylinder'

STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
# A controller's view of the state: only the newest counts. In lockstep there is never more than
# one unanswered state; in realtime a controller that fell behind answers the newest state, not a
# queue of stale ones (which would add their age to the loop latency).
LATEST_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
SETPOINT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)


def stamp_to_ns(stamp) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _set_stamp(header, stamp_ns: int) -> None:
    header.stamp.sec, header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)


def state_messages(stamp_ns: int, position: float, velocity: float, pressure_1: float,
                   pressure_2: float, force: float):
    """The three messages of one tick: (JointState, FluidPressure P1, FluidPressure P2)."""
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
    message does not carry the piston."""
    if JOINT_NAME not in message.name:
        raise ValueError(f'joint state has no {JOINT_NAME!r} joint (names: {list(message.name)})')
    index = list(message.name).index(JOINT_NAME)

    def field(values):
        return float(values[index]) if len(values) > index else math.nan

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
    """(answered stamp [ns], voltage [V]); the voltage is NaN when the message has none."""
    voltage = math.nan
    if VALVE_NAME in message.name:
        index = list(message.name).index(VALVE_NAME)
        if len(message.effort) > index:
            voltage = float(message.effort[index])
    return stamp_to_ns(message.header.stamp), voltage


def setpoint_message(position: float) -> Float64:
    """A setpoint [m]."""
    return Float64(data=float(position))


def clock_message(stamp_ns: int) -> Clock:
    """/clock at ``stamp_ns``."""
    message = Clock()
    message.clock.sec, message.clock.nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return message
