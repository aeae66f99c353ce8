"""``check_driver``'s view of the graph: is a driver there, is it the only one, do its topics
have the contract's types and a QoS the rig's subscribers can match, and does nobody else
command the valve. The one-rig rules are ``pneu_contract.graph``'s, shared with the
experiment; nodes are named only once discovery knows them."""

from __future__ import annotations

import time

import rclpy
from rclpy.parameter import parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import QoSCompatibility, qos_check_compatible

from pneu_contract import contract, graph, messages
from pneu_contract.driver_checks import Check
from pneu_contract.parameters import valve_params, valve_range

VALVE_PARAMETERS = [p.name for p in valve_params('')]
PARAMETER_TIMEOUT = 2.0  # [s] for a driver's parameter services to answer


def _policies(qos) -> str:
    return f'{qos.reliability.name.lower().replace("_", " ")}/{qos.durability.name.lower()}'


class ParameterSilenceError(RuntimeError):
    """A driver's parameter services did not answer: its declared valve range is unknown."""


class DriverGraph:
    """The graph as the checker node sees it (its own endpoints left out).

    Parameters
    ----------
    node : rclpy.node.Node
        The checker.
    """

    def __init__(self, node):
        self.node = node
        self.own = graph.qualified(node.get_namespace(), node.get_name())

    def _infos(self, topic: str, kind: str) -> list:
        resolved = self.node.resolve_topic_name(topic)
        infos = (self.node.get_publishers_info_by_topic(resolved) if kind == 'publishers'
                 else self.node.get_subscriptions_info_by_topic(resolved))
        return [i for i in infos if graph.qualified(i.node_namespace, i.node_name) != self.own]

    def _wait(self, seconds: float) -> None:
        time.sleep(seconds)

    def publishers(self, topic: str) -> list[str]:
        """The nodes publishing ``topic`` (one per publisher), named once discovery knows
        them."""
        return graph.settled_endpoints(lambda: self._infos(topic, 'publishers'), self._wait)

    def subscribers(self, topic: str) -> list[str]:
        return graph.settled_endpoints(lambda: self._infos(topic, 'subscribers'), self._wait)

    def discover(self, timeout: float, poll) -> bool:
        """Wait until a driver publishes the state and takes commands (``poll()`` between
        looks)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self._infos(contract.STATE_TOPIC, 'publishers') and \
                    self._infos(contract.COMMAND_TOPIC, 'subscribers'):
                time.sleep(0.3)  # the rest of its endpoints
                return True
            poll()
            time.sleep(0.05)
        return False

    def declared_range(self, drivers):
        """The ValveRange the driver declares (parameters ``valve_*_voltage``), or None when it
        declares none (no parameter services, or those parameters unset or inconsistent).
        ParameterSilenceError when its parameter services are there but do not answer within
        ``PARAMETER_TIMEOUT``: what it declares is then unknown, and nothing may be driven."""
        for driver in sorted(drivers):
            namespace, _, name = driver.rpartition('/')
            services = dict(self.node.get_service_names_and_types_by_node(name, namespace or '/'))
            if f'{driver}/get_parameters' not in services:
                continue
            client = AsyncParameterClient(self.node, driver)
            future = (client.get_parameters(VALVE_PARAMETERS)
                      if client.wait_for_services(timeout_sec=PARAMETER_TIMEOUT) else None)
            if future is not None:
                rclpy.spin_until_future_complete(self.node, future,
                                                 timeout_sec=PARAMETER_TIMEOUT)
            if future is None or future.result() is None:
                raise ParameterSilenceError(
                    f'{driver} has parameter services but did not answer within '
                    f'{PARAMETER_TIMEOUT:g} s: its valve range is unknown (nothing was driven)')
            values = {n: parameter_value_to_python(v)
                      for n, v in zip(VALVE_PARAMETERS, future.result().values, strict=True)}
            try:
                return valve_range(values)
            except (ValueError, TypeError):  # unset (None) or inconsistent: declares none
                return None
        return None

    def checks(self) -> tuple[list[Check], set]:
        """Topics present, their types and QoS, one rig, and nobody else commanding the valve;
        also the names of the driver's nodes."""
        found = {t: self._infos(t, 'publishers') for t in (contract.STATE_TOPIC,
                                                           *contract.PRESSURE_TOPICS)}
        names = {t: self.publishers(t) for t in found}
        commanded_by = self._infos(contract.COMMAND_TOPIC, 'subscribers')
        takers = self.subscribers(contract.COMMAND_TOPIC)
        drivers = set(names[contract.STATE_TOPIC])
        diagnostics = [i for i in self._infos(contract.DIAGNOSTICS_TOPIC, 'publishers')
                       if graph.qualified(i.node_namespace, i.node_name) in drivers]
        present = [f'{t} ({", ".join(sorted(set(n)))})' for t, n in names.items() if n]
        missing = [t for t in (contract.STATE_TOPIC,) if not found[t]]
        commanders = self.publishers(contract.COMMAND_TOPIC)
        one_rig = graph.rig_problems(names[contract.STATE_TOPIC], commanders, [],
                                     contract.STATE_TOPIC, contract.COMMAND_TOPIC)
        result = [Check('topics', not missing and bool(commanded_by) and len(drivers) <= 1
                        and len(names[contract.STATE_TOPIC]) <= 1,
                        'publishes ' + ', '.join(present) + f'; {contract.COMMAND_TOPIC} taken '
                        f'by {", ".join(sorted(set(takers))) or "nobody"}'
                        + (f'; missing: {", ".join(missing)}' if missing else '')
                        + ''.join(f'; {p}' for p in one_rig if 'publish ' + contract.STATE_TOPIC
                                  in p))]
        types = contract.TOPIC_TYPES
        wrong = [f'{t} is {i.topic_type}, not {types[t]}'
                 for t, infos in [*found.items(), (contract.COMMAND_TOPIC, commanded_by),
                                  (contract.DIAGNOSTICS_TOPIC, diagnostics)]
                 for i in infos if i.topic_type != types[t]]
        result.append(Check('types', not wrong, '; '.join(wrong) or 'as the contract says'))
        result.append(self.qos_check(found, commanded_by))
        result.append(Check('no other commander', not commanders,
                            '; '.join(p for p in one_rig if contract.COMMAND_TOPIC in p)
                            + ' (stop the controller: the checker drives the valve)'
                            if commanders else f'only the checker publishes '
                            f'{contract.COMMAND_TOPIC}'))
        return result, drivers

    def qos_check(self, found, commanded_by) -> Check:
        """What the driver offers against what the rig's subscribers ask, and what its command
        subscription asks against what a controller (reliable) or a best-effort commander
        offers."""
        problems, offered_words = [], []
        for topic, infos in found.items():
            if not infos:
                continue
            offered = [i.qos_profile for i in infos]
            asking = {'any rig subscriber': messages.SENSOR_QOS,
                      'recorder': messages.recording_qos(offered)}
            if topic == contract.STATE_TOPIC:
                asking['controller'] = messages.LATEST_QOS
            for info in infos:
                offered_words.append(f'{topic} {_policies(info.qos_profile)}')
                for who, qos in asking.items():
                    compatibility, reason = qos_check_compatible(info.qos_profile,
                                                                 messages.as_reported(qos))
                    if compatibility == QoSCompatibility.ERROR:
                        problems.append(f'{topic} to the {who}: {reason}')
        for info in commanded_by:
            offered_words.append(f'{contract.COMMAND_TOPIC} asks {_policies(info.qos_profile)}')
            for who, qos in (('controller', messages.STREAM_QOS),
                             ('best-effort commander', messages.SENSOR_DATA_QOS)):
                compatibility, reason = qos_check_compatible(messages.as_reported(qos),
                                                             info.qos_profile)
                if compatibility == QoSCompatibility.ERROR:
                    problems.append(f'{contract.COMMAND_TOPIC} from a {who}: {reason}')
        return Check('qos', not problems, '; '.join(problems) or '; '.join(offered_words))
