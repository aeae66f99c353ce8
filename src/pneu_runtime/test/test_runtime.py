"""Stopping on signals (the flag handlers of ``init`` and the interrupting block) and the
start-up checks: parameter values typed as rcl types them, bad values, names and params files
rejected in one line naming the parameter or the file."""

import math
import os
import signal
import time

import pytest

from pneu_runtime import program
from pneu_runtime.params import (
    Param,
    StartupError,
    check_startup,
    declare,
    parameter_value,
    section_matches,
)
from pneu_runtime.program import stop_signals_interrupt


@pytest.fixture()
def stop_flag_cleared():
    """The stop the test requests is cleared after it: the tests after it run in this same
    process (otherwise every later loop would stop at once, as a signalled node does)."""
    yield
    program._stop.clear()


@pytest.mark.parametrize('stop_signal', [signal.SIGINT, signal.SIGTERM], ids=['INT', 'TERM'])
def test_a_stop_signal_interrupts_long_work_at_once(stop_signal, stop_flag_cleared):
    before = signal.getsignal(stop_signal)
    start = time.monotonic()
    with pytest.raises(KeyboardInterrupt), stop_signals_interrupt():
        os.kill(os.getpid(), stop_signal)
        time.sleep(10.0)  # the "analysis": must not run to its end
    assert time.monotonic() - start < 5.0
    assert signal.getsignal(stop_signal) is before


# -- start-up checks -------------------------------------------------------------------------------

# How rcl types `-p x:=TEXT` (measured with rclpy 7.1.5): YAML, but what strtod reads whole is
# a double, so 1e-2, nan and inf are numbers, not the strings YAML 1.1 makes of them.
@pytest.mark.parametrize('text, value', [
    ('1e-2', 0.01), ('1.5e3', 1500.0), ('2.', 2.0), ('-1.0', -1.0), ('1', 1), ('0x10', 16),
    ('.inf', math.inf), ('inf', math.inf), ('-.inf', -math.inf), ('yes', True), ('True', True),
    ("'1.0'", '1.0'), ('abc', 'abc'), ('[1, 2]', [1, 2]), ('', ''),
], ids=lambda x: repr(x))
def test_parameter_values_are_typed_as_rcl_types_them(text, value):
    typed = parameter_value(text)
    assert typed == value and type(typed) is type(value)


@pytest.mark.parametrize('text', ['.nan', 'nan', 'NaN', '.NaN'])
def test_every_spelling_of_nan_is_a_double(text):
    assert math.isnan(parameter_value(text))


PARAMS = [Param('bore', 0.025, 'Bore', 0.001, 0.5, unit='m'),
          Param('substeps', 20, 'Substeps', 1, 1000),
          Param('clock_mode', 'realtime', 'Mode', choices=('realtime', 'lockstep'))]


@pytest.mark.parametrize('args, words', [
    pytest.param(['-p', 'bore:=-1.0'], "-p bore = -1.0 m is outside the allowed range "
                 "[0.001, 0.5] m", id='out-of-range'),
    pytest.param(['-p', 'bore:=.nan'], 'bore = nan is not finite', id='yaml-nan'),
    pytest.param(['-p', 'bore:=nan'], 'bore = nan is not finite', id='plain-nan'),
    pytest.param(['-p', 'bore:=inf'], 'bore = inf is not finite', id='inf'),
    pytest.param(['-p', 'bore:=wide'], "bore = 'wide' must be a number", id='string'),
    pytest.param(['-p', 'bore:=1'], 'write 1.0', id='integer-for-float'),
    pytest.param(['-p', 'substeps:=2.5'], 'substeps = 2.5 must be a whole number', id='float'),
    pytest.param(['-p', 'clock_mode:=fast'], 'must be one of', id='choice'),
    pytest.param(['-p', 'boer:=0.05'], "'boer' is not a parameter of plant; did you mean "
                 "'bore'?", id='misspelt'),
    pytest.param(['-p', 'use_sim_time:=1.0'], 'use_sim_time = 1.0 must be true or false',
                 id='builtin-typed'),
    pytest.param(['-r', '__node:=rig_plant', '-p', 'rig_plant:bore:=0.0'],
                 'bore = 0.0 m is outside', id='remapped-node-prefix'),
])
def test_bad_start_up_parameters_are_named_with_the_allowed_values(args, words):
    with pytest.raises(StartupError) as error:
        check_startup(PARAMS, 'plant', ['--ros-args', *args])
    assert words in str(error.value)


@pytest.mark.parametrize('args', [
    pytest.param(['-p', 'bore:=1e-2'], id='exponent'),
    pytest.param(['-p', 'use_sim_time:=true'], id='builtin'),
    pytest.param(['-p', 'qos_overrides./x.publisher.depth:=5'], id='qos-override'),
    pytest.param(['-p', 'controller:bore:=-1.0'], id='another-node'),
    pytest.param(['-r', '__node:=rig_plant', '-p', 'plant:bore:=-1.0'], id='before-remap'),
    pytest.param(['-r', 'piston/joint_states:=/x', '-p', 'substeps:=5'], id='remap-topic'),
])
def test_good_start_up_parameters_pass(args):
    check_startup(PARAMS, 'plant', ['--ros-args', *args])


@pytest.mark.parametrize('text, words', [
    pytest.param('plant:\n  ros__parameters:\n    boer: 0.05\n', "did you mean 'bore'",
                 id='misspelt'),
    pytest.param('/**:\n  ros__parameters:\n    bore: .nan\n', 'bore = nan is not finite',
                 id='nan'),
    pytest.param('/**/plant:\n  ros__parameters:\n    bore: 2.0e+0\n', 'outside',
                 id='wildcard'),
    pytest.param('plant:\n  ros__parameters:\n    bore: [1\n', 'not a readable YAML file',
                 id='broken'),
    pytest.param('plant:\n  bore: 0.05\n', 'no ros__parameters', id='no-ros-parameters'),
    pytest.param('plant:\n  ros__parameters:\n    valve:\n      bore: 0.05\n',
                 "'valve.bore' is not a parameter", id='nested'),
])
def test_bad_params_files_are_named(tmp_path, text, words):
    path = tmp_path / 'rig.yaml'
    path.write_text(text)
    with pytest.raises(StartupError) as error:
        check_startup(PARAMS, 'plant', ['--ros-args', '--params-file', str(path)])
    message = str(error.value)
    assert words in message and str(path) in message and '\n' not in message


def test_a_missing_params_file_is_named(tmp_path):
    missing = tmp_path / 'missing.yaml'
    with pytest.raises(StartupError, match='no such file'):
        check_startup(PARAMS, 'plant', ['--ros-args', '--params-file', str(missing)])


def test_a_params_file_for_another_node_is_ignored(tmp_path):
    path = tmp_path / 'rig.yaml'
    path.write_text('controller:\n  ros__parameters:\n    error_gain: 50.0\n')
    check_startup(PARAMS, 'plant', ['--ros-args', '--params-file', str(path)])


@pytest.mark.parametrize('section, namespace, matches', [
    ('/**', '/', True), ('plant', '/', True), ('/plant', '/', True), ('/*', '/', True),
    ('/rig/plant', '/', False), ('/rig/plant', '/rig', True), ('/**/plant', '/rig/left', True),
    ('/*/plant', '/rig', True), ('/*/plant', '/', False), ('controller', '/', False),
])
def test_params_file_sections_match_as_rcl_matches_them(section, namespace, matches):
    assert section_matches(section, 'plant', namespace) is matches


def test_a_namespace_remap_selects_its_section(tmp_path):
    path = tmp_path / 'rig.yaml'
    path.write_text('/left/plant:\n  ros__parameters:\n    bore: 0.0\n')
    check_startup(PARAMS, 'plant', ['--ros-args', '--params-file', str(path)])
    with pytest.raises(StartupError, match='bore = 0.0 m is outside'):
        check_startup(PARAMS, 'plant', ['--ros-args', '-r', '__ns:=/left',
                                                '--params-file', str(path)])


def test_an_override_rclpy_refuses_becomes_a_one_line_startup_error():
    """The last line of defence, for an override check_startup could not foresee: rclpy's own
    InvalidParameterValueException from the descriptor's range."""
    import rclpy
    from rclpy.parameter import Parameter

    rclpy.init()
    try:
        node = rclpy.create_node('plant', parameter_overrides=[Parameter('bore', value=-1.0)])
        with pytest.raises(StartupError) as error:
            declare(node, PARAMS)
        message = str(error.value)
        assert message.startswith('bore: ') and '-1.0' in message
        assert message.endswith('allowed: [0.001, 0.5] m') and '\n' not in message
        node.destroy_node()
    finally:
        rclpy.shutdown()
