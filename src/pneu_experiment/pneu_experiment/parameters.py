"""The experiment node's parameters, described once: the node declares them, ``--help``
prints them, and start-up checks the command line against them."""

from __future__ import annotations

import dataclasses

from pneu_analysis.design import DEFAULT_DURATION, DEFAULT_SETPOINT, KINDS
from pneu_experiment.rigs import RIGS
from pneu_experiment.trial_record import LoopLimits, RecordRules
from pneu_runtime.params import Param
from pneu_runtime.program import NodeProgram
from pneu_runtime.status import ExitStatus, describe

# The run reads its parameters once, at start: every one is fixed then (read-only).
PARAMS = tuple(dataclasses.replace(param, read_only=True) for param in (
    Param('rig', 'emulator', 'The rig: the plant emulator (its lifecycle, reset and parameters '
          'are used) or a physical rig (an operator makes the settings)', choices=tuple(RIGS)),
    Param('design', 'full_factorial', f'Design kind {list(KINDS)} or a CSV file of runs in '
          'actual units (columns trial, m, Ps, d)'),
    Param('results_dir', 'results', 'Folder for trials.csv, mcap/, experiment.yaml and the '
          'analysis'),
    Param('duration', DEFAULT_DURATION, 'Time recorded per trial (driver clock)', 0.01, 600.0,
          unit='s'),
    Param('setpoint', DEFAULT_SETPOINT, 'Step target from x = 0; must lie within the stroke',
          0.0, 5.0, unit='m'),
    Param('startup_timeout', 60.0, 'Longest wait at start-up for the driver and the controller '
          'to appear and answer (a cold, loaded machine takes seconds to start a node)', 0.1,
          600.0, unit='s'),
    Param('peer_timeout', 5.0, 'Longest wait for a peer to appear, to answer a request, or to '
          'come back after it was lost', 0.1, 600.0, unit='s'),
    Param('stall_timeout', 0.5, 'In a trial, a driver silent or a controller not answering for '
          'this long fails the trial', 0.01, 60.0, unit='s'),
    Param('plant_node', 'plant', 'Emulator: name of the plant node (lifecycle, reset, '
          'parameters)'),
    Param('controller_node', 'controller', 'Name of the controller node (its reset service)'),
    Param('operator_prompt', True, 'Physical rig: after each change of the settings, wait for a '
          'call of experiment/continue'),
    Param('home_tolerance', 0.001, 'Physical rig: homing ends when the piston rests this close '
          'to x = 0', 1e-5, 0.05, unit='m'),
    Param('home_timeout', 30.0, 'Physical rig: longest time for homing', 0.1, 600.0, unit='s'),
    Param('min_answered', LoopLimits.min_answered, 'Loop limit (realtime, physical): fraction '
          'of states answered by a command', 0.0, 1.0),
    Param('max_latency_p99', LoopLimits.max_latency_p99, 'Loop limit: p99 of the answer '
          'latency', 1e-4, 10.0, unit='s'),
    Param('max_skipped', LoopLimits.max_skipped, 'Loop limit: fraction of samples missing from '
          'the state stream', 0.0, 1.0),
    Param('max_watchdog_trips', LoopLimits.max_watchdog_trips, 'Loop limit: watchdog trips of '
          'the driver in one trial', 0, 1_000_000),
    Param('rate_tolerance', RecordRules.rate_tolerance, 'Physical rig: a complete record keeps '
          'the state rate within this fraction of 1 kHz', 0.0, 1.0),
    Param('max_gap', RecordRules.max_gap, 'Physical rig: a complete record has no interval '
          'between states longer than this', 1e-3, 10.0, unit='s'),
    Param('analyze', True, 'Run the analysis into results_dir after the last trial'),
    Param('confirm', False, 'After the analysis, run the desirability optimum as one more trial '
          'and compare it with its prediction'),
))
# What the experiment's run can end with (every status it returns is listed here once).
STATUSES = (ExitStatus.OK, ExitStatus.USAGE, ExitStatus.PEER_LOST, ExitStatus.FAILED_TRIALS,
            ExitStatus.ANALYSIS_FAILED, ExitStatus.RESULTS_UNWRITABLE, ExitStatus.INTERRUPTED)
PROGRAM = NodeProgram(
    executable='pneu_experiment experiment', node_name='experiment',
    summary='Runs a design on the rig (plant and controller must be running), records every '
            'trial to MCAP, writes trials.csv and analyses it.\n'
            f'Exit status: {describe(STATUSES)}.',
    params=PARAMS, interrupted_status=ExitStatus.INTERRUPTED,
    examples=('ros2 run pneu_experiment experiment --ros-args -p results_dir:=results/run1',
              'ros2 run pneu_experiment experiment --ros-args -p design:=box_behnken '
              '-p duration:=4.0 -p results_dir:=results/bb',
              'ros2 run pneu_experiment experiment --ros-args -p rig:=physical '
              '-p results_dir:=results/lab'))
