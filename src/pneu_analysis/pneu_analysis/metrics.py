"""Step-response metrics as functions over arrays, shared by live runs, MCAP replays and the
batch path.

Definitions (the paper's Sect. 2.4, made precise where it is silent):

* settling time Ts [s]: the first time after which the position stays within +-``band`` of the
  step size around the *setpoint* (the paper's "final steady state value"; a servo's target is
  the setpoint, and a final value measured at the end of a finite record would hide an offset);
  ``nan`` when the record ends outside the band;
* overshoot OS [%]: the largest excursion beyond the setpoint in the step's direction, in % of
  the step size (0 when the response never passes the setpoint);
* ITAE [m s^2]: the integral of t |setpoint - x| dt over the record (trapezoidal rule), t from
  the step. The paper prints "ms", which cannot be a unit of this integral;
* Fmax [N]: the largest pneumatic force A (P1 - P2) in the step's direction over the record.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import trapezoid

RESPONSES = ('Ts', 'OS', 'ITAE', 'Fmax')
UNITS = {'Ts': 's', 'OS': '%', 'ITAE': 'm s^2', 'Fmax': 'N', 'ess': 'm',
         # loop quality of a trial on the node graph (trials.LOOP_QUALITY)
         'answered': '1', 'latency_p50': 's', 'latency_p99': 's', 'state_rate': 'Hz',
         'max_gap': 's', 'gaps': '1', 'skipped_ticks': '1', 'watchdog_trips': '1'}

# The smallest value each response can take, and why: a trial row below it is malformed, and a
# model that predicts below it is extrapolating into what cannot happen.
PHYSICAL_MINIMUM = {
    'Ts': (0.0, 'a settling time is counted from the step, so it cannot be negative'),
    'OS': (0.0, 'overshoot is the excursion beyond the setpoint, 0 when there is none'),
    'ITAE': (0.0, 'an integral of t |e| over t >= 0 cannot be negative'),
    # A piston at rest on a horizontal rig moves towards the setpoint only if the pneumatic force
    # points that way at some instant (vented chambers even start at 0 N), so any trial that got
    # there has Fmax >= 0. The exception would be an inclined rig whose load slides down to the
    # setpoint with the cylinder braking all the way; the paper's rig and this one are level.
    'Fmax': (0.0, 'the force must point towards the setpoint at some instant for the piston '
                  'to get there on a level rig'),
}


def impossible(response: str, value: float) -> str | None:
    """Why a value cannot be a measured response.

    Parameters
    ----------
    response : str
        One of ``RESPONSES`` (any other name is never impossible).
    value : float
        The value, in the response's unit (``UNITS``).

    Returns
    -------
    str or None
        The reason (value, unit and the physics it breaks), or None when it can happen
        (also for NaN: not measured is not impossible).
    """
    if response not in PHYSICAL_MINIMUM or not math.isfinite(value):
        return None
    minimum, reason = PHYSICAL_MINIMUM[response]
    if value >= minimum:
        return None
    return f'{response} = {value:.4g} {UNITS[response]} is impossible: {reason}'


def _checked(time, position):
    time = np.asarray(time, dtype=float)
    position = np.asarray(position, dtype=float)
    if time.ndim != 1 or time.shape != position.shape or time.size < 2:
        raise ValueError(f'time and position must be 1-D arrays of the same length >= 2, got '
                         f'{time.shape} and {position.shape}')
    if not (np.all(np.isfinite(time)) and np.all(np.isfinite(position))):
        raise ValueError('time and position must be finite')
    if np.any(np.diff(time) <= 0.0):
        raise ValueError('time must increase strictly')
    return time, position


def settling_time(time, position, setpoint: float, initial: float, band: float = 0.02) -> float:
    """Settling time: when the position enters the band around the setpoint for good.

    Parameters
    ----------
    time : array_like
        Sample times [s], strictly increasing; the step is at ``time[0]``.
    position : array_like
        Positions [m] at those times.
    setpoint : float
        The step's target [m].
    initial : float
        Where the step started [m]; the band is ``band`` times the step made,
        ``|setpoint - initial|``.
    band : float, optional
        Half-width of the band, as a fraction of the step [1].

    Returns
    -------
    float
        Ts [s] from ``time[0]``: 0 when the record starts inside the band, NaN when it ends
        outside.
    """
    time, position = _checked(time, position)
    tolerance = band * abs(setpoint - initial)
    outside = np.abs(position - setpoint) > tolerance
    if outside[-1]:
        return math.nan
    if not outside.any():
        return 0.0
    last_outside = int(np.flatnonzero(outside)[-1])
    return float(time[last_outside + 1] - time[0])


def overshoot(time, position, setpoint: float, initial: float) -> float:
    """Maximum overshoot: the largest excursion beyond the setpoint, in the step's direction.

    Parameters
    ----------
    time : array_like
        Sample times [s], strictly increasing.
    position : array_like
        Positions [m].
    setpoint : float
        The step's target [m].
    initial : float
        Where the step started [m]; must differ from ``setpoint``.

    Returns
    -------
    float
        OS [%] of the step made ``|setpoint - initial|``; 0 when the setpoint is never passed.
    """
    time, position = _checked(time, position)
    step = setpoint - initial
    if step == 0.0:
        raise ValueError('overshoot needs a step: setpoint equals the initial position')
    excursion = np.max((position - setpoint) * math.copysign(1.0, step))
    return float(max(excursion, 0.0) / abs(step) * 100.0)


def itae(time, position, setpoint: float) -> float:
    """Integral of time-weighted absolute error, by the trapezoidal rule.

    Parameters
    ----------
    time : array_like
        Sample times [s], strictly increasing; t is measured from ``time[0]``, the step.
    position : array_like
        Positions [m].
    setpoint : float
        The step's target [m]; the error is ``setpoint - position``, so the integral depends on
        the start only through the error the step leaves.

    Returns
    -------
    float
        ITAE [m s^2].
    """
    time, position = _checked(time, position)
    elapsed = time - time[0]
    return float(trapezoid(elapsed * np.abs(setpoint - position), elapsed))


def max_force(force, direction: float = 1.0) -> float:
    """Largest force in the step's direction.

    Parameters
    ----------
    force : array_like
        Pneumatic force A (P1 - P2) [N], non-empty and finite.
    direction : float, optional
        Its sign is the step's direction (``setpoint - initial``).

    Returns
    -------
    float
        Fmax [N]: the largest of ``force * sign(direction)``.
    """
    force = np.asarray(force, dtype=float)
    if force.size == 0 or not np.all(np.isfinite(force)):
        raise ValueError('force must be a non-empty finite array')
    return float(np.max(force * math.copysign(1.0, direction)))


def step_metrics(time, position, force, setpoint: float, initial: float,
                 band: float = 0.02) -> dict:
    """All responses of one trial.

    Parameters
    ----------
    time : array_like
        Sample times [s], strictly increasing; the step is at ``time[0]``.
    position : array_like
        Positions [m].
    force : array_like
        Pneumatic force [N].
    setpoint : float
        The step's target [m].
    initial : float
        Where the step started [m] (a replay passes the first recorded position).
    band : float, optional
        The settling band, as a fraction of the step [1].

    Returns
    -------
    dict
        ``Ts`` [s] (``settling_time``), ``OS`` [%] (``overshoot``), ``ITAE`` [m s^2]
        (``itae``), ``Fmax`` [N] (``max_force``) and ``ess`` [m], the final error
        ``|setpoint - position[-1]|``.
    """
    time, position = _checked(time, position)
    return {
        'Ts': settling_time(time, position, setpoint, initial, band),
        'OS': overshoot(time, position, setpoint, initial),
        'ITAE': itae(time, position, setpoint),
        'Fmax': max_force(force, setpoint - initial),
        'ess': float(abs(setpoint - position[-1])),
    }
