"""How the fuzzy PD's scaling gains were chosen (run by hand: `python bench/tune_gains.py`).

    python bench/tune_gains.py [--workers N] [--scheduler ADDRESS] [--out DIR]

A sweep (``pneu_offline.sweep``, the engine of ``ros2 run pneu_offline sweep``) of ``method:
grid`` over the error gain Ke [1/m] and derivative gain Kde [s/m]: every pair runs the 27
trials of the paper's design on the default plant (``PlantParams.default()``: bore-scaled
friction and valve, vented chambers) through the batch path, ``DEFAULT_DURATION`` (8 s) each,
on a Dask ``LocalCluster`` (or the cluster at ``--scheduler``). The sweep folder (default
bench/out/tune_gains) resumes: a rerun of the same grid runs only the pairs it lacks.

Criterion, in this order, on the sweep's dataset (``settled``, ``OS_max``, ``Ts_mean``):

1. every trial settles within the trial duration (a 2 % band around the setpoint that the
   response stays in before the record ends): a design with an unsettled trial has no Ts to
   analyse;
2. the largest overshoot over the 27 trials is at most ``MAX_OVERSHOOT`` (10 %, above the
   paper's largest, 8.6 %): a positioning servo that overshoots more would hit a neighbour;
3. among those, the smallest mean settling time (the first in grid order on a tie): the speed a
   user of the rig sees.

The criterion looks at the whole design at once and only at Ts and OS; it never looks at which
factor dominates which response (the paper's conclusions are results to check, not targets).

Result with the defaults of issue #11 (grid of 49 pairs): Ke = 70 1/m, Kde = 2.0 s/m, mean Ts
0.683 s, largest Ts 2.01 s, largest OS 7.9 %. The mean-Ts surface is flat near the optimum
(0.64-0.74 s for Ke 60-80, Kde 1.75-2.5), so a finer grid moves the winner by a step without
changing the responses much. The defaults in pneu_fuzzy_controller.fuzzy_pd are the winner.
"""

import argparse
import sys
from pathlib import Path

import pandas as pd

from pneu_offline.sweep import engine, evaluate, spec
from pneu_runtime.status import ExitStatus

ERROR_GAINS = (20.0, 30.0, 50.0, 70.0, 100.0, 150.0, 200.0)  # [1/m]
DERIVATIVE_GAINS = (0.2, 0.5, 1.0, 1.5, 2.0, 3.0, 5.0)  # [s/m]
MAX_OVERSHOOT = 10.0  # [%]
OUT = Path(__file__).resolve().parent / 'out' / 'tune_gains'


def grid_spec() -> spec.Spec:
    """The gain grid as a sweep spec: the paper's design on the rig's default plant and FIS.

    Returns
    -------
    pneu_offline.sweep.spec.Spec
        ``method: grid`` over ``error_gain`` (``ERROR_GAINS`` [1/m]) and ``derivative_gain``
        (``DERIVATIVE_GAINS`` [s/m]), the first varying slowest.
    """
    choices = {'error_gain': ERROR_GAINS, 'derivative_gain': DERIVATIVE_GAINS}
    return spec.parse({'design': 'full_factorial', 'method': 'grid',
                       'parameters': {name: {'distribution': 'choice', 'choices': list(values)}
                                      for name, values in choices.items()}}, Path.cwd())


def choose(table: pd.DataFrame, trials: int):
    """The pair the criterion (module docstring) picks.

    Parameters
    ----------
    table : pandas.DataFrame
        The grid sweep's dataset (``engine.run``), in grid order.
    trials : int
        Trials of the design (all must settle).

    Returns
    -------
    pandas.Series or None
        The chosen row (``error_gain`` [1/m], ``derivative_gain`` [s/m], ``Ts_mean``,
        ``Ts_max`` [s], ``OS_max`` [%], ...), None when no pair passes.
    """
    passing = table[(table['settled'] == trials) & (table['OS_max'] <= MAX_OVERSHOOT)]
    return None if passing.empty else passing.loc[passing['Ts_mean'].idxmin()]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--workers', type=int, default=None,
                        help='LocalCluster processes (default: one per core; 0: this process)')
    parser.add_argument('--scheduler', help='address of an existing Dask scheduler')
    parser.add_argument('--out', type=Path, default=OUT, help=f'sweep folder (default {OUT})')
    options = parser.parse_args(argv)
    ctx = evaluate.context(grid_spec())
    try:
        table = engine.run(ctx, options.out, options.workers, options.scheduler)
    except engine.FolderError as error:
        print(f'tune_gains: {error}', file=sys.stderr)
        return ExitStatus.USAGE
    trials = len(ctx.design.runs)
    print(f'{"Ke":>6} {"Kde":>5} {"Ts mean":>8} {"Ts max":>7} {"OS max":>7} unsettled')
    for row in table.itertuples():
        print(f'{row.error_gain:6.0f} {row.derivative_gain:5.2f} {row.Ts_mean:8.3f} '
              f'{row.Ts_max:7.3f} {row.OS_max:7.2f} {trials - row.settled:9d}')
    best = choose(table, trials)
    if best is None:
        print('no pair settles every trial within the overshoot limit')
        return ExitStatus.CHECKS_FAILED
    print(f'chosen: Ke = {best["error_gain"]} 1/m, Kde = {best["derivative_gain"]} s/m '
          f'(mean Ts {best["Ts_mean"]:.3f} s, largest Ts {best["Ts_max"]:.2f} s, largest OS '
          f'{best["OS_max"]:.1f} %)')
    return ExitStatus.OK


if __name__ == '__main__':
    raise SystemExit(main())
