"""How the fuzzy PD's scaling gains were chosen (run by hand: `python bench/tune_gains.py`).

Grid over the error gain Ke [1/m] and derivative gain Kde [s/m]; for each pair the 27 trials of
the paper's design run on the default plant (``PlantParams.default()``: bore-scaled friction and
valve, vented chambers) through the batch path, ``DEFAULT_DURATION`` (8 s) each.

Criterion, in this order:

1. every trial settles within the trial duration (a 2 % band around the setpoint that the
   response stays in before the record ends): a design with an unsettled trial has no Ts to
   analyse;
2. the largest overshoot over the 27 trials is at most ``MAX_OVERSHOOT`` (10 %, above the
   paper's largest, 8.6 %): a positioning servo that overshoots more would hit a neighbour;
3. among those, the smallest mean settling time: the speed a user of the rig sees.

The criterion looks at the whole design at once and only at Ts and OS; it never looks at which
factor dominates which response (the paper's conclusions are results to check, not targets).

Result with the defaults of issue #11 (grid of 49 pairs, about 30 s on 2 cores): Ke = 70 1/m,
Kde = 2.0 s/m, mean Ts 0.683 s, largest Ts 2.01 s, largest OS 7.9 %. The mean-Ts surface is
flat near the optimum (0.64-0.74 s for Ke 60-80, Kde 1.75-2.5), so a finer grid moves the
winner by a step without changing the responses much. The defaults in
pneu_fuzzy_controller.fuzzy_pd are the winner.
"""

import itertools

import numpy as np

from pneu_analysis.design import Design
from pneu_fuzzy_controller.fuzzy_pd import FuzzyPD
from pneu_offline.batch import run_design
from pneu_plant.model import PlantParams

ERROR_GAINS = (20.0, 30.0, 50.0, 70.0, 100.0, 150.0, 200.0)  # [1/m]
DERIVATIVE_GAINS = (0.2, 0.5, 1.0, 1.5, 2.0, 3.0, 5.0)  # [s/m]
MAX_OVERSHOOT = 10.0  # [%]


def main():
    design = Design.paper_full_factorial()
    plant = PlantParams.default()
    fis = FuzzyPD.default().fis
    best = None
    print(f'{"Ke":>6} {"Kde":>5} {"Ts mean":>8} {"Ts max":>7} {"OS max":>7} unsettled')
    for error_gain, derivative_gain in itertools.product(ERROR_GAINS, DERIVATIVE_GAINS):
        table, _ = run_design(design, plant, FuzzyPD(fis, error_gain, derivative_gain))
        settling, overshoot = table['Ts'].to_numpy(), table['OS'].to_numpy()
        unsettled = int(np.isnan(settling).sum())
        print(f'{error_gain:6.0f} {derivative_gain:5.2f} {np.nanmean(settling):8.3f} '
              f'{np.nanmax(settling):7.3f} {overshoot.max():7.2f} {unsettled:9d}')
        if unsettled == 0 and overshoot.max() <= MAX_OVERSHOOT:
            score = np.mean(settling)
            if best is None or score < best[0]:
                best = (score, error_gain, derivative_gain)
    if best is None:
        print('no pair settles every trial within the overshoot limit')
        return 1
    print(f'chosen: Ke = {best[1]} 1/m, Kde = {best[2]} s/m (mean Ts {best[0]:.3f} s)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
