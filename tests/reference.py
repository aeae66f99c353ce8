"""Independent references for the plant: scipy's Radau on the plant's own ``rhs``."""

import numpy as np
from scipy.integrate import solve_ivp

from pneu_plant.model import TICK

RTOL = 1e-9
# Absolute tolerances per state: 1 nm, 1 nm/s, 1 mPa, 1 mPa, 1e-9 of the spool range.
ATOL = np.array([1e-9, 1e-9, 1e-3, 1e-3, 1e-9])


def _stop_event(stroke, at_far_end):
    def event(t, y, u):
        return y[0] - (stroke if at_far_end else 0.0)

    event.terminal = True
    event.direction = 1.0 if at_far_end else -1.0
    return event


def radau_trajectory(plant, y0, voltages):
    """States after each 1 ms tick with one voltage per tick held constant (zero-order hold).

    Radau (rtol 1e-9) integrates ``plant.rhs``; reaching an end stop is an event at which the
    velocity into the stop is removed (the perfectly inelastic impact the plant models), then the
    integration goes on from there.
    """
    stroke = plant.params.stroke
    lower, upper = _stop_event(stroke, False), _stop_event(stroke, True)
    y = np.array(y0, dtype=float)
    # Without a spool lag the spool entry is constant: leave it out, or scipy's finite-difference
    # Jacobian, seeing a column that never changes, grows its increment until it overflows.
    n = y.size if plant.params.valve_time_constant > 0.0 else 4
    spool = y[n:].copy()  # held (unused by rhs when the spool has no lag)

    def rhs(t, state, u):
        return plant.rhs(t, np.concatenate((state, spool)), u)[:n]

    out = np.empty((len(voltages), y.size))
    for k, u in enumerate(voltages):
        t = 0.0
        while t < TICK:
            # A slide resting against a stop is held there by rhs itself; watch only the stops
            # it can run into.
            events = []
            if not (y[0] <= 0.0 and y[1] <= 0.0):
                events.append(lower)
            if not (y[0] >= stroke and y[1] >= 0.0):
                events.append(upper)
            sol = solve_ivp(rhs, (t, TICK), y[:n], method='Radau', rtol=RTOL, atol=ATOL[:n],
                            args=(float(u),), events=events)
            if sol.status < 0:
                raise RuntimeError(f'Radau failed at tick {k}: {sol.message}')
            y[:n] = sol.y[:, -1]
            t = sol.t[-1]
            if sol.status == 1:  # impact: the velocity into the stop is lost
                y[0] = 0.0 if y[0] < 0.5 * stroke else stroke
                y[1] = 0.0
        out[k] = y
    return out
