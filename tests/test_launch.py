"""src/pneu_bringup/launch/rig.launch.xml, read with xml.etree (ros2 launch is not on PyPI, so
the host cannot run it): every node is a declared executable, every parameter one the node has
with a value it accepts, every file it names exists and is installed, every $(var) is an <arg>;
and docker/compose.yaml starts the same nodes with the same parameters."""

import re
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import pytest
import yaml
from test_packaging import DOCKER, DOCKERFILE, SRC, console_scripts, installed_files

LAUNCH = SRC / 'pneu_bringup' / 'launch' / 'rig.launch.xml'
ROOT_ELEMENT = ElementTree.parse(LAUNCH).getroot()
ARGS = {arg.get('name'): arg.get('default') for arg in ROOT_ELEMENT.iter('arg')}
NODES = {node.get('exec'): node for node in ROOT_ELEMENT.iter('node')}
NODE_MODULES = {'plant': 'pneu_plant.plant_node',
                'controller': 'pneu_fuzzy_controller.controller_node',
                'experiment': 'pneu_experiment.experiment_node'}
# Launch defaults that differ from the node's own, on purpose: the graph runs in lockstep, as
# `make run` does (the plant alone defaults to its realtime clock).
# What the launch file sets on purpose (the deterministic clock; SCHED_FIFO where permitted).
DIFFERENT_DEFAULTS = {('plant', 'clock_mode'): 'lockstep', ('plant', 'realtime_priority'): 10,
                      ('controller', 'realtime_priority'): 10}


def resolve(text: str, install_prefix=None) -> str:
    """Substitute $(var) with the args' defaults, $(find-pkg-share P) with the source folder of P
    (or P's share folder under install_prefix)."""
    for _ in range(5):  # defaults may hold substitutions themselves
        text = re.sub(r'\$\(var (\w+)\)', lambda m: ARGS[m.group(1)], text)
    if install_prefix is None:
        return re.sub(r'\$\(find-pkg-share (\w+)\)', lambda m: str(SRC / m.group(1)), text)
    return re.sub(r'\$\(find-pkg-share (\w+)\)',
                  lambda m: f'{install_prefix}/{m.group(1)}/share/{m.group(1)}', text)


def node_params(executable: str) -> dict:
    """{name: value} the launch file sets on a node (its defaults substituted)."""
    return {param.get('name'): resolve(param.get('value'))
            for param in NODES[executable].iter('param') if param.get('name')}


def program_params(executable: str) -> dict:
    """{name: Param} the node declares (its NodeProgram's table)."""
    module = __import__(NODE_MODULES[executable], fromlist=['PROGRAM'])
    return {param.name: param for param in module.PROGRAM.params}


def test_every_var_is_a_declared_arg():
    used = set(re.findall(r'\$\(var (\w+)\)', LAUNCH.read_text()))
    assert used and used <= set(ARGS), f'undeclared: {used - set(ARGS)}'
    unused = set(ARGS) - used
    assert not unused, f'args that nothing uses: {unused}'


def test_every_arg_has_a_default_and_a_description():
    for arg in ROOT_ELEMENT.iter('arg'):
        assert arg.get('default') is not None and arg.get('description'), arg.attrib


def test_the_graph_is_the_three_nodes_of_declared_executables():
    declared = console_scripts()
    pairs = {(node.get('pkg'), node.get('exec')) for node in NODES.values()}
    assert pairs == {('pneu_plant', 'plant'), ('pneu_fuzzy_controller', 'controller'),
                     ('pneu_experiment', 'experiment')}
    assert pairs <= declared
    for executable, node in NODES.items():
        assert node.get('name') == executable  # the names the experiment looks for


def test_the_experiment_ends_the_launch():
    assert NODES['experiment'].get('on_exit') == 'shutdown'
    assert all(NODES[e].get('on_exit') is None for e in ('plant', 'controller'))


def test_the_plant_runs_only_for_the_emulator():
    condition = NODES['plant'].get('if')
    assert condition == "$(eval '\\'$(var rig)\\' == \\'emulator\\'')"
    assert ARGS['rig'] == 'emulator'
    assert 'physical' in program_params('experiment')['rig'].choices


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
    files = [resolve(p.get('from')) for p in ROOT_ELEMENT.iter('param') if p.get('from')]
    files += [resolve(p.get('value')) for p in ROOT_ELEMENT.iter('param')
              if '$(find-pkg-share' in resolve_vars_only(p.get('value') or '')]
    assert len(files) == 2
    for file in map(Path, files):
        assert file.is_file(), file
        package = file.relative_to(SRC).parts[0]
        assert file in installed_files(package).values(), f'{file}: not in setup.py data_files'


def resolve_vars_only(text: str) -> str:
    return re.sub(r'\$\(var (\w+)\)', lambda m: ARGS[m.group(1)], text)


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


@pytest.mark.parametrize('executable', sorted(NODE_MODULES))
def test_compose_starts_the_nodes_as_the_launch_file_does(executable):
    package, params, files = compose_command(executable)
    assert package == NODES[executable].get('pkg')
    launch_params = {name: resolve(resolve_vars_only(NODES[executable].find(
        f"param[@name='{name}']").get('value')), install_prefix='/ws/install')
        for name in node_params(executable)}
    if executable == 'experiment':
        assert params.pop('results_dir') == '/results'  # the container's volume
        launch_params.pop('results_dir')
    assert params == launch_params
    launch_files = [resolve(p.get('from'), install_prefix='/ws/install')
                    for p in NODES[executable].iter('param') if p.get('from')]
    assert files == launch_files
