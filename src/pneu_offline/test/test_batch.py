"""The batch path: the whole design through the compiled closed loop."""

import dataclasses

import numpy as np
import pytest

from pneu_analysis.design import Design
from pneu_fuzzy_controller.fuzzy_pd import FuzzyPD
from pneu_offline import closed_loop
from pneu_offline.batch import DEFAULT_DURATION, run_design
from pneu_plant.model import Plant, PlantParams


@pytest.fixture(scope='module')
def default_design_run():
    """The paper's 27 trials on the default plant and controller (the batch path)."""
    design = Design.paper_full_factorial()
    table, trajectories = run_design(design, PlantParams.default(), FuzzyPD.default())
    return design, table, trajectories


def test_every_trial_of_the_paper_design_settles_with_the_default_set(default_design_run):
    _, table, trajectories = default_design_run
    assert len(table) == 27
    assert (table['status'] == 'ok').all(), table[table['status'] != 'ok']
    assert table['Ts'].notna().all() and table['Ts'].max() < DEFAULT_DURATION
    for trajectory in trajectories.values():
        assert np.all(np.isfinite(trajectory))
        assert trajectory[:, 1].min() >= 0.0 and trajectory[:, 1].max() <= 0.2


def test_every_default_trial_reaches_most_of_its_bore_force(default_design_run):
    """With a valve sized to each cylinder every bore fills before the step is over: Fmax is
    0.85-1.0 of A * Ps in all 27 trials (the paper's consistent rows: 0.85-0.99). One valve for
    every bore starves the 50 mm cylinder to 0.37-0.71. A * Ps is the bound: P1 <= supply and
    P2 >= atmosphere while chamber 2 exhausts."""
    design, table, _ = default_design_run
    for index, row in table.iterrows():
        params = design.plant_params(PlantParams.default(), index)
        ratio = row['Fmax'] / (params.piston_area * params.supply_pressure)
        assert 0.8 <= ratio <= 1.0 + 1e-9, (row['trial'], ratio)


def test_parallel_trials_equal_one_trial_at_a_time():
    """Trials run in parallel threads; each must be bit for bit what it is alone."""
    controller = FuzzyPD.default()
    params = [dataclasses.replace(PlantParams.default(), load_mass=m, bore=d)
              for m, d in ((3.0, 0.006), (10.0, 0.05), (5.0, 0.025))]
    together = closed_loop.simulate_many(params, controller, 0.1, 0.5)
    for each, trajectory in zip(params, together, strict=True):
        np.testing.assert_array_equal(trajectory, closed_loop.simulate(each, controller, 0.1, 0.5))


def test_closed_loop_is_the_plant_stepped_with_the_controller():
    """The compiled loop against the Python-level APIs it stands for (Plant.step, FuzzyPD.step)."""
    params = PlantParams.default()
    controller = FuzzyPD.default()
    compiled = closed_loop.simulate(params, controller, 0.1, 0.3)
    plant, y = Plant(params), Plant(params).initial_state()
    controller.reset()
    for k in range(compiled.shape[0]):
        voltage = controller.step(y[0], 0.1, 1e-3)
        np.testing.assert_array_equal(compiled[k, 1:5], y[:4])
        assert compiled[k, 5] == voltage
        y = plant.step(y, voltage)


@pytest.mark.parametrize('setpoint, duration, match', [
    pytest.param(0.5, 1.0, 'setpoint', id='setpoint-beyond-stroke'),
    pytest.param(0.1, 0.001, 'duration', id='too-short'),
])
def test_bad_requests_raise(setpoint, duration, match):
    with pytest.raises(ValueError, match=match):
        closed_loop.simulate(PlantParams.default(), FuzzyPD.default(), setpoint, duration)
