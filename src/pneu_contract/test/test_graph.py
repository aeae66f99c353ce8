"""The one-rig-per-graph rules, ROS-free (the endpoint infos are stand-ins)."""

from types import SimpleNamespace

import pytest

from pneu_contract import graph

STATE, COMMAND = 'piston/joint_states', 'valve/command'


def info(name, namespace='/'):
    return SimpleNamespace(node_name=name, node_namespace=namespace)


@pytest.mark.parametrize('state, commands, nodes, expected', [
    pytest.param(['/plant'], ['/controller'], ['/plant', '/controller'], [], id='one-rig'),
    pytest.param(['/plant', '/plant'], ['/controller'], ['/plant', '/plant', '/controller'],
                 ['two nodes publish piston/joint_states: /plant, /plant; stop the other rig '
                  'first', '2 nodes are named /plant; stop the other rig first'],
                 id='two-plants'),
    pytest.param(['/plant'], ['/controller', '/controller_old'],
                 ['/plant', '/controller', '/controller_old'],
                 ['two nodes publish valve/command: /controller, /controller_old; only '
                  '/controller may command the valve'], id='second-commander'),
    pytest.param(['/plant'], ['/controller', '/controller'],
                 ['/plant', '/controller', '/controller'],
                 ['2 nodes are named /controller; stop the other rig first'],
                 id='two-controllers'),
])
def test_rig_problems_name_the_nodes(state, commands, nodes, expected):
    problems = graph.rig_problems(state, commands, nodes, STATE, COMMAND,
                                  peers=['/plant', '/controller'], commander='/controller')
    assert problems == expected


def test_a_checker_that_commands_itself_allows_no_other_commander():
    problems = graph.rig_problems(['/driver'], ['/controller'], [], STATE, COMMAND)
    assert problems == ['/controller publishes valve/command: stop it first (one node at a time '
                        'may command the valve)']


def test_endpoints_are_named_only_once_discovery_knows_them():
    assert graph.endpoint_nodes([info('plant'), info('x', '/rig2')]) == ['/plant', '/rig2/x']
    assert graph.endpoint_nodes([info('plant'), info(graph.UNKNOWN,
                                                     graph.UNKNOWN_NAMESPACE)]) is None


def test_settled_endpoints_waits_for_the_names():
    answers = iter([[info(graph.UNKNOWN, graph.UNKNOWN_NAMESPACE)], [info('driver')]])
    waited = []
    assert graph.settled_endpoints(lambda: next(answers), waited.append) == ['/driver']
    assert waited == [0.05]
