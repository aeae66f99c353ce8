"""src/pneu_bringup/launch/rig.launch.xml, read by pneu_bringup.graph (ros2 launch is not on
PyPI, so the host cannot run it): every node is a declared executable, every parameter one the
node has with a value it accepts, every file it names exists and is installed, every $(var) is an
<arg>, the trial duration is the one of pneu_analysis.design; docker/compose.yaml (which cannot
read the launch file) starts the same nodes with the same parameters; and tools/launch_graph.py
starts what the launch file defines (tests/test_launch_graph.py)."""

import re
from pathlib import Path

import pytest
import yaml
from test_packaging import DOCKER, DOCKERFILE, SRC, console_scripts, installed_files

from pneu_analysis.design import DEFAULT_DURATION
from pneu_bringup import graph as launch

LAUNCH = SRC / 'pneu_bringup' / 'launch' / 'rig.launch.xml'
GRAPH = launch.read(LAUNCH)
DEFAULTS = launch.argument_values(GRAPH, {})
NODE_MODULES = {'plant': 'pneu_plant.plant_node',
                'controller': 'pneu_fuzzy_controller.controller_node',
                'emulated_rig': 'pneu_bringup.emulated_rig',
                'experiment': 'pneu_experiment.node'}
# What the launch file sets on purpose, unlike the node's own default: the deterministic clock
# (the plant alone defaults to its realtime clock), and SCHED_FIFO where permitted.
DIFFERENT_DEFAULTS = {(executable, name): value
                      for executable in ('plant', 'controller', 'emulated_rig')
                      for name, value in (('clock_mode', 'lockstep'), ('realtime_priority', 10))}
# docker/compose.yaml runs a node a container: the launch file's graph with composed:=false.
COMPOSE_VALUES = launch.argument_values(GRAPH, {'composed': 'false'})


def source_share(package: str) -> str:
    """$(find-pkg-share P) in the source tree: setup.py installs P's config/ to share/P/config/."""
    return str(SRC / package)


def container_share(package: str) -> str:
    """$(find-pkg-share P) in the container (docker/Dockerfile builds into /ws/install)."""
    return f'/ws/install/{package}/share/{package}'


def node_params(executable: str, find_share=source_share) -> dict:
    """{name: value} the launch file sets on a node (its defaults substituted)."""
    return {name: launch.resolve(value, DEFAULTS, find_share)
            for name, value in GRAPH.node(executable).params.items()}


def program_params(executable: str) -> dict:
    """{name: Param} the node declares (its NodeProgram's table; a process of several nodes:
    those of all of them)."""
    program = __import__(NODE_MODULES[executable], fromlist=['PROGRAM']).PROGRAM
    tables = program.nodes.values() if program.nodes else [program.params]
    return {param.name: param for table in tables for param in table}


def started(values: dict) -> list:
    """The executables the launch file starts with these argument values."""
    return [n.executable for n in GRAPH.nodes if launch.runs(n, values, source_share)]


def test_every_var_is_a_declared_arg():
    used = set(re.findall(r'\$\(var (\w+)\)', LAUNCH.read_text()))
    assert used and used <= set(GRAPH.args), f'undeclared: {used - set(GRAPH.args)}'
    unused = set(GRAPH.args) - used
    assert not unused, f'args that nothing uses: {unused}'


def test_every_arg_has_a_default_and_a_description():
    for arg in GRAPH.args.values():
        assert arg.default is not None and arg.description, arg


def test_the_trial_duration_is_the_one_of_the_design_module():
    # The launch file cannot import it, so it writes the value again: this keeps them one.
    assert float(DEFAULTS['duration']) == DEFAULT_DURATION
    assert program_params('experiment')['duration'].default == DEFAULT_DURATION


def test_the_graph_is_the_nodes_of_declared_executables():
    declared = console_scripts()
    pairs = {(node.package, node.executable) for node in GRAPH.nodes}
    assert pairs == {('pneu_plant', 'plant'), ('pneu_fuzzy_controller', 'controller'),
                     ('pneu_bringup', 'emulated_rig'), ('pneu_experiment', 'experiment')}
    assert pairs <= declared
    for node in GRAPH.nodes:
        # the names the experiment looks for; the composed process names its two nodes itself
        assert node.name == (None if node.executable == 'emulated_rig' else node.executable)


def test_the_experiment_ends_the_launch():
    assert GRAPH.node('experiment').on_exit == 'shutdown'
    assert all(GRAPH.node(e).on_exit is None for e in ('plant', 'controller', 'emulated_rig'))


@pytest.mark.parametrize('given, expected', [
    pytest.param({}, ['emulated_rig', 'experiment'], id='emulator-composed'),
    pytest.param({'composed': 'false'}, ['plant', 'controller', 'experiment'],
                 id='emulator-two-processes'),
    pytest.param({'rig': 'physical'}, ['controller', 'experiment'], id='physical'),
    pytest.param({'rig': 'physical', 'composed': 'false'}, ['controller', 'experiment'],
                 id='physical-composed-false'),
])
def test_the_plant_runs_only_for_the_emulator(given, expected):
    assert started(launch.argument_values(GRAPH, given)) == expected
    assert DEFAULTS['rig'] == 'emulator' and DEFAULTS['composed'] == 'true'
    assert given.get('rig', 'emulator') in program_params('experiment')['rig'].choices


def test_the_composed_process_gets_what_the_two_nodes_get():
    """One home per setting: emulated_rig's parameters and files are the plant's and the
    controller's, as the two-process graph gives them."""
    composed = GRAPH.node('emulated_rig')
    assert composed.params == {**GRAPH.node('plant').params, **GRAPH.node('controller').params}
    assert composed.params_files == GRAPH.node('plant').params_files + \
        GRAPH.node('controller').params_files
    assert '-r' not in launch.ros_args(composed, DEFAULTS, source_share)  # no __node remap


@pytest.mark.parametrize('executable', sorted(NODE_MODULES))
def test_every_param_is_one_the_node_declares_with_a_value_it_accepts(executable):
    declared = program_params(executable)
    for name, value in node_params(executable).items():
        assert name in declared, f'{executable} has no parameter {name}'
        param = declared[name]
        expected = DIFFERENT_DEFAULTS.get((executable, name), param.default)
        if param.choices:
            assert value in param.choices, (executable, name, value)
        if isinstance(param.default, bool):
            assert value == str(expected).lower(), (executable, name, value)
        elif isinstance(param.default, float):
            assert float(value) == expected, (executable, name, value)
        elif isinstance(param.default, int):
            assert int(value) == expected, (executable, name, value)
        elif name != 'fis_file':  # the node's '' means the very file the launch names
            assert value == expected, (executable, name, value)


def test_every_file_exists_and_is_installed():
    files = {launch.resolve(f, DEFAULTS, source_share)
             for node in GRAPH.nodes for f in node.params_files}
    files |= {value for node in GRAPH.nodes
              for value in node_params(node.executable).values() if value.startswith(str(SRC))}
    assert len(files) == 2
    for file in map(Path, files):
        assert file.is_file(), file
        package = file.relative_to(SRC).parts[0]
        assert file in installed_files(package).values(), f'{file}: not in setup.py data_files'


def test_the_launch_file_is_installed_where_ros2_launch_finds_it():
    assert installed_files('pneu_bringup').get('share/pneu_bringup/launch/rig.launch.xml') \
        == LAUNCH
    assert 'CMD ["ros2", "launch", "pneu_bringup", "rig.launch.xml"' in DOCKERFILE


COMPOSE = yaml.safe_load((DOCKER / 'compose.yaml').read_text())['services']


def compose_command(executable: str) -> tuple:
    """(package, {param: value}, [params files]) of the compose service running `executable`."""
    command = COMPOSE[executable]['command']
    assert command[:2] == ['ros2', 'run'] and command[3] == executable, command
    params, files = {}, []
    for flag, value in zip(command, command[1:], strict=False):
        if flag == '-p':
            name, _, setting = value.partition(':=')
            params[name] = setting
        elif flag == '--params-file':
            files.append(value)
    return command[2], params, files


def test_compose_runs_the_nodes_of_the_launch_file():
    assert set(COMPOSE) == set(started(COMPOSE_VALUES))


@pytest.mark.parametrize('executable', sorted(set(NODE_MODULES) - {'emulated_rig'}))
def test_compose_starts_the_nodes_as_the_launch_file_does(executable):
    package, params, files = compose_command(executable)
    node = GRAPH.node(executable)
    assert package == node.package
    launch_params = node_params(executable, container_share)
    if executable == 'experiment':
        assert params.pop('results_dir') == '/results'  # the container's volume
        launch_params.pop('results_dir')
    assert params == launch_params
    assert files == [launch.resolve(f, DEFAULTS, container_share) for f in node.params_files]
