"""The workspace itself: what colcon installed, how the executables start and stop, the
ROS-free cores and the linter. The manifests, colcon's test registration and the container's
files are checked in test_packaging.py, the launch file in test_launch.py."""

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_prefix, get_packages_with_prefixes
from graph_tools import read_until
from test_packaging import console_scripts

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ('pneu_runtime', 'pneu_contract', 'pneu_plant', 'pneu_fuzzy_controller',
            'pneu_recording', 'pneu_analysis', 'pneu_offline', 'pneu_experiment', 'pneu_bringup')
CORE_MODULES = (
    'pneu_runtime', 'pneu_runtime.status', 'pneu_runtime.resources', 'pneu_contract.contract',
    'pneu_plant.params', 'pneu_plant.kernel', 'pneu_plant.model',
    'pneu_fuzzy_controller.fis', 'pneu_fuzzy_controller.fuzzy_pd',
    'pneu_analysis.design', 'pneu_analysis.metrics', 'pneu_offline.closed_loop',
    'pneu_analysis.trials', 'pneu_analysis.stats', 'pneu_recording',
    'pneu_analysis.report', 'pneu_analysis.analyze', 'pneu_offline.batch',
    'pneu_experiment.provenance', 'pneu_experiment.trial_record', 'pneu_analysis.explain',
    'pneu_analysis.confirmation', 'pneu_offline.calibration.loading',
    'pneu_offline.calibration.replay', 'pneu_offline.calibration.search',
    'pneu_offline.calibration.fit', 'pneu_offline.calibration.report',
    'pneu_offline.calibration.cli', 'pneu_recording.writer', 'pneu_recording.reader',
    'pneu_recording.window', 'pneu_recording.qos', 'pneu_recording.schema',
    'pneu_analysis.analysis', 'pneu_analysis.desirability', 'pneu_plant.recorder_window',
    'pneu_contract.driver_checks', 'pneu_contract.graph', 'pneu_runtime.results_lock',
)
ENTRY_POINTS = sorted(console_scripts())


def test_every_issue_executable_is_declared():
    assert set(ENTRY_POINTS) == {
        ('pneu_plant', 'plant'), ('pneu_fuzzy_controller', 'controller'),
        ('pneu_experiment', 'experiment'), ('pneu_analysis', 'analyze'),
        ('pneu_offline', 'batch'), ('pneu_offline', 'calibrate'), ('pneu_offline', 'sweep'),
        ('pneu_contract', 'check_driver'), ('pneu_contract', 'driver_double'),
        ('pneu_bringup', 'emulated_rig'),  # plant and controller composed in one process
        # the old names, thin aliases for one release
        ('pneu_experiment', 'analyze'), ('pneu_experiment', 'batch'),
        ('pneu_experiment', 'calibrate'), ('pneu_experiment', 'check_driver')}


def test_ament_index_lists_the_packages():
    assert set(PACKAGES) <= set(get_packages_with_prefixes())


@pytest.mark.parametrize('package, executable', ENTRY_POINTS,
                         ids=[f'{p}-{e}' for p, e in ENTRY_POINTS])
def test_executable_is_where_ros2_run_looks(package, executable):
    path = Path(get_package_prefix(package)) / 'lib' / package / executable
    assert path.is_file() and os.access(path, os.X_OK)


@pytest.mark.parametrize('executable', ['analyze', 'batch'])
def test_command_line_tools_answer_help(executable):
    package = 'pneu_analysis' if executable == 'analyze' else 'pneu_offline'
    result = subprocess.run(['ros2', 'run', package, executable, '--help'],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0
    assert '--out' in result.stdout


@pytest.mark.parametrize('package, executable, ready, status', [
    pytest.param('pneu_plant', 'plant', 'plant up', 0, id='plant'),
    pytest.param('pneu_fuzzy_controller', 'controller', 'controller up', 0, id='controller'),
    # A stopped experiment is an interrupted run: its caller must be able to tell (130).
    pytest.param('pneu_experiment', 'experiment', 'experiment up', 130, id='experiment'),
])
@pytest.mark.parametrize('stop_signal', [signal.SIGINT, signal.SIGTERM], ids=['INT', 'TERM'])
def test_nodes_stop_cleanly_on_signals(package, executable, ready, status, stop_signal,
                                       tmp_path):
    # In an empty folder: the experiment's default results/ must not be the repository's.
    process = subprocess.Popen(['ros2', 'run', package, executable], stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True, cwd=tmp_path,
                               start_new_session=True)
    try:
        read_until(process, ready, timeout=60.0)  # up: past its imports, spinning
    except AssertionError:
        process.kill()
        raise
    process.send_signal(stop_signal)
    try:
        output, _ = process.communicate(timeout=5.0)
    except subprocess.TimeoutExpired:
        process.kill()
        pytest.fail(f'{executable} did not stop within 5 s of {stop_signal.name}')
    assert process.returncode == status, output
    assert 'Traceback' not in output


@pytest.mark.parametrize('node_module, node_class, compiled', [
    pytest.param('pneu_plant.plant_node', 'PlantNode', 'pneu_plant.kernel:tick', id='plant'),
    pytest.param('pneu_fuzzy_controller.controller_node', 'ControllerNode',
                 'pneu_fuzzy_controller.fuzzy_pd:infer_compiled', id='controller'),
])
def test_nodes_load_their_compiled_code_when_built(node_module, node_class, compiled):
    """In a fresh process, building the node loads its numba code: loading it on the first
    tick or state stalled the realtime loop by a third of a second."""
    module, function = compiled.split(':')
    script = '\n'.join([
        'import importlib, rclpy',
        f'compiled = getattr(importlib.import_module({module!r}), {function!r})',
        f'node_class = getattr(importlib.import_module({node_module!r}), {node_class!r})',
        'rclpy.init()',
        'before = len(compiled.signatures)',
        'node = node_class()',
        'print(before, len(compiled.signatures))',
        'node.destroy_node()',
        'rclpy.shutdown()'])
    result = subprocess.run([sys.executable, '-c', script], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0, result.stderr
    before, after = (int(n) for n in result.stdout.split()[-2:])
    assert before == 0 and after >= 1


def test_host_ros2_stand_in_reports_unknown_packages():
    result = subprocess.run(['ros2', 'run', 'no_such_package', 'x'], capture_output=True,
                            text=True)
    assert result.returncode == 1 and "Package 'no_such_package' not found" in result.stderr


def test_core_modules_import_no_ros():
    code = ('import sys\n' + ''.join(f'import {m}\n' for m in CORE_MODULES)
            + 'bad = sorted(m for m in sys.modules if m.split(".")[0] == "rclpy" '
              'or m.split(".")[0].endswith("_msgs") or m.split(".")[0].endswith("_srvs"))\n'
              'print(bad)\nsys.exit(1 if bad else 0)\n')
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr


def test_linter_is_clean():
    result = subprocess.run(['ruff', 'check', str(ROOT)], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout
