"""Start-up of every executable, as ``ros2 run`` starts it (issue #12): ``--help`` and ``-h``
print usage, the parameters with units and ranges, and examples, then exit 0 without starting a
node or writing anything; bad parameters, values and files give one line naming the parameter,
the value and what is allowed (or the file) and exit status 2, never a traceback."""

import re
import subprocess

import pytest

pytestmark = pytest.mark.graph

NODE_PROGRAMS = [('pneu_plant', 'plant'), ('pneu_fuzzy_controller', 'controller'),
                 ('pneu_experiment', 'experiment'), ('pneu_contract', 'check_driver')]
COMMAND_LINE_TOOLS = [('pneu_analysis', 'analyze'), ('pneu_offline', 'batch'),
                      ('pneu_offline', 'calibrate')]
RANGE = re.compile(r'\[-?[\d.e+-]+, -?[\d.e+-]+\]')  # e.g. [0.001, 0.5]


def ros2_run(package, executable, *args, cwd, timeout=60):
    return subprocess.run(['ros2', 'run', package, executable, *args], capture_output=True,
                          text=True, cwd=cwd, timeout=timeout)


def assert_help_only(result, cwd):
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith('usage:'), result.stdout[:200]
    assert '[INFO]' not in result.stdout + result.stderr  # no node started (nothing logged)
    assert 'Traceback' not in result.stderr
    assert not list(cwd.iterdir())  # nothing written (no results/)


@pytest.mark.parametrize('flag', ['--help', '-h'])
@pytest.mark.parametrize('package, executable', NODE_PROGRAMS,
                         ids=[e for _, e in NODE_PROGRAMS])
def test_node_help_lists_parameters_with_units_ranges_and_examples(package, executable, flag,
                                                                   tmp_path):
    result = ros2_run(package, executable, flag, cwd=tmp_path)
    assert_help_only(result, tmp_path)
    text = result.stdout
    assert 'parameters:' in text and '\nexamples:\n' in text
    assert f'ros2 run {package} {executable}' in text.split('examples:')[1]
    assert RANGE.search(text) and re.search(r'\[(m|s|V|kg|Pa)\]', text)


@pytest.mark.parametrize('flag', ['--help', '-h'])
@pytest.mark.parametrize('package, executable', [
    pytest.param(*COMMAND_LINE_TOOLS[0], id='analyze'),
    pytest.param(*COMMAND_LINE_TOOLS[1], id='batch'),
    pytest.param(*COMMAND_LINE_TOOLS[2], id='calibrate'),
])
def test_command_line_tool_help_has_options_and_examples(package, executable, flag, tmp_path):
    result = ros2_run(package, executable, flag, cwd=tmp_path)
    assert_help_only(result, tmp_path)
    assert '--out' in result.stdout
    assert 'examples:' in result.stdout.lower()


def one_line_error(result):
    """The error line of a failed start (rcl's own log line about its arguments aside)."""
    lines = [line for line in result.stderr.splitlines()
             if line.strip() and '[rcl]: Failed to parse global arguments' not in line]
    assert result.returncode == 2, result.stdout + result.stderr
    assert 'Traceback' not in result.stderr
    assert len(lines) == 1, result.stderr
    return lines[0]


@pytest.mark.parametrize('args, words', [
    pytest.param(['-p', 'bore:=-1.0'], ['bore', '-1.0', '[0.001, 0.5] m'], id='out-of-range'),
    pytest.param(['-p', 'bore:=.nan'], ['bore', 'nan', 'not finite', '[0.001, 0.5] m'],
                 id='yaml-nan'),
    pytest.param(['-p', 'bore:=nan'], ['bore', 'nan', 'not finite'], id='plain-nan'),
    pytest.param(['-p', 'bore:=.inf'], ['bore', 'inf', 'not finite'], id='inf'),
    pytest.param(['-p', 'bore:=wide'], ['bore', "'wide'", 'must be a number'], id='string'),
    pytest.param(['-p', 'substeps:=2.5'], ['substeps', '2.5', 'whole number'], id='float-int'),
    pytest.param(['-p', 'boer:=0.05'], ["'boer'", "did you mean 'bore'"], id='misspelt'),
    pytest.param(['-p', 'valve_centre_voltage:=6.0'],
                 ['valve_min_voltage < valve_centre_voltage < valve_max_voltage', '6.0'],
                 id='inconsistent-valve'),
    pytest.param(['--params-file', '/no/such/params.yaml'], ['/no/such/params.yaml',
                                                            'no such file'], id='missing-file'),
    pytest.param(['--log-level', 'bogus'], ['log level', 'bogus'], id='rcl-argument'),
])
def test_plant_start_up_errors_are_one_line(args, words, tmp_path):
    line = one_line_error(ros2_run('pneu_plant', 'plant', '--ros-args', *args, cwd=tmp_path))
    assert line.startswith('plant: ')
    for word in words:
        assert word in line


@pytest.mark.parametrize('text, words', [
    pytest.param('plant:\n  ros__parameters:\n    boer: 0.05\n', ["'boer'", "did you mean 'bore'"],
                 id='misspelt-key'),
    pytest.param('/**:\n  ros__parameters:\n    bore: .nan\n', ['bore', 'not finite'],
                 id='nan'),
    pytest.param('"/*":\n  ros__parameters:\n    bore: -1.0\n', ['bore', '-1.0', '[0.001, 0.5]'],
                 id='wildcard-section'),
    pytest.param('plant:\n  ros__parameters:\n    bore: [1\n', ['not a readable YAML file'],
                 id='broken-yaml'),
])
def test_a_bad_params_file_is_named_in_one_line(text, words, tmp_path):
    path = tmp_path / 'rig.yaml'
    path.write_text(text)
    line = one_line_error(ros2_run('pneu_plant', 'plant', '--ros-args', '--params-file',
                                   str(path), cwd=tmp_path))
    assert str(path) in line
    for word in words:
        assert word in line


@pytest.mark.parametrize('package, executable, args, words', [
    pytest.param('pneu_fuzzy_controller', 'controller', ['-p', 'fis_file:=/missing.fis'],
                 ['fis_file', "'/missing.fis'", 'No such file'], id='controller-fis-file'),
    pytest.param('pneu_fuzzy_controller', 'controller', ['-p', 'error_gain:=-1.0'],
                 ['error_gain', '-1.0', 'allowed range'], id='controller-gain'),
    pytest.param('pneu_contract', 'check_driver', ['-p', 'probe_opening:=2.0'],
                 ['probe_opening', '2.0', '[0.005, 0.5]'], id='check-driver-opening'),
    pytest.param('pneu_experiment', 'experiment', ['-p', 'duration:=.inf'],
                 ['duration', 'inf', 'not finite'], id='experiment-duration'),
])
def test_other_nodes_start_up_errors_are_one_line(package, executable, args, words, tmp_path):
    line = one_line_error(ros2_run(package, executable, '--ros-args', *args, cwd=tmp_path))
    for word in words:
        assert word in line
    assert not list(tmp_path.iterdir())
