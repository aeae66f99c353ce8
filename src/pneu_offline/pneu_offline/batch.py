"""``ros2 run pneu_offline batch``: the whole design without ROS, through the compiled closed
loop (the same plant and controller code the nodes run, stepped as the lockstep graph steps it).

Writes ``OUT/trials.csv`` and ``OUT/trajectories.npz``, then the analysis into ``OUT``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from pneu_analysis.design import DEFAULT_DURATION, DEFAULT_SETPOINT, KINDS, Design, load_design
from pneu_analysis.metrics import step_metrics
from pneu_analysis.trials import columns, trial_status
from pneu_fuzzy_controller.fuzzy_pd import FuzzyPD
from pneu_offline import closed_loop
from pneu_plant.model import PlantParams
from pneu_plant.params import config_path

EXAMPLES = """examples:
  ros2 run pneu_offline batch --out results/batch
  ros2 run pneu_offline batch --design box_behnken --duration 4.0 --out results/bb
  ros2 run pneu_offline batch --plant-params src/pneu_plant/config/paper_table2.yaml \\
      --out results/table2
  ros2 run pneu_offline batch --plant-params results/calibration/calibrated.yaml \\
      --out results/twin
"""


def run_design(design: Design, base: PlantParams, controller: FuzzyPD,
               duration: float = DEFAULT_DURATION, setpoint: float = DEFAULT_SETPOINT):
    """Run every trial of ``design`` through the compiled closed loop (all in parallel).

    Parameters
    ----------
    design : Design
        The design; each run sets its trial's factors on ``base``.
    base : PlantParams
        The base plant parameters.
    controller : FuzzyPD
        The controller of every trial.
    duration : float
        Plant time per trial [s].
    setpoint : float
        The step's target position [m].

    Returns
    -------
    tuple of (pandas.DataFrame, dict)
        The trials table, one row per trial with the columns ``pneu_analysis.trials.columns``
        (``trial``, the factors, ``Ts`` [s], ``OS`` [%], ``ITAE`` [m s^2], ``Fmax`` [N],
        ``ess`` [m], the loop-quality columns left empty, ``status``), and {trial number:
        trajectory array (n_ticks, 6) with the columns ``closed_loop.COLUMNS``}.
    """
    rows, trajectories = [], {}
    trial_params = design.all_plant_params(base)
    responses = closed_loop.simulate_many(trial_params, controller, setpoint, duration)
    for index, (params, trajectory) in enumerate(zip(trial_params, responses, strict=True)):
        time, position = trajectory[:, 0], trajectory[:, 1]
        force = params.piston_area * (trajectory[:, 3] - trajectory[:, 4])
        metrics = step_metrics(time, position, force, setpoint, position[0])
        trial = int(design.runs['trial'].iloc[index])
        row = {'trial': trial, **design.factor_values(index), **metrics,
               'status': trial_status(metrics)}
        rows.append(row)
        trajectories[trial] = trajectory
    table = pd.DataFrame(rows, columns=columns([f.name for f in design.factors]))
    return table, trajectories


def main(args=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=EXAMPLES,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--design', default='full_factorial',
                        help=f'a design kind {list(KINDS)} or a CSV file (default: the paper\'s '
                             '3^3 full factorial)')
    parser.add_argument('--plant-params', help='plant parameters YAML (default: the rig default)')
    parser.add_argument('--fis', help='controller .fis file (default: the rig controller)')
    parser.add_argument('--duration', type=float, default=DEFAULT_DURATION,
                        help=f'plant time per trial [s] (default {DEFAULT_DURATION:g})')
    parser.add_argument('--setpoint', type=float, default=DEFAULT_SETPOINT,
                        help=f'step target from x = 0 [m] (default {DEFAULT_SETPOINT:g})')
    parser.add_argument('--out', default='results/batch', help='output folder')
    parser.add_argument('--no-analysis', action='store_true', help='only run the trials')
    options = parser.parse_args(args)
    try:
        design = load_design(options.design)
        base = (PlantParams.from_yaml(options.plant_params) if options.plant_params
                else PlantParams.default())
        controller = FuzzyPD.from_fis(options.fis) if options.fis else FuzzyPD.default()
        table, trajectories = run_design(design, base, controller, options.duration,
                                         options.setpoint)
    except (ValueError, OSError) as error:
        print(f'batch: {error}', file=sys.stderr)
        return 2
    out = Path(options.out)
    out.mkdir(parents=True, exist_ok=True)
    table.to_csv(out / 'trials.csv', index=False)
    np.savez_compressed(out / 'trajectories.npz', columns=np.array(closed_loop.COLUMNS),
                        setpoint=np.float64(options.setpoint),
                        **{f'trial_{k}': v for k, v in trajectories.items()})
    print(table.to_string(index=False))
    if options.no_analysis:
        return 0
    from pneu_analysis import analyze

    plant_params = options.plant_params or str(config_path('default.yaml'))
    return analyze.main(['--table', str(out / 'trials.csv'), '--out', str(out),
                         '--trajectories', str(out / 'trajectories.npz'),
                         '--plant-params', plant_params, '--design', options.design])


if __name__ == '__main__':
    sys.exit(main())
