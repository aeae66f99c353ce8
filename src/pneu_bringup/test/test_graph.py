"""pneu_bringup.graph: the launch file read without ros2 launch (its substitutions, conditions
and the commands of its nodes); the whole check against the packages and the container is
tests/test_launch.py."""

from pathlib import Path

import pytest

from pneu_bringup import graph as launch

LAUNCH = Path(__file__).resolve().parent.parent / 'launch' / 'rig.launch.xml'
SMALL = """<launch>
  <arg name="mode" default="a" description="the mode"/>
  <arg name="file" default="$(find-pkg-share pkg)/x.yaml" description="a file"/>
  <arg name="path" default="$(var file)" description="a default naming another"/>
  <node pkg="pkg" exec="first" name="one" if="$(eval '\\'$(var mode)\\' == \\'a\\'')">
    <param from="$(var path)"/>
    <param name="mode" value="$(var mode)"/>
    <param name="mode" value="last"/>
  </node>
  <node pkg="pkg" exec="second" name="two" on_exit="shutdown"/>
</launch>
"""


def share(package):
    return f'/share/{package}'


@pytest.fixture()
def small(tmp_path):
    path = tmp_path / 'small.launch.xml'
    path.write_text(SMALL)
    return launch.read(path)


def test_the_launch_file_starts_plant_controller_and_experiment():
    nodes = launch.read(LAUNCH).nodes
    assert [(n.package, n.executable) for n in nodes] == [
        ('pneu_bringup', 'emulated_rig'), ('pneu_plant', 'plant'),
        ('pneu_fuzzy_controller', 'controller'), ('pneu_experiment', 'experiment')]


def test_a_node_without_a_name_gets_no_node_remap(tmp_path):
    path = tmp_path / 'unnamed.launch.xml'
    path.write_text('<launch><node pkg="pkg" exec="both"><param name="a" value="1"/></node>'
                    '</launch>')
    graph = launch.read(path)
    assert graph.node('both').name is None
    assert launch.ros_args(graph.node('both'), {}, share) == ['-p', 'a:=1']


def test_a_node_gets_its_name_files_and_parameters(small):
    values = launch.argument_values(small, {})
    assert launch.ros_args(small.node('first'), values, share) == [
        '-r', '__node:=one', '--params-file', '/share/pkg/x.yaml', '-p', 'mode:=last']
    assert launch.ros_args(small.node('second'), values, share) == ['-r', '__node:=two']
    assert small.node('second').on_exit == 'shutdown'


@pytest.mark.parametrize('given, runs', [
    pytest.param({}, True, id='default'), pytest.param({'mode': 'a'}, True, id='equal'),
    pytest.param({'mode': 'b'}, False, id='other'),
])
def test_the_condition_decides_whether_a_node_runs(small, given, runs):
    values = launch.argument_values(small, given)
    assert launch.runs(small.node('first'), values, share) is runs
    assert launch.runs(small.node('second'), values, share) is True  # no condition


def test_an_unknown_argument_names_the_known_ones(small):
    with pytest.raises(ValueError, match=r"'mdoe' is not one of .*: mode, file, path"):
        launch.argument_values(small, {'mdoe': 'a'})


@pytest.mark.parametrize('expression, value', [
    pytest.param("'a' == 'a'", True, id='equal'),
    pytest.param("'a' != 'a'", False, id='not-equal'),
    pytest.param("'a' == 'a' and not 'b' == 'c'", True, id='and-not'),
    pytest.param("'a' == 'b' or 'c' == 'c'", True, id='or'),
])
def test_eval_compares_strings(expression, value):
    escaped = expression.replace("'", "\\'")
    assert launch.resolve(f"$(eval '{escaped}')", {}, share) == str(value)


@pytest.mark.parametrize('text', [
    pytest.param("$(eval '__import__(\\'os\\')')", id='a-call'),
    pytest.param("$(eval '1 + 1')", id='arithmetic'),
    pytest.param('$(env HOME)', id='env'),
])
def test_what_the_reader_does_not_know_is_an_error(text):
    with pytest.raises(ValueError):
        launch.resolve(text, {}, share)


@pytest.mark.parametrize('value, accepted', [
    pytest.param('true', True, id='true'), pytest.param('false', True, id='false'),
    pytest.param('True', False, id='capital'), pytest.param('1', False, id='one'),
])
def test_an_argument_with_choices_takes_only_those(tmp_path, value, accepted):
    path = tmp_path / 'choices.launch.xml'
    path.write_text('<launch><arg name="flag" default="true" description="a flag">'
                    '<choice value="true"/><choice value="false"/></arg></launch>')
    graph = launch.read(path)
    assert graph.args['flag'].choices == ('true', 'false')
    if accepted:
        assert launch.argument_values(graph, {'flag': value})['flag'] == value
    else:
        with pytest.raises(ValueError, match=f"flag = '{value}' is not one of true, false"):
            launch.argument_values(graph, {'flag': value})
