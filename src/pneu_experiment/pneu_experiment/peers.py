"""How the experiment talks to the other nodes: one helper whose every wait has a timeout
(``Peers``), the plant's client (lifecycle, factors, reset: the emulator only) and the
controller's (reset with the trial's setpoint, its definition, coming back after a loss).

The replies the emulator's services give are defined once, in ``pneu_contract.contract``
(``reset_reply``/``reset_stamp`` and ``setpoint_reply``).
"""

from __future__ import annotations

import collections
import time

from lifecycle_msgs.msg import State as LifecycleState
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from std_srvs.srv import Trigger

from pneu_contract import contract, graph, messages
from pneu_runtime.program import POLL_PERIOD, stop_requested
from pneu_runtime.scheduling import scheduling_params

# [s] a killed rig's endpoints leave the graph within its participants' 5 s lease
# (pneu_runtime/config/fastdds.xml)
GRAPH_SETTLE = 6.0
# [s] how long after start-up the graph is complete enough to judge "one rig": nodes that were
# there before are announced within 1 s (fastdds.xml) and their endpoints follow; on a loaded
# machine a check made sooner saw one of two plants (the second was found before trial 1).
DISCOVERY_TIME = 3.0
RETRY_ASK = 2.0  # [s] a lost controller's unanswered reset is asked again after this
PAUSES_KEPT = 2000  # loop passes whose gaps are kept (seconds' worth at 1 kHz)
# Parameters of the peers that do not change a trial: how a node starts, is scheduled and waits
# for the recorder. Every other parameter of their tables defines the experiment.
NOT_DEFINING = frozenset({'autostart', 'record_window', 'record_timeout',
                          *(p.name for p in scheduling_params())})


class PeerError(RuntimeError):
    """A node of the graph did not answer in time: the run stops."""


class PeerLostError(RuntimeError):
    """A peer stopped in the middle of a trial: the trial fails, the run may go on."""

    def __init__(self, who: str, reason: str):
        super().__init__(reason)
        self.who = who


class OwnStallError(RuntimeError):
    """The experiment itself stopped listening (its loop paused): not the peer's fault; the
    trial runs again."""


class Peers:
    """The experiment's loop and its waits for other nodes.

    Parameters
    ----------
    node : rclpy.node.Node
        The experiment node.
    loop : pneu_runtime.loop.StreamLoop
        Its loop (the 1 kHz streams taken without an executor pass).
    timeout : float
        Longest wait [s] for a peer to appear or to answer (``peer_timeout``).
    """

    def __init__(self, node, loop, timeout: float):
        self.node = node
        self.loop = loop
        self.timeout = timeout
        self.started = time.monotonic()  # [s] when the node joined the graph
        self._last_pass = None  # [s] monotonic, when the previous pass ended
        self._asked = 0.0  # [s] the previous pass's own wait
        # (end of a pass [s], how much longer than asked it took [s]): the loop's own pauses
        self.pauses = collections.deque(maxlen=PAUSES_KEPT)

    def spin_once(self, timeout: float) -> None:
        """Wait at most ``timeout`` [s] for anything of the node and handle it (KeyboardInterrupt
        once a stop is requested). Notes how much longer than asked each pass took."""
        if stop_requested():
            raise KeyboardInterrupt
        self.loop.spin_once(timeout)
        now = time.monotonic()
        if self._last_pass is not None:
            # A pass ends early when something came: only the time beyond the wait counts.
            self.pauses.append((now, max(now - self._last_pass - self._asked, 0.0)))
        self._last_pass, self._asked = now, timeout

    def longest_pause(self, since: float) -> float:
        """The experiment's own longest pause [s] between loop passes after ``since`` [s,
        monotonic]: a gap in which it was not listening (a callback, the analysis, the garbage
        collector, the machine)."""
        longest = max((gap for end, gap in self.pauses if end >= since), default=0.0)
        if self._last_pass is not None:  # the pass now running
            longest = max(longest, time.monotonic() - self._last_pass - self._asked, 0.0)
        return longest

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.spin_once(max(deadline - time.monotonic(), 0.0))

    def wait(self, future, what: str):
        """The result of ``future``; PeerError naming ``what`` if it has none in time."""
        deadline = time.monotonic() + self.timeout
        while not future.done() and time.monotonic() < deadline:
            self.spin_once(POLL_PERIOD)
        if not future.done():
            raise PeerError(f'no reply to {what} within {self.timeout:g} s: is the node '
                            'running?')
        return future.result()

    def wait_until(self, ready, what: str, timeout: float | None = None) -> None:
        """Spin until ``ready()``; PeerError naming ``what`` after ``timeout`` [s]."""
        timeout = self.timeout if timeout is None else timeout
        deadline = time.monotonic() + timeout
        while not ready():
            if time.monotonic() > deadline:
                raise PeerError(f'{what} not available after {timeout:g} s')
            self.spin_once(POLL_PERIOD)

    def call(self, client, request, what: str):
        """Call a service once it is there; its reply (PeerError if none in time)."""
        self.wait_until(client.service_is_ready, f'service {client.srv_name} ({what})')
        return self.wait(client.call_async(request), what)

    def read_parameters(self, client, node_name: str, names) -> dict:
        """name -> value of ``names`` on ``node_name`` (its parameter services)."""
        names = list(names)
        self.wait_until(client.services_are_ready,
                        f'the parameter services of node {node_name!r}')
        reply = self.wait(client.get_parameters(names),
                          f'reading the parameters of {node_name!r}')
        return {n: parameter_value_to_python(v) for n, v in zip(names, reply.values,
                                                                strict=True)}

    def publishers(self, topic: str) -> list[str]:
        """The nodes publishing ``topic`` (fully qualified, one per publisher), named once
        discovery knows them."""
        resolved = self.node.resolve_topic_name(topic)
        return graph.settled_endpoints(
            lambda: self.node.get_publishers_info_by_topic(resolved), self.spin_once)

    def node_names(self) -> list[str]:
        """Every node of the graph, fully qualified, one entry per node."""
        return [graph.qualified(namespace, name)
                for name, namespace in self.node.get_node_names_and_namespaces()]


def defining_parameters(params) -> list[str]:
    """The names of a peer's parameter table (``Param``s) that define an experiment."""
    return [p.name for p in params if p.name not in NOT_DEFINING]


class ControllerClient:
    """The controller: its reset (which reports the setpoint it holds), its parameters."""

    def __init__(self, node, peers: Peers, name: str):
        self.node, self.peers, self.name = node, peers, name
        self.reset_client = node.create_client(Trigger, f'{name}/reset')
        self.parameters = AsyncParameterClient(node, name)
        self.setpoint_publisher = node.create_publisher(
            messages.Float64, messages.SETPOINT_TOPIC, messages.SETPOINT_QOS)

    def definition(self) -> dict:
        """The controller's parameters that define the experiment (from its own table)."""
        from pneu_fuzzy_controller.controller_node import PARAMS

        return self.peers.read_parameters(self.parameters, self.name,
                                          defining_parameters(PARAMS))

    def wait_ready(self) -> None:
        self.peers.wait_until(self.reset_client.service_is_ready,
                              f'controller {self.name!r} (service {self.reset_client.srv_name})')

    def send_setpoint(self, setpoint: float) -> None:
        self.setpoint_publisher.publish(messages.setpoint_message(setpoint))

    def confirm_setpoint(self, setpoint: float) -> None:
        """Reset the controller until it reports ``setpoint`` [m] (it may come after the
        reply)."""
        wanted = contract.setpoint_reply(setpoint)
        deadline = time.monotonic() + self.peers.timeout
        while True:
            answer = self.peers.call(self.reset_client, Trigger.Request(),
                                     'resetting the controller')
            if answer.message == wanted:
                return
            if time.monotonic() > deadline:
                raise PeerError(f'the controller reports {answer.message!r}, not {wanted}: see '
                                'its log')
            self.send_setpoint(setpoint)
            self.peers.spin_once(0.05)

    def wait_back(self, deadline: float) -> bool:
        """True once the controller answers its reset again, before ``deadline`` [s]. A request
        can go to the dead controller, whose endpoints stay in the graph until their lease ends:
        unanswered after RETRY_ASK, it is asked again."""
        client = self.reset_client
        pending, sent = None, 0.0
        try:
            while time.monotonic() < deadline:
                self.peers.spin_once(POLL_PERIOD)
                if pending is not None and pending.done():
                    pending = None
                    return True
                if pending is not None and time.monotonic() - sent > RETRY_ASK:
                    client.remove_pending_request(pending)
                    pending = None
                if pending is None and client.service_is_ready():
                    pending, sent = client.call_async(Trigger.Request()), time.monotonic()
            return False
        finally:
            if pending is not None:
                client.remove_pending_request(pending)


class PlantClient:
    """The plant emulator: lifecycle (hold/run), parameters (the trial's factors), reset."""

    def __init__(self, node, peers: Peers, name: str):
        self.peers, self.name = peers, name
        self.change_state_client = node.create_client(ChangeState, f'{name}/change_state')
        self.get_state_client = node.create_client(GetState, f'{name}/get_state')
        self.reset_client = node.create_client(Trigger, f'{name}/reset')
        self.parameters = AsyncParameterClient(node, name)

    def transition(self, transition: int, label: str) -> None:
        reply = self.peers.call(self.change_state_client, ChangeState.Request(
            transition=Transition(id=transition)), f'{label} the plant')
        if not reply.success:
            raise PeerError(f'the plant refused to {label.rstrip("ing")}e')

    def lifecycle_state(self) -> int:
        return self.peers.call(self.get_state_client, GetState.Request(),
                               "reading the plant's lifecycle state").current_state.id

    def hold(self, hold: bool) -> None:
        """Deactivate (hold, valve centred) or activate the plant; configure it if needed."""
        state = self.lifecycle_state()
        if state == LifecycleState.PRIMARY_STATE_UNCONFIGURED:
            self.transition(Transition.TRANSITION_CONFIGURE, 'configuring')
            state = LifecycleState.PRIMARY_STATE_INACTIVE
        if hold and state == LifecycleState.PRIMARY_STATE_ACTIVE:
            self.transition(Transition.TRANSITION_DEACTIVATE, 'deactivating')
        elif not hold and state == LifecycleState.PRIMARY_STATE_INACTIVE:
            self.transition(Transition.TRANSITION_ACTIVATE, 'activating')

    def read(self) -> tuple[dict, dict]:
        """(physics, node settings): the plant's PlantParams fields and the node parameters
        that define the experiment, both from the plant's own tables."""
        from pneu_plant.params import PlantParams
        from pneu_plant.plant_node import PROGRAM

        physics = list(PlantParams.__dataclass_fields__)
        own = [n for n in defining_parameters(PROGRAM.params) if n not in physics]
        values = self.peers.read_parameters(self.parameters, self.name, [*physics, *own])
        return ({n: values[n] for n in physics}, {n: values[n] for n in own})

    def set_factors(self, names, params) -> str | None:
        """Set the parameters ``names`` of ``params`` (a PlantParams) atomically; the rejection
        reason, if any."""
        changes = [Parameter(name, value=float(getattr(params, name))) for name in names]
        result = self.peers.wait(self.parameters.set_parameters_atomically(changes),
                                 'setting the plant parameters')
        return None if result.result.successful else result.result.reason

    def reset(self) -> int:
        """Reset the plant; the stamp [ns] of its reset state."""
        reply = self.peers.call(self.reset_client, Trigger.Request(), 'resetting the plant')
        stamp_ns = contract.reset_stamp(reply.message) if reply.success else None
        if stamp_ns is None:
            raise PeerError(f'plant reset failed: {reply.message!r}')
        return stamp_ns
