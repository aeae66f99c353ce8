"""Reading the trials to calibrate on (MCAP files, their metadata, the recorded commands held
onto the model's ticks) and the free parameters with their bounds from the base set; the method
is described in ``pneu_offline.calibration``."""

from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import pneu_recording as recording
from pneu_contract.contract import DEFAULT_WATCHDOG_TIMEOUT, PAPER_VALVE, ValveRange
from pneu_plant.kernel import MIN_PRESSURE
from pneu_plant.model import PARAMETER_SPECS, TICK, PlantParams

SIGNALS = ('x', 'P1', 'P2')
STATE_COLUMN = {'x': 0, 'P1': 2, 'P2': 3}  # in the plant's state vector
SIGNAL_UNITS = {'x': 'm', 'P1': 'Pa', 'P2': 'Pa'}
DEFAULT_BOUND_FACTOR = 10.0  # default bounds [start / 10, 10 start] of a positive parameter
INITIAL_RANGE = 10.0  # [noise scales] bounds of a fitted initial value around the recorded one
VALVE_KEYS = ('valve_min_voltage', 'valve_centre_voltage', 'valve_max_voltage')


class CalibrationError(ValueError):
    """Input the calibration cannot use, or a trial the model cannot follow; the message names
    the file or trial and what is wrong."""


@dataclass(frozen=True)
class FreeParameter:
    """A fitted parameter: its start value and bounds [its SI unit]."""

    name: str
    start: float
    low: float
    high: float

    @property
    def unit(self) -> str:
        return PARAMETER_SPECS[self.name].unit

    @property
    def scale(self) -> float:
        """Normalisation: the fit sees value / scale."""
        return abs(self.start) if self.start != 0.0 else self.high - self.low


@dataclass(frozen=True)
class InitialValue:
    """A fitted initial value of one trial: a signal's state at the first sample [m or Pa].

    The open-loop replay starts from the first sample, and its noise would otherwise stay in
    the whole simulated trace (a position offset, a pressure offset during choked filling) and
    bias the free parameters. Fitted, each signal's initial values cost one replay of all trials
    per Jacobian (those of all trials are perturbed together: each trial depends on its own).
    """

    signal: str
    start: float
    low: float
    high: float
    scale: float


@dataclass
class Trial:
    """One recorded trial, ready to replay.

    Attributes
    ----------
    path : Path
        The MCAP file.
    label : str
        ``trial N (file name)``, for messages.
    metadata : dict
        The ``trial`` metadata record (strings).
    factors : dict
        Factor name -> value in the factor's unit, from the metadata.
    factor_text : str
        The factors with their units, for titles (``m = 5 kg, ...``).
    params : PlantParams
        The base set with this trial's factors.
    t : ndarray
        Measured stamps [s] from the first sample.
    measured : dict
        Signal (``SIGNALS``) -> measured values [m or Pa abs], NaN where not recorded.
    voltages : ndarray
        Voltage [V, the paper's 0-5 V scale] over each 1 ms model tick.
    y0 : ndarray
        Initial state [x, v, P1, P2, spool] as recorded (the fit's start).
    initial : tuple of InitialValue
        The entries of ``y0`` that are fitted (those of the recorded signals).
    valve : ValveRange
        The voltage range [V] of the recorded commands.
    incomplete : str or None
        Why the recording is partial (``recording.check_complete``); it is fitted on the
        samples it has.
    """

    path: Path
    label: str
    metadata: dict
    factors: dict
    factor_text: str
    params: PlantParams
    t: np.ndarray
    measured: dict
    voltages: np.ndarray
    y0: np.ndarray
    initial: tuple
    valve: ValveRange
    incomplete: str | None = None

    def masks(self) -> dict:
        """Where each signal was recorded.

        Returns
        -------
        dict
            Signal (``SIGNALS``) -> boolean array over the samples, true where it was recorded.
        """
        return {s: np.isfinite(self.measured[s]) for s in SIGNALS}

    def state0(self, values) -> np.ndarray:
        """``y0`` with the fitted initial values ``values``.

        Parameters
        ----------
        values : sequence of float
            One per ``initial`` entry, its signal's value [m or Pa abs].

        Returns
        -------
        ndarray
            The initial state [x m, v m/s, P1 Pa, P2 Pa, spool opening 1].
        """
        y0 = self.y0.copy()
        for entry, value in zip(self.initial, values, strict=True):
            y0[STATE_COLUMN[entry.signal]] = value
        return y0


# -- reading trials ---------------------------------------------------------------------------
def tick_voltages(t, u, n_ticks: int, delay: float = 0.0, centre: float = PAPER_VALVE.centre,
                  watchdog_timeout: float = DEFAULT_WATCHDOG_TIMEOUT) -> np.ndarray:
    """Zero-order hold of recorded commands onto ``n_ticks`` model ticks of 1 ms.

    Parameters
    ----------
    t : array
        Stamps [s, from the first sample, increasing] of the states the commands answer.
    u : array
        Command voltage [V] answering each stamp (NaN: none answered it).
    n_ticks : int
        Ticks to fill; tick k spans [k, k + 1) * 1 ms.
    delay : float
        From a state's stamp to its command taking effect [s].
    centre : float
        Voltage [V] that centres the valve: before the first command and after a gap longer
        than ``watchdog_timeout``.
    watchdog_timeout : float
        The driver contract's watchdog timeout [s]: a command older than this at a tick's
        midpoint no longer holds.

    Returns
    -------
    ndarray
        The voltage [V] in effect at each tick's midpoint.
    """
    t, u = np.asarray(t, dtype=float), np.asarray(u, dtype=float)
    valid = np.isfinite(u)
    applied, held = t[valid] + delay, u[valid]
    midpoints = (np.arange(n_ticks) + 0.5) * TICK
    index = np.searchsorted(applied, midpoints, side='right') - 1
    voltages = np.full(n_ticks, float(centre))
    live = index >= 0
    live[live] = midpoints[live] - applied[index[live]] <= watchdog_timeout
    voltages[live] = held[index[live]]
    return voltages


def _metadata_number(metadata: dict, key: str, path: Path) -> float:
    try:
        value = float(metadata[key])
    except KeyError:
        raise CalibrationError(f'{path}: the trial metadata has no {key!r} (keys: '
                               f'{sorted(metadata)})') from None
    except (TypeError, ValueError):
        raise CalibrationError(f'{path}: trial metadata {key} = {metadata[key]!r} is not a '
                               'number') from None
    if not math.isfinite(value):
        raise CalibrationError(f'{path}: trial metadata {key} = {metadata[key]!r} is not finite')
    return value


def _valve_range(metadata: dict, path: Path) -> ValveRange:
    defaults = (PAPER_VALVE.minimum, PAPER_VALVE.centre, PAPER_VALVE.maximum)
    voltages = [_metadata_number(metadata, key, path) if key in metadata else default
                for key, default in zip(VALVE_KEYS, defaults, strict=True)]
    try:
        return ValveRange(*voltages)
    except ValueError as error:
        raise CalibrationError(f'{path}: {error}') from None


def _initial_values(measured: dict, y0: np.ndarray, stroke: float, noise: dict) -> tuple:
    """An ``InitialValue`` per recorded signal: start at its first recorded value, bounds
    ``INITIAL_RANGE`` noise scales either side (inside the stroke, above vacuum)."""
    entries = []
    for signal in SIGNALS:
        values = measured[signal][np.isfinite(measured[signal])]
        if not values.size:
            continue
        spread = INITIAL_RANGE * noise[signal]
        start = float(y0[STATE_COLUMN[signal]])
        low, high = start - spread, start + spread
        if signal == 'x':
            low, high = max(low, 0.0), min(high, stroke)
        else:
            low = max(low, MIN_PRESSURE)
        entries.append(InitialValue(signal, start, low, high, noise[signal]))
    return tuple(entries)


def load_trial(path, base: PlantParams, factors, noise: dict,
               command_delay: float = 0.0) -> Trial:
    """Read one trial file and prepare its open-loop replay (see the package docstring).

    Parameters
    ----------
    path : path-like
        The trial's MCAP file.
    base : PlantParams
        The base set; the trial's factors replace their values.
    factors : sequence of pneu_analysis.design.Factor
        The design's factors; their values [the factor's unit] come from the file's ``trial``
        metadata and are converted to SI with ``to_si``.
    noise : dict
        Signal -> noise scale [m or Pa] (the bounds of the fitted initial values).
    command_delay : float
        From a state's stamp to the command answering it taking effect [s].

    Returns
    -------
    Trial
        The trial, its commands held onto the 1 ms ticks [V, the paper's 0-5 V scale].

    Raises
    ------
    CalibrationError
        Naming the file: no metadata record, a factor missing or not a number, factors that
        make no valid plant, fewer than 2 samples, no valve commands, no first position.
    """
    path = Path(path)
    try:
        metadata, arrays = recording.read_trial(path)
    except recording.RecordingError as error:
        raise CalibrationError(str(error)) from None
    if not metadata:
        raise CalibrationError(f'{path}: no trial metadata record (the experiment writes one '
                               'with the trial\'s factors)')
    values = {f.name: _metadata_number(metadata, f.name, path) for f in factors}
    label = f'trial {metadata.get("trial", "?")} ({path.name})'
    try:
        params = dataclasses.replace(base, **{f.parameter: values[f.name] * f.to_si
                                              for f in factors})
    except (TypeError, ValueError) as error:
        raise CalibrationError(f'{path}: the trial\'s factors are not a valid plant: '
                               f'{error}') from None
    valve = _valve_range(metadata, path)
    t, u = np.asarray(arrays['t'], dtype=float), np.asarray(arrays['u'], dtype=float)
    if t.size < 2:
        raise CalibrationError(f'{path}: {t.size} state sample(s): nothing to fit')
    if not np.any(np.isfinite(u)):
        raise CalibrationError(f'{path}: no valve commands recorded (valve/command): there is '
                               'nothing to replay')
    measured = {s: np.asarray(arrays[s], dtype=float) for s in SIGNALS}
    if not math.isfinite(measured['x'][0]):
        raise CalibrationError(f'{path}: the first sample has no position')
    incomplete = recording.check_complete(metadata, arrays)
    t = t - t[0]
    commands = np.array([valve.convert(v, PAPER_VALVE) if math.isfinite(v) else math.nan
                         for v in u])
    n_ticks = max(int(math.ceil(t[-1] / TICK - 1e-6)), 1)
    voltages = tick_voltages(t, commands, n_ticks, command_delay)
    velocity = float(arrays['v'][0]) if math.isfinite(arrays['v'][0]) else 0.0
    pressures = []
    for signal, initial in zip(('P1', 'P2'), params.initial_pressures(), strict=True):
        recorded = measured[signal][np.isfinite(measured[signal])]
        pressures.append(float(recorded[0]) if recorded.size else initial)
    y0 = np.array([min(max(float(measured['x'][0]), 0.0), params.stroke), velocity, *pressures,
                   0.0])
    initial = _initial_values(measured, y0, params.stroke, noise)
    factor_text = ', '.join(f'{f.name} = {values[f.name]:g} {f.unit}' for f in factors)
    return Trial(path, label, metadata, values, factor_text, params, t, measured, voltages, y0,
                 initial, valve, incomplete)


def check_recording(trial: Trial, noise: dict) -> None:
    """Refuse a recording that lies outside what the model can represent.

    Parameters
    ----------
    trial : Trial
        The trial (``load_trial``).
    noise : dict
        Signal -> noise scale [m or Pa]; the position may pass the stroke by 5 noise scales.

    Raises
    ------
    CalibrationError
        A recorded position beyond the stroke [m], or a chamber pressure at or below 0 Pa (not
        absolute).
    """
    x = trial.measured['x'][np.isfinite(trial.measured['x'])]
    stroke, margin = trial.params.stroke, 5.0 * noise['x']
    if x.min() < -margin or x.max() > stroke + margin:
        beyond = max(-x.min(), x.max() - stroke)
        raise CalibrationError(
            f'{trial.label}: the recorded position spans [{x.min():.6g}, {x.max():.6g}] m, '
            f'{beyond:.3g} m beyond the model\'s stroke [0, {stroke:g}] m: the model cannot '
            'follow it (check stroke and the transducer\'s zero)')
    for signal in ('P1', 'P2'):
        values = trial.measured[signal][np.isfinite(trial.measured[signal])]
        if values.size and values.min() <= 0.0:
            raise CalibrationError(
                f'{trial.label}: recorded {signal} goes down to {values.min():.6g} Pa: chamber '
                'pressures must be absolute [Pa] (a gauge reading?)')



# -- the free parameters ----------------------------------------------------------------------
def free_parameters(names, base: PlantParams, factors, bounds=None) -> list[FreeParameter]:
    """Check the names to fit and give each its start value and bounds (package docstring).

    Parameters
    ----------
    names : sequence of str
        The PlantParams names to fit (at least one, each once).
    base : PlantParams
        The base set: the start values [SI].
    factors : sequence of pneu_analysis.design.Factor
        The design's factors, which cannot be fitted.
    bounds : dict, optional
        Name -> (low, high) [SI] replacing the default bounds (``parse_bounds``).

    Returns
    -------
    list of FreeParameter
        In the order of ``names``: start [SI] (clamped into the bounds) and bounds [SI], the
        latter narrowed by the cross-parameter rules.

    Raises
    ------
    CalibrationError
        An unknown name (with the closest known one), a factor, a whole number or a choice,
        bounds of a parameter not fitted, two parameters of one cross rule, or no room left
        between the bounds.
    """
    bounds = dict(bounds or {})
    set_by_trial = {f.parameter: f.name for f in factors}
    factor_names = {f.name: f.parameter for f in factors}
    if len(set(names)) != len(names):
        raise CalibrationError(f'--free names a parameter twice: {list(names)}')
    if not names:
        raise CalibrationError('--free: name at least one parameter to fit')
    free = []
    for name in names:
        if name in factor_names:
            raise CalibrationError(f'--free {name}: {name} is a factor ({factor_names[name]}) '
                                   'that each trial sets from its metadata, not a rig constant')
        spec = PARAMETER_SPECS.get(name)
        if spec is None:
            close = difflib.get_close_matches(name, list(PARAMETER_SPECS), n=1)
            hint = f'; did you mean {close[0]!r}?' if close else ''
            raise CalibrationError(f'--free {name}: not a plant parameter{hint}')
        if name in set_by_trial:
            raise CalibrationError(f'--free {name}: a factor ({set_by_trial[name]}) that each '
                                   'trial sets from its metadata, not a rig constant')
        if spec.choices or spec.integer:
            kind = f'one of {list(spec.choices)}' if spec.choices else 'a whole number'
            raise CalibrationError(f'--free {name}: {kind}, not a real number that can be '
                                   'fitted')
        start = float(getattr(base, name))
        low, high = spec.low, spec.high
        if spec.low >= 0.0 and start > 0.0:
            low = max(low, start / DEFAULT_BOUND_FACTOR)
            high = min(high, start * DEFAULT_BOUND_FACTOR)
        if name in bounds:
            low, high = bounds.pop(name)
        free.append(FreeParameter(name, start, low, high))
    if bounds:
        raise CalibrationError(f'--bounds {sorted(bounds)}: not among the --free parameters '
                               f'{list(names)}')
    free = _cross_rule_bounds(free, base)
    return [dataclasses.replace(p, start=min(max(p.start, p.low), p.high)) for p in free]


def _cross_rule_bounds(free: list[FreeParameter], base: PlantParams) -> list[FreeParameter]:
    """Narrow the bounds so that every point of the box passes ``validate``'s cross rules."""
    names = {p.name for p in free}
    # (lower, upper): the lower's value must stay at or below the upper's.
    for lower, upper, strict in (('coulomb_friction', 'breakaway_force', False),
                                 ('critical_pressure_ratio', 'laminar_pressure_ratio', True)):
        if lower in names and upper in names:
            raise CalibrationError(f'--free {lower},{upper}: fit one of them at a time '
                                   f'({lower} must stay below {upper}, which a box of bounds '
                                   'cannot express)')
        margin = 1e-9 if strict else 0.0
        for index, p in enumerate(free):
            if p.name == lower:
                limit = getattr(base, upper) * (1.0 - margin)
                free[index] = dataclasses.replace(p, high=min(p.high, limit))
            elif p.name == upper:
                limit = getattr(base, lower) * (1.0 + margin)
                free[index] = dataclasses.replace(p, low=max(p.low, limit))
    for p in free:
        if not p.low < p.high:
            raise CalibrationError(f'{p.name}: no room to fit it: bounds [{p.low:g}, {p.high:g}] '
                                   f'{p.unit} (after the rules of the other parameters)')
    return free


def parse_bounds(items) -> dict:
    """The ``--bounds`` items, checked against each parameter's allowed range.

    Parameters
    ----------
    items : list of str or None
        ``NAME=LOW:HIGH`` items [SI units of the parameter].

    Returns
    -------
    dict
        {name: (low, high)} [SI].

    Raises
    ------
    CalibrationError
        An item not of that form, LOW not below HIGH, or bounds outside the range.
    """
    bounds = {}
    for item in items or []:
        name, _, text = item.partition('=')
        low_text, separator, high_text = text.partition(':')
        try:
            low, high = float(low_text), float(high_text)
        except ValueError:
            low = high = math.nan
        if not separator or not (math.isfinite(low) and math.isfinite(high)) or low >= high:
            raise CalibrationError(f'--bounds {item!r}: expected NAME=LOW:HIGH with finite '
                                   'LOW < HIGH in SI units')
        spec = PARAMETER_SPECS.get(name)
        if spec is not None and not spec.choices and not (spec.low <= low and high <= spec.high):
            raise CalibrationError(f'--bounds {item!r}: {name} must stay within its allowed range '
                                   f'[{spec.low:g}, {spec.high:g}] {spec.unit}')
        bounds[name] = (low, high)
    return bounds

