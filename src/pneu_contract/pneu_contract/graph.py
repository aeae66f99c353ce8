"""One rig per graph: the checks the experiment (at start-up, before and during every trial)
and ``check_driver`` share. Two drivers publishing the state, two nodes of one peer's name or a
second commander of the valve make every figure of a trial meaningless (answers counted twice,
commands mixed), so each is an error that names the nodes.

Endpoint information names its node only once discovery has the node's own announcement; until
then rmw reports ``_NODE_NAME_UNKNOWN_``: ``endpoint_nodes`` returns None then, and callers wait
(``settled_endpoints``) rather than print a placeholder.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable

UNKNOWN = '_NODE_NAME_UNKNOWN_'
UNKNOWN_NAMESPACE = '_NODE_NAMESPACE_UNKNOWN_'


def qualified(namespace: str, name: str) -> str:
    """'/ns/name' of a node."""
    return namespace.rstrip('/') + '/' + name


def endpoint_nodes(infos: Iterable) -> list[str] | None:
    """The fully qualified node names of endpoint infos (``TopicEndpointInfo``), one per
    endpoint (a node with two publishers counts twice), sorted; None while any is unknown."""
    names = []
    for info in infos:
        if info.node_name == UNKNOWN or info.node_namespace == UNKNOWN_NAMESPACE:
            return None
        names.append(qualified(info.node_namespace, info.node_name))
    return sorted(names)


def settled_endpoints(query: Callable[[], list], wait: Callable[[float], None],
                      timeout: float = 2.0) -> list[str]:
    """``endpoint_nodes(query())`` once every endpoint has its node's name, waiting with
    ``wait(seconds)`` (which should spin the caller's node) up to ``timeout`` [s]; then the names
    as known, unknown ones as '(an undiscovered node)'."""
    deadline = time.monotonic() + timeout
    while True:
        infos = query()
        names = endpoint_nodes(infos)
        if names is not None:
            return names
        if time.monotonic() > deadline:
            return sorted('(an undiscovered node)' if i.node_name == UNKNOWN
                          else qualified(i.node_namespace, i.node_name) for i in infos)
        wait(0.05)


def rig_problems(state_publishers: list[str], command_publishers: list[str],
                 node_names: list[str], state_topic: str, command_topic: str,
                 peers: Iterable[str] = (), commander: str | None = None) -> list[str]:
    """What makes the graph hold more than one rig, each in one line that names the nodes.

    Parameters
    ----------
    state_publishers : list of str
        Fully qualified nodes publishing the state stream (one entry per publisher).
    command_publishers : list of str
        Fully qualified nodes publishing valve commands.
    node_names : list of str
        Every node of the graph, fully qualified (one entry per node, so a name taken twice
        appears twice).
    state_topic, command_topic : str
        The topics' names as the user knows them, for the messages.
    peers : iterable of str
        Fully qualified names of which at most one node may exist (the plant, the controller).
    commander : str, optional
        The one node allowed to publish commands (None: nobody but the caller, which is left out
        of ``command_publishers``).

    Returns
    -------
    list of str
        The problems; empty when the graph holds one rig.
    """
    problems = []
    if len(state_publishers) > 1:
        problems.append(f'{_count(len(state_publishers))} nodes publish {state_topic}: '
                        f'{", ".join(state_publishers)}; stop the other rig first')
    for peer in peers:
        if node_names.count(peer) > 1:
            problems.append(f'{node_names.count(peer)} nodes are named {peer}; stop the other '
                            'rig first')
    others = [n for n in command_publishers if n != commander]
    if others and commander is not None:
        problems.append(f'{_count(len(command_publishers))} nodes publish {command_topic}: '
                        f'{", ".join(command_publishers)}; only {commander} may command the '
                        'valve')
    elif others:
        verb, pronoun = ('publishes', 'it') if len(others) == 1 else ('publish', 'them')
        problems.append(f'{", ".join(others)} {verb} {command_topic}: stop {pronoun} first (one '
                        'node at a time may command the valve)')
    return problems


def _count(n: int) -> str:
    return {1: 'one', 2: 'two', 3: 'three'}.get(n, str(n))
