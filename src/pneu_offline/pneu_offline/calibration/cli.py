"""``ros2 run pneu_offline calibrate``: the command line (arguments, the run, its messages).

    calibrate --mcap DIR [DIR_OR_FILE ...] --free NAME[,NAME...] --out DIR
              [--plant-params YAML] [--factors YAML] [--bounds NAME=LOW:HIGH ...]
              [--position-noise M] [--pressure-noise PA] [--command-delay S]
              [--max-residual K]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

import pneu_offline.calibration as calibration
import pneu_recording as recording
from pneu_analysis.design import paper_factors, read_factors
from pneu_offline.calibration.fit import DIFF_STEP, LOSS, LOSS_SCALE, fit
from pneu_offline.calibration.loading import (
    check_recording,
    free_parameters,
    load_trial,
    parse_bounds,
)
from pneu_offline.calibration.replay import check_all_followed, simulate_many, trial_summary
from pneu_offline.calibration.report import write_outputs
from pneu_offline.calibration.search import search
from pneu_plant.model import PlantParams
from pneu_runtime.results_lock import FolderInUseError, refuse_if_held
from pneu_runtime.status import ExitStatus

# A 0.2 m position transducer of 0.01 % FS, a 1 MPa pressure transducer of 0.1 % FS.
DEFAULT_POSITION_NOISE = 20e-6  # [m]
DEFAULT_PRESSURE_NOISE = 1.0e3  # [Pa]
DEFAULT_MAX_RESIDUAL = 10.0  # [noise scales] per trial and signal, after the fit

EXAMPLES = """examples:
  # viscous friction and valve conductance from the recorded experiment
  ros2 run pneu_offline calibrate --mcap results/mcap \\
      --free viscous_friction,sonic_conductance --out results/calibration
  # starting from another base set, bounds of one parameter set, a physical driver's
  # 0.6 ms median loop latency
  ros2 run pneu_offline calibrate --mcap rig/mcap --plant-params my_rig.yaml \\
      --free viscous_friction,coulomb_friction --bounds coulomb_friction=1:10 \\
      --command-delay 0.0006 --out rig/calibration
  # then use the calibrated set
  ros2 run pneu_offline batch --plant-params results/calibration/calibrated.yaml
  ros2 run pneu_plant plant --ros-args --params-file results/calibration/calibrated.yaml
"""


def _positive(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f'{text!r} must be a positive number')
    return value


def _delay(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and 0.0 <= value <= 0.1):
        raise argparse.ArgumentTypeError(f'{text!r} s must be in [0, 0.1] s')
    return value


def build_parser() -> argparse.ArgumentParser:
    """The ``calibrate`` command line.

    Returns
    -------
    argparse.ArgumentParser
        ``--mcap``, ``--free``, ``--out``, ``--plant-params``, ``--factors``, ``--bounds``
        [SI], ``--position-noise`` [m], ``--pressure-noise`` [Pa], ``--command-delay`` [s]
        and ``--max-residual`` [noise scales], with their defaults and the examples.
    """
    parser = argparse.ArgumentParser(
        prog='calibrate', description=calibration.__doc__.split('\n\n')[0].replace('``', ''),
        epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--mcap', nargs='+', required=True, metavar='DIR_OR_FILE',
                        help='folder(s) of MCAP trial files (one trial each) or single files')
    parser.add_argument('--free', action='append', required=True, metavar='NAME[,NAME...]',
                        help='plant parameter(s) to fit (PlantParams names; repeat or separate '
                             'with commas)')
    parser.add_argument('--out', required=True, help='output folder')
    parser.add_argument('--plant-params', help='base parameter set, a ROS 2 parameters YAML '
                                               '(default: the rig default)')
    parser.add_argument('--factors', help='factors YAML mapping the metadata\'s factors to plant '
                                          'parameters (default: the paper\'s Table 3)')
    parser.add_argument('--bounds', action='append', metavar='NAME=LOW:HIGH',
                        help='bounds of a free parameter [SI units] (default: its allowed range, '
                             'for a positive value at most 10x either way from the base set)')
    parser.add_argument('--position-noise', type=_positive, default=DEFAULT_POSITION_NOISE,
                        metavar='M', help='noise scale of the position [m] (default: '
                                          f'{DEFAULT_POSITION_NOISE:g})')
    parser.add_argument('--pressure-noise', type=_positive, default=DEFAULT_PRESSURE_NOISE,
                        metavar='PA', help='noise scale of the chamber pressures [Pa] (default: '
                                           f'{DEFAULT_PRESSURE_NOISE:g})')
    parser.add_argument('--command-delay', type=_delay, default=0.0, metavar='S',
                        help='from a state\'s stamp to the command answering it taking effect '
                             '[s] (default 0: the emulator in either clock mode; a physical '
                             'driver: its median loop latency)')
    parser.add_argument('--max-residual', type=_positive, default=DEFAULT_MAX_RESIDUAL,
                        metavar='K', help='largest residual RMS per trial and signal after the '
                                          'fit, in noise scales (default: '
                                          f'{DEFAULT_MAX_RESIDUAL:g})')
    return parser


def run(options: argparse.Namespace) -> dict:
    """Calibrate as ``options`` (from ``build_parser``) say and write the outputs.

    Parameters
    ----------
    options : argparse.Namespace
        The parsed command line.

    Returns
    -------
    dict
        What ``calibration.json`` holds (see ``report.write_outputs``).

    Raises
    ------
    ValueError
        CalibrationError for input the calibration cannot use or a trial the model cannot
        follow, FolderInUseError when a running experiment holds ``--out``.
    OSError
        A file that cannot be read or written.
    """
    refuse_if_held(options.out, 'calibrate --out')
    factors = read_factors(options.factors) if options.factors else paper_factors()
    base = (PlantParams.from_yaml(options.plant_params) if options.plant_params
            else PlantParams.default())
    names = [n.strip() for item in options.free for n in item.split(',') if n.strip()]
    free = free_parameters(names, base, factors, parse_bounds(options.bounds))
    noise = {'x': options.position_noise, 'P1': options.pressure_noise,
             'P2': options.pressure_noise}
    files = recording.trial_files(options.mcap)
    trials = [load_trial(path, base, factors, noise, options.command_delay) for path in files]
    for trial in trials:
        check_recording(trial, noise)
        if trial.incomplete:
            print(f'calibrate: warning: {trial.label} is partial ({trial.incomplete}); '
                  'fitted on the samples it has', file=sys.stderr)
    stage = search(trials, free, noise, LOSS, LOSS_SCALE, DIFF_STEP)
    fitted = fit(trials, free, noise, stage.starts[stage.best]['fitted'])
    starts = {p.name: p.start for p in free}
    summaries_start = [trial_summary(t, states) for t, states in zip(trials, simulate_many(
        trials, [dataclasses.replace(t.params, **starts) for t in trials]), strict=True)]
    fitted_params = [dataclasses.replace(t.params, **fitted.values) for t in trials]
    summaries_fitted = [trial_summary(t, states) for t, states in zip(trials, simulate_many(
        trials, fitted_params, fitted.initial_states), strict=True)]
    check_all_followed(trials, fitted_params, summaries_fitted, noise, options.max_residual,
                       stage.agreement())
    inputs = {'files': [str(f) for f in files], 'free': names,
              'bounds': {p.name: [p.low, p.high] for p in free},
              'factors_file': options.factors or 'the paper\'s Table 3',
              'command_delay': options.command_delay, 'max_residual': options.max_residual}
    return write_outputs(Path(options.out), trials, base, options.plant_params or 'default',
                         fitted, stage, summaries_start, summaries_fitted, noise, inputs)


def main(args=None) -> int:
    """The ``calibrate`` command (see the package docstring).

    Parameters
    ----------
    args : list of str, optional
        The arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status: ``ExitStatus.OK``, or ``ExitStatus.USAGE`` after one line
        ``calibrate: <message>`` on stderr for bad input, a trial the model cannot follow or a
        results folder a running experiment holds (nothing in ``--out`` touched).
    """
    options = build_parser().parse_args(args)
    try:
        result = run(options)
    except (FolderInUseError, ValueError, OSError) as error:  # CalibrationError is a ValueError
        print(f'calibrate: {error}', file=sys.stderr)
        return ExitStatus.USAGE
    for name, entry in result['parameters'].items():
        error = entry['standard_error']
        print(f'{name} = {entry["value"]:.6g} +- {error if error is not None else math.inf:.2g} '
              f'{entry["unit"]} (start {entry["start"]:.6g})')
    rms = result['residual_rms']
    print(f'residual RMS: x {rms["x"]:.3g} m, P1 {rms["P1"] or math.nan:.4g} Pa, P2 '
          f'{rms["P2"] or math.nan:.4g} Pa over {len(result["trials"])} trial(s); '
          f'{result["nfev"]} evaluations in {result["seconds"]:.2f} s')
    stage = result['global_stage']
    print(f'global stage: {stage["agreement"]}, {stage["seconds"]:.1f} s; whole fit '
          f'{result["total_seconds"]:.1f} s')
    for sentence in result['identifiability']['undetermined']:
        print(f'not identified: {sentence}')
    print(f'calibration written to {options.out}/calibrated.yaml, calibration.json and '
          'calibration.html')
    return ExitStatus.OK


if __name__ == '__main__':
    sys.exit(main())
