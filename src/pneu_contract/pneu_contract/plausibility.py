"""Plausibility of a driver's streams, ROS-free: are the readings in the contract's units (m,
m/s, Pa absolute)? One rule set, used by the experiment (before each trial and on its record)
and by ``check_driver`` (its ``units`` check). Each problem is one line: what is wrong and its
likely cause ("x = 1.94 m is beyond the 0.2 m stroke: is the position in mm?").

Thresholds and why:

* Position: within the stroke, widened by ``POSITION_MARGIN`` (5 %, 10 mm of a 0.2 m stroke) on
  each side: a transducer's zero offset and noise stay well inside it (the double's noise is
  20 um), while a position in mm is a thousand times too large as soon as the piston moves.
* Position scatter: the median change from one sample to the next at most
  ``MAX_MEDIAN_STEP`` (0.5 % of the stroke, 1 mm of a 0.2 m one: 1 m/s for more than half of
  the samples, which no positioning rig keeps up). A position in mm at rest is still within the
  stroke, but its noise is a thousand times larger (the double's 20 um become 20 mm).
* Pressures, low: at least ``PRESSURE_FLOOR`` (70 %) of atmospheric. An exhausted chamber
  rests at atmospheric and dips below it only while its volume grows faster than the exhaust
  refills it (the emulator never goes below 101.3 kPa over the 27 trials of the full factorial);
  a gauge reading is about 0 at rest.
* Pressures, high: at most the absolute supply plus ``SUPPLY_MARGIN`` (10 %) of it. The valve
  connects a chamber to supply at most; the emulator reaches 99.98 % of the supply at 0.6 MPa
  (701.2 kPa of 701.3 kPa, measured over the full factorial); 10 % leaves room for a regulator's
  tolerance, a closed chamber compressed by the load, and transducer error. Where the supply is
  unknown, ``UNKNOWN_SUPPLY`` (1.6 MPa gauge, the emulator's highest) bounds it.
* Rest: with the valve centred and the chambers vented (the emulator's reset state), both read
  atmospheric within ``REST_TOLERANCE`` (20 kPa: weather, and sites up to about 1.7 km).
* Velocity (when the driver sends one): over chunks of ``CHUNK`` samples (20 ms) the integral of
  the velocity must match the position's change, with a least-squares gain within
  ``VELOCITY_GAIN_TOLERANCE`` (25 %) of 1. Judged only when the piston moves faster than
  ``MIN_JUDGED_SPEED`` (10 mm/s RMS over the chunks; the double's position noise gives about
  1.4 mm/s) over a travel of at least ``MIN_JUDGED_TRAVEL`` (5 mm: a noisy transducer at rest,
  0.14 mm RMS, already reaches 10 mm/s over 20 ms chunks, but spans about 1 mm).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

ATMOSPHERE = 101_325.0  # [Pa] standard atmosphere
POSITION_MARGIN = 0.05  # of the stroke, each side
MAX_MEDIAN_STEP = 0.005  # of the stroke, per sample
MIN_SCATTER_SAMPLES = 10
PRESSURE_FLOOR = 0.7  # of atmospheric
SUPPLY_MARGIN = 0.1  # of the absolute supply
UNKNOWN_SUPPLY = 1.6e6  # [Pa gauge]
REST_TOLERANCE = 20e3  # [Pa]
CHUNK = 20  # samples
VELOCITY_GAIN_TOLERANCE = 0.25
MIN_JUDGED_SPEED = 0.01  # [m/s]
MIN_JUDGED_TRAVEL = 0.005  # [m]
MM = 1000.0  # a reading in mm is this many times the one in m


@dataclass(frozen=True)
class Limits:
    """What a rig's readings must keep to.

    Parameters
    ----------
    stroke : float
        The cylinder's stroke [m] (positions from the chamber-1 end).
    supply_pressure : float or None
        The supply pressure [Pa gauge]; None: unknown (``UNKNOWN_SUPPLY``).
    atmosphere : float
        Atmospheric pressure [Pa absolute].
    """

    stroke: float
    supply_pressure: float | None = None
    atmosphere: float = ATMOSPHERE

    @property
    def supply_absolute(self) -> float:
        """[Pa absolute]"""
        gauge = UNKNOWN_SUPPLY if self.supply_pressure is None else self.supply_pressure
        return gauge + self.atmosphere


def _kpa(pressure: float) -> str:
    return f'{pressure / 1e3:.0f} kPa'


def position_problem(limits: Limits, positions) -> str | None:
    """The reading farthest outside the stroke (with its margin), or None.

    Parameters
    ----------
    limits : Limits
    positions : array_like of float
        Positions [m] (NaN ignored).

    Returns
    -------
    str or None
        One line, e.g. ``x = 1.94 m is beyond the 0.2 m stroke: is the position in mm?``.
    """
    x = np.asarray(positions, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return None
    return _position_line(limits, float(x[np.argmax(np.maximum(x - limits.stroke, -x))]))


def _position_line(limits: Limits, worst: float) -> str | None:
    """The position rule on the finite reading [m] farthest outside the stroke."""
    stroke, margin = limits.stroke, POSITION_MARGIN * limits.stroke
    if -margin <= worst <= stroke + margin:
        return None
    if abs(worst) > 1.5 * stroke:  # far out: a unit, not an offset
        cause = 'is the position in mm?'
    elif worst > 0:  # (a position in mm crosses here first, on its way out)
        cause = 'is the position in mm, or the stroke not the cylinder\'s?'
    else:
        cause = 'is the position\'s zero at the chamber-1 end?'
    where = 'beyond' if worst > 0 else 'before the start of'
    return f'x = {worst:.3g} m is {where} the {stroke:g} m stroke: {cause}'


def scatter_problem(limits: Limits, positions) -> str | None:
    """The median change of the position between consecutive samples, against
    ``MAX_MEDIAN_STEP`` of the stroke.

    Parameters
    ----------
    limits : Limits
    positions : array_like of float
        Positions [m] of consecutive samples (NaN ignored; fewer than 10: not judged).

    Returns
    -------
    str or None
        One line, e.g. ``x changes by a median 10.5 mm from one sample to the next: is the
        position in mm?``.
    """
    x = np.asarray(positions, dtype=float)
    x = x[np.isfinite(x)]
    if x.size < MIN_SCATTER_SAMPLES:
        return None
    step = float(np.median(np.abs(np.diff(x))))
    if step <= MAX_MEDIAN_STEP * limits.stroke:
        return None
    return (f'x changes by a median {step * 1e3:.3g} mm from one sample to the next (at most '
            f'{MAX_MEDIAN_STEP * limits.stroke * 1e3:g} mm): is the position in mm?')


def pressure_problem(limits: Limits, chamber: int, pressures) -> str | None:
    """The reading of chamber ``chamber`` (1 or 2) farthest outside [floor, supply + margin].

    Parameters
    ----------
    limits : Limits
    chamber : int
        1 or 2 (for the message).
    pressures : array_like of float
        Readings [Pa absolute] (NaN ignored).

    Returns
    -------
    str or None
        One line, e.g. ``chamber 2 reads 55 kPa absolute, below atmospheric: are the pressures
        gauge?``.
    """
    p = np.asarray(pressures, dtype=float)
    p = p[np.isfinite(p)]
    if p.size == 0:
        return None
    return _pressure_line(limits, chamber, float(p.min()), float(p.max()))


def _pressure_line(limits: Limits, chamber: int, low: float, high: float) -> str | None:
    """The pressure rule on a chamber's lowest and highest finite readings [Pa absolute]."""
    if low < PRESSURE_FLOOR * limits.atmosphere:
        return (f'chamber {chamber} reads {_kpa(low)} absolute, below atmospheric '
                f'({_kpa(limits.atmosphere)}): are the pressures gauge, or not in Pa?')
    ceiling = (1.0 + SUPPLY_MARGIN) * limits.supply_absolute
    if high > ceiling:
        return (f'chamber {chamber} reads {_kpa(high)} absolute, above the supply '
                f'({_kpa(limits.supply_absolute)} absolute + {SUPPLY_MARGIN:.0%}): is the '
                'supply the one set, and the pressure in Pa?')
    return None


def rest_problems(limits: Limits, pressure_1: float, pressure_2: float) -> list[str]:
    """With the valve centred and both chambers vented, both read atmospheric.

    Parameters
    ----------
    limits : Limits
    pressure_1, pressure_2 : float
        The chambers' readings at rest [Pa absolute] (NaN: not published, not judged).

    Returns
    -------
    list of str
        One line per chamber that is off.
    """
    problems = []
    for chamber, pressure in ((1, pressure_1), (2, pressure_2)):
        if not math.isfinite(pressure) or abs(pressure - limits.atmosphere) <= REST_TOLERANCE:
            continue
        cause = ('are the pressures gauge?' if pressure < limits.atmosphere - REST_TOLERANCE
                 else 'are the chambers vented, and the pressures in Pa?')
        problems.append(f'chamber {chamber} reads {_kpa(pressure)} absolute at rest (valve '
                        f'centred, vented), not atmospheric ({_kpa(limits.atmosphere)} +- '
                        f'{_kpa(REST_TOLERANCE)}): {cause}')
    return problems


def velocity_problem(stamps_ns, positions, velocities) -> str | None:
    """The velocity against the position's derivative (see the module's notes).

    Parameters
    ----------
    stamps_ns : array_like of int
        Sample stamps [ns], increasing.
    positions, velocities : array_like of float
        [m], [m/s]; a velocity that is NaN anywhere is not judged (the contract's "absent").

    Returns
    -------
    str or None
        One line, e.g. ``velocity is 1000 times the position's derivative: is it in mm/s?``.
    """
    v = np.asarray(velocities, dtype=float)
    x = np.asarray(positions, dtype=float)
    t = np.asarray(stamps_ns, dtype=np.int64)
    chunks = (v.size - 1) // CHUNK
    if chunks < 2 or not np.all(np.isfinite(v)) or not np.all(np.isfinite(x)):
        return None
    ends = np.arange(chunks + 1) * CHUNK
    seconds = (t - t[0]) * 1e-9
    moved = np.diff(x[ends])
    span = np.diff(seconds[ends])
    steps = ((v[1:] + v[:-1]) / 2.0 * np.diff(seconds))[:ends[-1]]
    integral = np.add.reduceat(steps, ends[:-1])
    if not (np.sqrt(np.mean((moved / span) ** 2)) >= MIN_JUDGED_SPEED
            and np.ptp(x) >= MIN_JUDGED_TRAVEL):
        return None
    gain = float(np.dot(integral, moved) / np.dot(moved, moved))
    if abs(gain - 1.0) <= VELOCITY_GAIN_TOLERANCE:
        return None
    if abs(gain / MM - 1.0) <= VELOCITY_GAIN_TOLERANCE:
        cause = 'is it in mm/s?'
    elif abs(gain + 1.0) <= VELOCITY_GAIN_TOLERANCE:
        cause = 'is its sign the position\'s (+ toward the far end)?'
    else:
        cause = 'is it in m/s, and of the same sample as the position?'
    return f'velocity is {gain:.3g} times the position\'s derivative: {cause}'


def stream_problems(limits: Limits, stamps_ns, positions, velocities=None,
                    pressures=(None, None)) -> list[str]:
    """Every rule but the rest reading, on one stretch of a driver's streams.

    Parameters
    ----------
    limits : Limits
    stamps_ns, positions, velocities : array_like
        The states: stamps [ns], positions [m], velocities [m/s] (None or NaN: absent).
    pressures : tuple of (array_like or None)
        Chamber 1 and 2 readings [Pa absolute] (None: not published).

    Returns
    -------
    list of str
        One line per problem (empty: plausible).
    """
    problems = [position_problem(limits, positions) or scatter_problem(limits, positions)]
    problems += [pressure_problem(limits, chamber, values)
                 for chamber, values in enumerate(pressures, start=1) if values is not None]
    if velocities is not None and problems[0] is None:  # a unit problem of x says it already
        problems.append(velocity_problem(stamps_ns, positions, velocities))
    return [p for p in problems if p is not None]


def reading_problems(limits: Limits, position: float, pressures=(None, None)) -> list[str]:
    """``stream_problems`` of one reading, in plain floats: the same rules and lines (one
    sample has no scatter and no velocity to judge), for the experiment's check of its newest
    readings every 20 ms in the trial window, where numpy on one-element arrays costs about 20
    microseconds a check.

    Parameters
    ----------
    limits : Limits
    position : float
        [m] (NaN: not judged).
    pressures : tuple of (float or None)
        Chamber 1 and 2 [Pa absolute] (None: not published; NaN: not judged).

    Returns
    -------
    list of str
        One line per problem (empty: plausible).
    """
    problems = [_position_line(limits, position)] if math.isfinite(position) else []
    problems += [_pressure_line(limits, chamber, value, value)
                 for chamber, value in enumerate(pressures, start=1)
                 if value is not None and math.isfinite(value)]
    return [p for p in problems if p is not None]
