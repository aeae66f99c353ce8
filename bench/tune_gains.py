"""How the fuzzy PD's scaling gains were chosen (run by hand: `python bench/tune_gains.py`).

Grid over the error gain Ke [1/m] and derivative gain Kde [s/m]; for each pair the 27 trials
of the paper's design run on the default plant (8 s each, the batch path). The criterion: every
trial settles, the largest overshoot stays at or below 10 %, and among those the mean settling
time is smallest. The defaults in pneu_fuzzy_controller.fuzzy_pd are the winner.
"""

import itertools

import numpy as np

from pneu_experiment.batch import run_design
from pneu_experiment.design import Design
from pneu_fuzzy_controller.fuzzy_pd import FuzzyPD
from pneu_plant.model import PlantParams

ERROR_GAINS = (20.0, 50.0, 100.0, 200.0)
DERIVATIVE_GAINS = (0.1, 0.5, 1.0, 2.0, 5.0)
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
        print(f'{error_gain:6.0f} {derivative_gain:5.1f} {np.nanmean(settling):8.3f} '
              f'{np.nanmax(settling):7.3f} {overshoot.max():7.2f} {unsettled:9d}')
        if unsettled == 0 and overshoot.max() <= MAX_OVERSHOOT:
            score = np.mean(settling)
            if best is None or score < best[0]:
                best = (score, error_gain, derivative_gain)
    print(f'chosen: Ke = {best[1]} 1/m, Kde = {best[2]} s/m (mean Ts {best[0]:.3f} s)')


if __name__ == '__main__':
    main()
