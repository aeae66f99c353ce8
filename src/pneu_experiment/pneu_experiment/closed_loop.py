"""The rig's closed loop without ROS: the same plant kernel and fuzzy inference the nodes run,
stepped exactly as the lockstep node graph steps them (compiled, so a 27-trial design takes
well under a second).

Tick k: the plant's state at t_k = k * 1 ms is measured, the controller answers it (no derivative
term at k = 0, then dt = 1 ms), and the plant advances 1 ms at that voltage.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from pneu_fuzzy_controller.fuzzy_pd import FuzzyPD, _infer_one
from pneu_plant import kernel
from pneu_plant.model import Plant, PlantParams

# Columns of a recorded trajectory.
COLUMNS = ('t', 'x', 'v', 'P1', 'P2', 'u')


@njit(cache=True)
def _run(packed, y0, setpoint, n_ticks, error_gain, derivative_gain, ranges, corners, offsets,
         antecedents, consequents, weights, connectives, constants, use_product, out):
    y = y0.copy()
    point = np.zeros(2)
    previous_error = 0.0
    for k in range(n_ticks):
        error = setpoint - y[0]
        rate = 0.0 if k == 0 else (error - previous_error) / kernel.TICK
        previous_error = error
        point[0] = error_gain * error
        point[1] = derivative_gain * rate
        voltage = _infer_one(point, ranges, corners, offsets, antecedents, consequents, weights,
                             connectives, constants, use_product)
        out[k, 0] = k * kernel.TICK
        out[k, 1] = y[0]
        out[k, 2] = y[1]
        out[k, 3] = y[2]
        out[k, 4] = y[3]
        out[k, 5] = voltage
        kernel.tick(packed, y, voltage)


def simulate(params: PlantParams, controller: FuzzyPD, setpoint: float,
             duration: float) -> np.ndarray:
    """Closed-loop step response from the plant's initial state.

    Returns an array (n_ticks, 6) with columns ``COLUMNS``: time [s], position [m],
    velocity [m/s], P1, P2 [Pa abs], and the voltage [V] applied over the following tick.
    """
    if not 0.0 <= setpoint <= params.stroke:
        raise ValueError(f'setpoint = {setpoint!r} m must be within the stroke '
                         f'[0, {params.stroke}] m')
    n_ticks = int(round(duration / kernel.TICK))
    if n_ticks < 2:
        raise ValueError(f'duration = {duration!r} s must cover at least 2 ticks')
    plant = Plant(params)
    out = np.empty((n_ticks, len(COLUMNS)))
    _run(params.kernel_array(), plant.initial_state(), float(setpoint), n_ticks,
         controller.error_gain, controller.derivative_gain, *controller.kernel_arrays(), out)
    return out
