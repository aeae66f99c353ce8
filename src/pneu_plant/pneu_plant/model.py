"""The servo-pneumatic rig as a solve_ivp-friendly model (ROS-free).

>>> plant = Plant(PlantParams.default())
>>> y = plant.initial_state()
>>> y = plant.step(y, 3.0)          # one 1 ms tick at 3 V: chamber 1 fills, x grows
>>> dydt = plant.rhs(0.0, y, 3.0)   # the same physics for an independent ODE solver
"""

from __future__ import annotations

import math

import numpy as np

from pneu_plant import kernel
from pneu_plant.params import PARAMETER_SPECS, PlantParams, validate

__all__ = ['PARAMETER_SPECS', 'Plant', 'PlantParams', 'TICK', 'validate']

TICK = kernel.TICK  # [s]
STATE_NAMES = ('position', 'velocity', 'pressure_1', 'pressure_2', 'spool')
_STATE_SHAPE = (kernel.N_STATES,)


class Plant:
    """Rodless cylinder + 5/3 proportional valve (Eqs. 1-6), SI units.

    Parameters
    ----------
    params : PlantParams
        The rig's constants and factors.

    Notes
    -----
    State y = [x, v, P1, P2, s]: position [m] (0 = chamber-1 end, ``params.stroke`` = far end),
    velocity [m/s], absolute chamber pressures [Pa] and spool opening [-1, 1]. A voltage above
    2.5 V connects chamber 1 to supply and chamber 2 to exhaust, so x grows.
    """

    def __init__(self, params: PlantParams):
        self.params = params
        self._packed = params.kernel_array()
        self._dydt = np.zeros(kernel.N_STATES)

    def initial_state(self) -> np.ndarray:
        """Piston at rest at x = 0, valve centred, chambers as ``params.initial_state`` says."""
        pressure_1, pressure_2 = self.params.initial_pressures()
        return np.array([0.0, 0.0, pressure_1, pressure_2, 0.0])

    def rhs(self, t: float, y, u: float) -> np.ndarray:
        """dy/dt at time t [s] (unused: the rig is time-invariant) and constant voltage u [V]."""
        state = self._checked_state(y)
        dydt = np.empty(kernel.N_STATES)
        kernel.derivatives(self._packed, state, self._checked_voltage(u), dydt)
        return dydt

    def step(self, y, u: float) -> np.ndarray:
        """The state one tick (1 ms) after y at constant voltage u [V]; y is not modified."""
        state = self._checked_state(y).copy()
        kernel.tick(self._packed, state, self._checked_voltage(u))
        return state

    def simulate(self, y0, voltages) -> np.ndarray:
        """States after each tick for one voltage [V] per tick; shape (len(voltages), 5)."""
        voltages = np.asarray(voltages, dtype=float)
        if not np.all(np.isfinite(voltages)):
            raise ValueError('voltages must be finite')
        out = np.empty((voltages.size, kernel.N_STATES))
        kernel.run_open_loop(self._packed, self._checked_state(y0), voltages, out)
        return out

    # -- derived outputs ----------------------------------------------------------------------
    def pneumatic_force(self, y) -> float:
        """Force of the air on the piston, A (P1 - P2) [N] (positive towards +x)."""
        return self.params.piston_area * (float(y[2]) - float(y[3]))

    def stop_force(self, y) -> float:
        """Force the end stops take [N] (positive when pushing the slide towards +x)."""
        state = self._checked_state(y)
        at_stop = state[0] <= 0.0 or state[0] >= self.params.stroke
        if not at_stop or state[1] != 0.0:
            return 0.0
        pressure_1, pressure_2 = state[2], state[3]
        force = kernel.applied_force(self._packed, pressure_1, pressure_2)
        _, breakaway = kernel.friction_levels(self._packed, pressure_1, pressure_2)
        excess = math.copysign(max(abs(force) - breakaway, 0.0), force)
        pushing_in = (state[0] <= 0.0 and excess < 0.0) or (state[0] >= self.params.stroke
                                                             and excess > 0.0)
        return -excess if pushing_in else 0.0

    # -- validation at the edge of the physics ------------------------------------------------
    @staticmethod
    def _checked_voltage(u) -> float:
        u = float(u)
        if not math.isfinite(u):
            raise ValueError(f'valve voltage u = {u!r} V must be finite')
        return u

    @staticmethod
    def _checked_state(y) -> np.ndarray:
        if (type(y) is np.ndarray and y.shape == _STATE_SHAPE and y.dtype == np.float64
                and math.isfinite(sum(y.tolist()))):
            # The 1 kHz loop's own state: one finite sum stands for the element-wise check
            # (a NaN or inf anywhere makes it non-finite; a sum that overflows takes the full
            # check), at a tenth of its cost.
            return y
        state = np.asarray(y, dtype=float)
        if state.shape == (4,):
            state = np.append(state, 0.0)
        if state.shape != (kernel.N_STATES,):
            raise ValueError(f'state must have 4 or 5 entries [x, v, P1, P2, (s)], got shape '
                             f'{state.shape}')
        if not np.all(np.isfinite(state)):
            raise ValueError(f'state must be finite, got {state}')
        return state
