"""The rig's closed loop without ROS: the same plant kernel and fuzzy inference the nodes run,
stepped exactly as the lockstep node graph steps them (compiled, and the trials of a design run
in parallel, so a 27-trial design takes a fraction of a second).

Tick k: the plant's state at t_k = k * 1 ms is measured, the controller answers it (no derivative
term at k = 0, then dt = 1 ms), and the plant advances 1 ms at that voltage.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba import njit, prange

from pneu_fuzzy_controller.fuzzy_pd import FuzzyPD, infer_compiled
from pneu_plant import kernel
from pneu_plant.model import Plant, PlantParams

# Columns of a recorded trajectory.
COLUMNS = ('t', 'x', 'v', 'P1', 'P2', 'u')


@njit(cache=True)
def _run(packed, y0, setpoint, error_gain, derivative_gain, ranges, corners, offsets,
         antecedents, consequents, weights, connectives, constants, use_product, memberships,
         out):
    """One trial: ``out[k]`` is the measurement at tick k and the voltage that answered it."""
    y = y0.copy()
    point = np.zeros(2)
    previous_error = 0.0
    for k in range(out.shape[0]):
        error = setpoint - y[0]
        rate = 0.0 if k == 0 else (error - previous_error) / kernel.TICK
        previous_error = error
        point[0] = error_gain * error
        point[1] = derivative_gain * rate
        voltage = infer_compiled(point, ranges, corners, offsets, antecedents, consequents,
                                 weights, connectives, constants, use_product, memberships)
        out[k, 0] = k * kernel.TICK
        out[k, 1] = y[0]
        out[k, 2] = y[1]
        out[k, 3] = y[2]
        out[k, 4] = y[3]
        out[k, 5] = voltage
        kernel.tick(packed, y, voltage)


@njit(cache=True, parallel=True)
def _run_many(packed, y0, setpoint, error_gain, derivative_gain, ranges, corners, offsets,
              antecedents, consequents, weights, connectives, constants, use_product, out):
    # The trials are independent: one per thread, each with its own membership buffer, so the
    # arithmetic of a trial (and its result, bit for bit) does not depend on the thread count.
    for trial in prange(out.shape[0]):
        memberships = np.empty(corners.shape[0])
        _run(packed[trial], y0[trial], setpoint, error_gain, derivative_gain, ranges, corners,
             offsets, antecedents, consequents, weights, connectives, constants, use_product,
             memberships, out[trial])


def simulate_many(params: Sequence[PlantParams], controller: FuzzyPD, setpoint: float,
                  duration: float) -> np.ndarray:
    """Closed-loop step responses, one per parameter set, each from the plant's initial state.

    Parameters
    ----------
    params : sequence of PlantParams
        One parameter set per trial (at least one).
    controller : FuzzyPD
        The controller of every trial.
    setpoint : float
        The step's target position [m], within every set's stroke.
    duration : float
        Plant time per trial [s], at least 2 ticks of 1 ms.

    Returns
    -------
    ndarray
        Shape (len(params), n_ticks, 6) with columns ``COLUMNS``: time [s], position [m],
        velocity [m/s], P1, P2 [Pa abs], and the voltage [V] applied over the following tick.

    Raises
    ------
    ValueError
        No parameter set, a setpoint off a stroke, or a duration under 2 ticks.
    """
    params = list(params)
    if not params:
        raise ValueError('simulate_many needs at least one parameter set')
    for each in params:
        if not 0.0 <= setpoint <= each.stroke:
            raise ValueError(f'setpoint = {setpoint!r} m must be within the stroke '
                             f'[0, {each.stroke}] m')
    n_ticks = int(round(duration / kernel.TICK))
    if n_ticks < 2:
        raise ValueError(f'duration = {duration!r} s must cover at least 2 ticks')
    packed = np.array([each.kernel_array() for each in params])
    y0 = np.array([Plant(each).initial_state() for each in params])
    out = np.empty((len(params), n_ticks, len(COLUMNS)))
    _run_many(packed, y0, float(setpoint), controller.error_gain, controller.derivative_gain,
              *controller.kernel_arrays(), out)
    return out


def simulate(params: PlantParams, controller: FuzzyPD, setpoint: float,
             duration: float) -> np.ndarray:
    """``simulate_many`` for one parameter set.

    Parameters
    ----------
    params : PlantParams
        The plant parameters.
    controller : FuzzyPD
        The controller.
    setpoint : float
        The step's target position [m].
    duration : float
        Plant time [s].

    Returns
    -------
    ndarray
        Shape (n_ticks, 6), columns ``COLUMNS``: t [s], x [m], v [m/s], P1, P2 [Pa abs],
        u [V].
    """
    return simulate_many([params], controller, setpoint, duration)[0]
