"""Stopping on signals (the flag handlers of ``init`` and the interrupting block) and the
start-up checks: parameter values typed as rcl types them, bad values, names and params files
rejected in one line naming the parameter or the file, for one node or for a process of several
(``check_startup_nodes``, the help of such a ``NodeProgram``)."""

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
    check_startup_nodes,
    declare,
    parameter_value,
    section_matches,
)
from pneu_runtime.program import NodeProgram, stop_signals_interrupt
from pneu_runtime.status import ExitStatus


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


# -- start-up checks of a process of several nodes ---------------------------------------------

# The plant and the controller of one process (pneu_bringup emulated_rig), cut down: each has
# parameters of its own, and both have 'stroke', with different ranges (so that each owner's
# check shows).
CONTROLLER_PARAMS = [Param('error_gain', 70.0, 'Ke', 1e-6, 1e6, unit='1/m'),
                     Param('stroke', 0.2, 'Stroke', 0.001, 1.0, unit='m')]
RIG = {'plant': [*PARAMS, Param('stroke', 0.2, 'Stroke', 0.001, 5.0, unit='m')],
       'controller': CONTROLLER_PARAMS}


def _check_rig(tmp_path, args, text=None):
    """check_startup_nodes of RIG for ``--ros-args *args`` (and a params file holding ``text``,
    if given: where ``args`` says ``FILE``, else after them)."""
    path = tmp_path / 'rig.yaml'
    if text is not None:
        path.write_text(text)
        args = list(args) if 'FILE' in args else [*args, 'FILE']
    argv = [part for arg in args
            for part in (['--params-file', str(path)] if arg == 'FILE' else [arg])]
    check_startup_nodes(RIG, ['--ros-args', *argv])


@pytest.mark.parametrize('args, text', [
    pytest.param(['-p', 'bore:=0.05'], None, id='plain-p-one-owner'),
    pytest.param(['-p', 'error_gain:=50.0'], None, id='plain-p-other-owner'),
    pytest.param(['-p', 'stroke:=0.5'], None, id='plain-p-both-owners'),
    pytest.param(['-p', 'plant:bore:=0.05', '-p', 'controller:error_gain:=50.0'], None,
                 id='prefixed-p-own'),
    pytest.param(['-p', 'experiment:bore:=-1.0'], None, id='prefixed-p-node-elsewhere'),
    pytest.param(['-p', 'plant:stroke:=4.0'], None, id='prefixed-p-plant-range-only'),
    pytest.param([], '/**:\n  ros__parameters:\n    bore: 0.05\n    error_gain: 50.0\n',
                 id='file-all-nodes-one-owner-each'),
    pytest.param([], 'plant:\n  ros__parameters:\n    bore: 0.05\ncontroller:\n'
                 '  ros__parameters:\n    error_gain: 50.0\n', id='file-node-sections'),
    pytest.param([], 'experiment:\n  ros__parameters:\n    bore: -1.0\n',
                 id='file-node-elsewhere'),
    # rcl gives the controller the later, prefixed 0.5 (measured, rclpy 7.1.5: of two -p for a
    # node the later wins), the plant 2.0: both in range.
    pytest.param(['-p', 'stroke:=2.0', '-p', 'controller:stroke:=0.5'], None,
                 id='plain-p-overridden-later-for-one-node'),
    # rcl's sections in the order first named, each node applying those that match it in that
    # order (measured with rclpy 7.1.5's overrides): the controller gets the file's 0.1 in both.
    pytest.param(['-p', 'controller:stroke:=3.0', 'FILE'],
                 '/**:\n  ros__parameters:\n    stroke: 0.1\n',
                 id='prefixed-p-then-file-all-nodes'),
    pytest.param(['-p', 'controller:stroke:=3.0', 'FILE'],
                 'controller:\n  ros__parameters:\n    stroke: 0.1\n',
                 id='prefixed-p-then-file-same-section'),
    pytest.param(['-r', 'plant:__node:=rig_plant', '-p', 'rig_plant:bore:=0.05'], None,
                 id='remap-of-one-node'),
])
def test_settings_of_a_process_of_several_nodes_pass(tmp_path, args, text):
    """A setting passes when one node it reaches has it with an allowed value."""
    _check_rig(tmp_path, args, text)


@pytest.mark.parametrize('args, text, words', [
    pytest.param(['-p', 'boer:=0.05'], None, "-p 'boer' is not a parameter of plant or "
                 "controller; did you mean 'bore'?", id='plain-p-unknown-to-all'),
    pytest.param(['-p', 'controller:bore:=0.05'], None,
                 "-p 'bore' is not a parameter of controller (see --help)",
                 id='prefixed-p-other-nodes-name'),
    pytest.param([], 'controller:\n  ros__parameters:\n    bore: 0.05\n',
                 "rig.yaml: 'bore' is not a parameter of controller (see --help)",
                 id='file-section-other-nodes-name'),
    pytest.param([], '/**:\n  ros__parameters:\n    boer: 0.05\n',
                 "rig.yaml: 'boer' is not a parameter of plant or controller",
                 id='file-all-nodes-unknown-to-all'),
    pytest.param(['-p', 'bore:=1.0'], None,
                 '-p bore = 1.0 m is outside the allowed range [0.001, 0.5] m',
                 id='plain-p-out-of-owners-range'),
    pytest.param(['-p', 'controller:error_gain:=0.0'], None,
                 '-p error_gain = 0.0 1/m is outside the allowed range [1e-06, 1e+06] 1/m',
                 id='prefixed-p-out-of-owners-range'),
    pytest.param([], '/**:\n  ros__parameters:\n    error_gain: -1.0\n',
                 'rig.yaml: error_gain = -1.0 1/m is outside', id='file-out-of-owners-range'),
    pytest.param(['-p', 'stroke:=2.0'], None,
                 '-p stroke = 2.0 m is outside the allowed range [0.001, 1] m',
                 id='plain-p-out-of-one-owners-range'),
    # The file's /** section first, so the later plain -p replaces its value in place; the
    # controller's own section comes after it: the controller gets 3.0 (rclpy 7.1.5).
    pytest.param(['FILE', '-p', 'controller:stroke:=3.0', '-p', 'stroke:=0.3'],
                 '/**:\n  ros__parameters:\n    stroke: 0.1\n',
                 '-p stroke = 3.0 m is outside the allowed range [0.001, 1] m',
                 id='file-then-prefixed-p-then-plain-p'),
    pytest.param(['-r', 'plant:__node:=rig_plant', '-p', 'rig_plant:bore:=1.0'], None,
                 '-p bore = 1.0 m is outside the allowed range', id='remap-of-one-node'),
    pytest.param(['-r', '__node:=x'], None,
                 "-r __node:=x: would rename all of this process's nodes (plant, controller)",
                 id='node-remap'),
    # A name the nodes get different values of: each value is checked (the plant gets 9.0 from
    # the plain -p; the controller 2.0 from the file's /** section).
    pytest.param(['-p', 'stroke:=9.0', '-p', 'controller:stroke:=0.1'], None,
                 '-p stroke = 9.0 m is outside the allowed range [0.001, 5] m',
                 id='plain-p-overridden-for-one-node'),
    pytest.param([], '/**:\n  ros__parameters:\n    stroke: 2.0\n'
                 'plant:\n  ros__parameters:\n    stroke: 0.1\n',
                 'rig.yaml: stroke = 2.0 m is outside the allowed range [0.001, 1] m',
                 id='file-all-nodes-overridden-for-one-node'),
    pytest.param(['-p', 'plant:stroke:=3.0', '-p', 'controller:stroke:=3.0'], None,
                 '-p stroke = 3.0 m is outside the allowed range [0.001, 1] m',
                 id='prefixed-p-same-value-for-each-node'),
    pytest.param(['-p', 'controller:stroke:=3.0', '-p', 'plant:stroke:=3.0'], None,
                 '-p stroke = 3.0 m is outside the allowed range [0.001, 1] m',
                 id='prefixed-p-same-value-for-each-node-controller-first'),
])
def test_bad_settings_of_a_process_of_several_nodes_are_named(tmp_path, args, text, words):
    """Unknown to every node it reaches, or outside the range of a node that has it: one line
    naming the setting (and the nodes, or the range)."""
    with pytest.raises(StartupError) as error:
        _check_rig(tmp_path, args, text)
    message = str(error.value)
    assert words in message and '\n' not in message


def test_the_help_of_a_process_of_several_nodes_lists_each_nodes_parameters():
    program = NodeProgram(executable='pkg rig', node_name='rig', summary='Two nodes.',
                          params=(), nodes=RIG)
    text = program.help()
    plant = text.index('parameters of plant (-p plant:NAME:=VALUE for it alone):')
    controller = text.index('parameters of controller (-p controller:NAME:=VALUE for it alone):')
    assert plant < controller
    for params, start, end in ((RIG['plant'], plant, controller),
                               (CONTROLLER_PARAMS, controller, len(text))):
        section = text[start:end]
        assert all(param.help_line() in section for param in params)
    assert text.count(RIG['plant'][0].help_line()) == 1  # bore: in the plant's section only


def test_a_process_of_several_nodes_refuses_a_bad_setting_before_building(capsys):
    """NodeProgram.main checks against every node: exit 2, one line, nothing built."""
    program = NodeProgram(executable='pkg rig', node_name='rig', summary='Two nodes.',
                          params=(), nodes=RIG)

    def build():
        raise AssertionError('built despite a bad setting')

    status = program.main(build, ['--ros-args', '-p', 'controller:bore:=0.05'])
    assert status == ExitStatus.USAGE
    assert capsys.readouterr().err == ("rig: -p 'bore' is not a parameter of controller "
                                       "(see --help)\n")


def test_stop_requested_asks_rclpy_ok_at_most_once_a_poll_period(monkeypatch):
    """``stop_requested`` (asked every pass of a 1 kHz loop): a signal counts at once; rclpy.ok
    (the default context and its lock) is asked at most once every POLL_PERIOD, and a shutdown
    is seen within that."""
    import threading

    calls = []
    monkeypatch.setattr(program, '_stop', threading.Event())
    monkeypatch.setattr(program, '_ok_due', 0.0)
    monkeypatch.setattr(program.rclpy, 'ok', lambda: calls.append(1) or True)
    start = time.monotonic()
    for _ in range(2000):
        assert program.stop_requested() is False
    assert len(calls) <= 1 + (time.monotonic() - start) / program.POLL_PERIOD
    monkeypatch.setattr(program.rclpy, 'ok', lambda: False)  # rclpy shut down
    time.sleep(program.POLL_PERIOD)
    assert program.stop_requested() is True
    program._stop.set()  # a signal: at once, whatever rclpy says
    monkeypatch.setattr(program.rclpy, 'ok', lambda: True)
    assert program.stop_requested() is True
