"""``ros2 run pneu_offline calibrate``: fit plant parameters to recorded trials (the rig's
digital twin), ROS-free: the recorded valve commands are replayed open loop through the compiled
plant kernel and the free parameters are fitted to the recorded position and chamber pressures.

    calibrate --mcap DIR [DIR_OR_FILE ...] --free NAME[,NAME...] --out DIR
              [--plant-params YAML] [--factors YAML] [--bounds NAME=LOW:HIGH ...]
              [--position-noise M] [--pressure-noise PA] [--command-delay S]
              [--max-residual K]

Writes into ``--out``: ``calibrated.yaml`` (a ROS 2 parameters file: the base set with the fitted
values, for ``ros2 run pneu_plant plant --ros-args --params-file`` and ``batch
--plant-params``), ``calibration.json`` (values, standard errors, correlations, residuals,
inputs), ``calibration.html`` and one ``calibration_<file>.png`` per trial beside it. Bad input:
``calibrate: <message>`` on stderr, exit status 2, nothing in ``--out`` touched.

Method (each a documented choice):

* Trials. Each MCAP file is one trial; its ``trial`` metadata record gives the factors (in the
  units of the factors file, converted with its ``to_si``) and the valve's voltage range
  (``valve_min_voltage``/``valve_centre_voltage``/``valve_max_voltage``, default the paper's
  0/2.5/5 V). The model starts from the first sample (position, velocity, both pressures; a
  pressure never recorded comes from the parameters' initial state, an unrecorded velocity is
  0: the trial starts at rest). The recorded position and pressures there are fitted with the
  parameters (within 10 noise scales): replayed open loop, the noise of that one sample would
  stay in the whole trace (a position offset, a pressure offset while the chamber fills choked)
  and bias the parameters.
* Commands onto the model's 1 ms ticks. A command carries the stamp of the state it answers; it
  takes effect ``--command-delay`` later (default 0) and is held until the next one (zero-order
  hold, clamped to the valve's range as the driver's gate clamps it). Tick k, [k, k + 1) ms
  after the first sample, gets the command in effect at its midpoint. In lockstep a command
  drives exactly the tick after the state it answers, and so it does in realtime when it
  arrives within that tick (the emulator applies the held command at the next tick boundary),
  so delay 0 replays the emulator exactly; a physical driver applies a command on arrival, so
  give its median loop latency (its diagnostics report it): the midpoint rule then places each
  change within half a tick, unbiased. A command gap longer than the driver contract's watchdog
  timeout centres the valve, as every driver does.
* The model is compared with the measurements at the measured stamps (states linearly
  interpolated between ticks), so recordings of a physical rig (no 1 ms grid, dropped samples)
  need no resampling of the measurements.
* Residuals: model minus measurement, each divided by its signal's noise scale
  (``--position-noise``, ``--pressure-noise``: transducer noise, or the agreement one expects of
  the model), for x, P1 and P2 at every recorded sample of every trial. Loss: soft L1 with
  f_scale = 3 noise scales (quadratic inside, linear beyond), so the samples of a trial that
  hits an end stop or a saturated transducer the model does not reproduce cannot dominate.
* Parameters are fitted normalised (value / start value, or / bound width when the start is 0)
  inside bounds: the parameter's ``ParameterSpec`` range, for a positive start value narrowed to
  [start / 10, 10 start] (a calibration corrects a physically consistent base set, it does not
  search decades), unless ``--bounds`` sets them (within the ParameterSpec range), and narrowed
  by the cross-parameter rules of ``pneu_plant.params.validate``. Friction and valve values are
  those at their reference bores (``pneu_plant.params``): every trial's bore scales them.
* Standard errors: covariance s^2 (J^T J)^-1 from the (loss-weighted) Jacobian J of the
  normalised residuals at the optimum (SVD pseudo-inverse; a rank-deficient J leaves the
  parameters unidentified: infinite errors), s^2 = 2 cost / (n - p), the residual variance per
  degree of freedom, so errors stay honest when a noise scale is mis-stated. They assume
  independent residuals: the time-correlated model error of a physical rig makes them a lower
  bound.
* A trial the model cannot follow is an error: a recorded position outside the stroke, a
  pressure that is not absolute, a residual RMS above ``--max-residual`` noise scales after the
  fit, or a simulation that leaves the physical range.
"""

from __future__ import annotations

import argparse
import dataclasses
import difflib
import html
import json
import math
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from numba import njit, prange
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix

from pneu_analysis.design import paper_factors, read_factors
from pneu_contract.contract import DEFAULT_WATCHDOG_TIMEOUT, PAPER_VALVE, ValveRange
from pneu_plant import kernel
from pneu_plant.kernel import MIN_PRESSURE
from pneu_plant.model import PARAMETER_SPECS, TICK, PlantParams
from pneu_recording import recording

SIGNALS = ('x', 'P1', 'P2')
STATE_COLUMN = {'x': 0, 'P1': 2, 'P2': 3}  # in the plant's state vector
SIGNAL_UNITS = {'x': 'm', 'P1': 'Pa', 'P2': 'Pa'}
# A 0.2 m position transducer of 0.01 % FS, a 1 MPa pressure transducer of 0.1 % FS.
DEFAULT_POSITION_NOISE = 20e-6  # [m]
DEFAULT_PRESSURE_NOISE = 1.0e3  # [Pa]
LOSS = 'soft_l1'
LOSS_SCALE = 3.0  # [noise scales] where the soft-L1 loss turns from quadratic to linear
DEFAULT_MAX_RESIDUAL = 10.0  # [noise scales] per trial and signal, after the fit
DEFAULT_BOUND_FACTOR = 10.0  # default bounds [start / 10, 10 start] of a positive parameter
INITIAL_RANGE = 10.0  # [noise scales] bounds of a fitted initial value around the recorded one
# Finite-difference step of the Jacobian, relative to the normalised unknowns: far above rounding,
# so the timing of the stepper's events (stick/slip, stops), which makes the residuals only
# piecewise smooth, perturbs the differences less than at scipy's default 1.5e-8; below the
# standard errors (1e-5 to 1e-4 relative in the tests), so J is the slope at the optimum. On the
# tests' recordings 1e-3, 1e-5 and the default give the same estimates within 0.1 standard
# errors; 1e-5 reached the lowest cost.
DIFF_STEP = 1.0e-5
# The simulation has left the physical range when a chamber pressure drops below this fraction
# of atmospheric pressure (the valve only vents to atmosphere) or rises above this multiple of
# the supply pressure (absolute; compression by the moving load stays well below it).
VACUUM_FRACTION = 0.01
OVERPRESSURE_FACTOR = 3.0
OUTPUT_FILES = ('calibrated.yaml', 'calibration.json', 'calibration.html')
FIGURE_GLOB = 'calibration_*.png'
VALVE_KEYS = ('valve_min_voltage', 'valve_centre_voltage', 'valve_max_voltage')

EXAMPLES = """examples:
  # viscous friction and valve conductance from the recorded experiment
  ros2 run pneu_offline calibrate --mcap results/mcap \\
      --free viscous_friction,sonic_conductance --out results/calibration
  # starting from another base set, bounds of one parameter set, a physical driver's
  # 0.6 ms median loop latency
  ros2 run pneu_offline calibrate --mcap rig/mcap --plant-params my_rig.yaml \\
      --free viscous_friction,coulomb_friction --bounds coulomb_friction=1:10 \\
      --command-delay 0.0006 --out rig/calibration
  # then use the calibrated set
  ros2 run pneu_offline batch --plant-params results/calibration/calibrated.yaml
  ros2 run pneu_plant plant --ros-args --params-file results/calibration/calibrated.yaml
"""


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
        """Signal -> the samples where it was recorded."""
        return {s: np.isfinite(self.measured[s]) for s in SIGNALS}

    def state0(self, values) -> np.ndarray:
        """``y0`` with the fitted initial values ``values`` (one per ``initial``)."""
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
        than ``watchdog_timeout`` [s].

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
    """Read one trial file and prepare its open-loop replay (see the module docstring).

    ``factors``: the design's factors (``pneu_analysis.design.Factor``); their values come
    from the file's ``trial`` metadata. ``noise``: signal -> noise scale [m or Pa] (the bounds
    of the fitted initial values). CalibrationError naming the file for anything missing.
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
    """CalibrationError if the recording lies outside what the model can represent."""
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


# -- the model ----------------------------------------------------------------------------------
@njit(cache=True, parallel=True)
def _replay_many(packed, y0, voltages, lengths, out):
    # The trials are independent: one per thread, each through the plant's own open-loop
    # stepper (the arithmetic, and so the result, does not depend on the thread count).
    for trial in prange(packed.shape[0]):
        n = lengths[trial]
        kernel.run_open_loop(packed[trial], y0[trial], voltages[trial, :n], out[trial, 1:n + 1])


def simulate_many(trials, params, states0=None) -> list[np.ndarray]:
    """The model's states at every tick of each trial, replayed open loop in parallel.

    Parameters
    ----------
    trials : list of Trial
    params : list of PlantParams
        One per trial.
    states0 : list of ndarray, optional
        Initial states [x, v, P1, P2, spool] (default: the recorded ones).

    Returns
    -------
    list of ndarray
        Per trial an array (ticks + 1, 5): row k is the state k * 1 ms after the first sample.
    """
    states0 = [t.y0 for t in trials] if states0 is None else states0
    lengths = np.array([t.voltages.size for t in trials])
    voltages = np.zeros((len(trials), lengths.max()))
    out = np.empty((len(trials), lengths.max() + 1, kernel.N_STATES))
    for index, trial in enumerate(trials):
        voltages[index, :lengths[index]] = trial.voltages
        out[index, 0] = states0[index]
    _replay_many(np.array([p.kernel_array() for p in params]), np.array(states0), voltages,
                 lengths, out)
    return [out[index, :n + 1] for index, n in enumerate(lengths)]


def at_samples(trial: Trial, states: np.ndarray) -> dict:
    """The model's signals at the measured stamps (linear between ticks): signal -> array."""
    grid = np.arange(states.shape[0]) * TICK
    return {s: np.interp(trial.t, grid, states[:, STATE_COLUMN[s]]) for s in SIGNALS}


def trial_residuals(trial: Trial, states: np.ndarray, noise: dict, masks: dict) -> np.ndarray:
    """Model (``states``, from ``simulate_many``) minus measurement over each signal's noise
    scale, at the recorded samples."""
    model = at_samples(trial, states)
    return np.concatenate([(model[s][masks[s]] - trial.measured[s][masks[s]]) / noise[s]
                           for s in SIGNALS])


# -- the free parameters ----------------------------------------------------------------------
def free_parameters(names, base: PlantParams, factors, bounds=None) -> list[FreeParameter]:
    """Check the names to fit and give each its start value and bounds (module docstring).

    ``bounds``: name -> (low, high) [SI] narrowing the defaults. CalibrationError for an unknown
    name (with the closest known one), a parameter that is not a real number, or a factor.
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
    """``NAME=LOW:HIGH`` items -> {name: (low, high)}, checked against the parameter's range."""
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


# -- the fit ----------------------------------------------------------------------------------
@dataclass
class Fit:
    """Result of ``fit``: values and errors [SI units of each parameter] and the optimiser's
    account.

    ``standard_errors`` is None for a parameter at a bound (no error estimate there) and inf
    for all when the data do not identify them (``identifiable`` false). ``initial_states``:
    per trial, the fitted initial state [x, v, P1, P2, spool]; ``initial_errors``: per trial,
    signal -> standard error [m or Pa] of its fitted initial value.
    """

    free: list
    values: dict
    standard_errors: dict
    correlation: np.ndarray
    identifiable: bool
    at_bound: dict
    initial_states: list
    initial_errors: list
    cost: float
    residual_variance: float
    n_residuals: int
    nfev: int
    njev: int
    message: str
    seconds: float


def fit(trials, free, noise: dict) -> Fit:
    """Fit ``free`` (FreeParameter list) and each trial's initial values to all ``trials`` at
    once; ``noise``: signal -> noise scale [m or Pa]. See the module docstring for the loss,
    scaling and standard errors.

    Unknowns z, each the normalised value (value - origin) / scale: the free parameters (origin
    0, scale ``FreeParameter.scale``), then per trial its initial values (origin the recorded
    value, scale the noise scale). A trial's residuals depend on the free parameters and on its
    own initial values only; the Jacobian's sparsity says so, and the finite differences perturb
    one initial value of every trial at once.
    """
    masks = [trial.masks() for trial in trials]
    rows = [sum(int(mask[s].sum()) for s in SIGNALS) for mask in masks]
    origin = [0.0] * len(free) + [e.start for trial in trials for e in trial.initial]
    scale = [p.scale for p in free] + [e.scale for trial in trials for e in trial.initial]
    low = [p.low for p in free] + [e.low for trial in trials for e in trial.initial]
    high = [p.high for p in free] + [e.high for trial in trials for e in trial.initial]
    start = [p.start for p in free] + [e.start for trial in trials for e in trial.initial]
    origin, scale = np.array(origin), np.array(scale)
    p = len(free)
    columns, offset = [], p  # per trial, the columns of its initial values
    for trial in trials:
        columns.append(np.arange(offset, offset + len(trial.initial)))
        offset += len(trial.initial)
    sparsity = lil_matrix((sum(rows), offset), dtype=int)
    row = 0
    for trial_rows, trial_columns in zip(rows, columns, strict=True):
        sparsity[row:row + trial_rows, :p] = 1
        for column in trial_columns:
            sparsity[row:row + trial_rows, column] = 1
        row += trial_rows

    def unpack(z):
        values = origin + z * scale
        named = {q.name: float(v) for q, v in zip(free, values[:p], strict=True)}
        return named, [trial.state0(values[c]) for trial, c in zip(trials, columns, strict=True)]

    def residuals(z):
        named, states0 = unpack(z)
        simulated = simulate_many(trials, [dataclasses.replace(t.params, **named)
                                           for t in trials], states0)
        for trial, states in zip(trials, simulated, strict=True):
            if not np.all(np.isfinite(states)):
                raise CalibrationError(f'{trial.label}: the simulation is not finite at '
                                       + ', '.join(f'{k} = {v:.6g}' for k, v in named.items()))
        return np.concatenate([trial_residuals(trial, states, noise, mask) for trial, states, mask
                               in zip(trials, simulated, masks, strict=True)])

    started = time.perf_counter()
    z0 = (np.array(start) - origin) / scale
    result = least_squares(residuals, z0, bounds=((np.array(low) - origin) / scale,
                                                  (np.array(high) - origin) / scale),
                           x_scale=1.0, loss=LOSS, f_scale=LOSS_SCALE, diff_step=DIFF_STEP,
                           jac_sparsity=sparsity.tocsr(), method='trf')
    seconds = time.perf_counter() - started
    named, states0 = unpack(result.x)
    n = result.fun.size
    residual_variance = 2.0 * result.cost / max(n - offset, 1)
    # Covariance of the unknowns not held by a bound (a bound fixes its unknown).
    jacobian = result.jac.toarray() if hasattr(result.jac, 'toarray') else result.jac
    inside = result.active_mask == 0
    _, singular, vt = np.linalg.svd(jacobian[:, inside], full_matrices=False)
    threshold = np.finfo(float).eps * max(jacobian.shape) * (singular[0] if singular.size else 0)
    identifiable = bool(singular.size and singular[0] > 0.0 and np.all(singular > threshold))
    errors = np.full(offset, math.nan)
    covariance = np.full((offset, offset), math.nan)
    if identifiable:
        block = (vt.T / singular ** 2) @ vt * residual_variance
        block *= np.outer(scale[inside], scale[inside])
        covariance[np.ix_(inside, inside)] = block
        errors[inside] = np.sqrt(np.diag(block))
    elif singular.size:
        errors[inside] = math.inf
    correlation = covariance[:p, :p] / np.outer(errors[:p], errors[:p])
    return Fit(free=list(free), values=named,
               standard_errors={q.name: (None if math.isnan(e) else float(e))
                                for q, e in zip(free, errors[:p], strict=True)},
               correlation=correlation, identifiable=identifiable,
               at_bound={q.name: bool(a) for q, a in zip(free, result.active_mask[:p],
                                                         strict=True)},
               initial_states=states0,
               initial_errors=[{e.signal: (None if math.isnan(errors[c]) else float(errors[c]))
                                for e, c in zip(trial.initial, cols, strict=True)}
                               for trial, cols in zip(trials, columns, strict=True)],
               cost=float(result.cost), residual_variance=float(residual_variance),
               n_residuals=int(n), nfev=int(result.nfev), njev=int(result.njev or 0),
               message=str(result.message), seconds=seconds)


def trial_summary(trial: Trial, states: np.ndarray) -> dict:
    """Residual RMS per signal [m, Pa] of the model's ``states`` (from ``simulate_many``), with
    the states and the model at the samples."""
    model = at_samples(trial, states)
    rms = {}
    for signal in SIGNALS:
        mask = np.isfinite(trial.measured[signal])
        rms[signal] = (float(np.sqrt(np.mean((model[signal][mask]
                                              - trial.measured[signal][mask]) ** 2)))
                       if mask.any() else None)
    return {'rms': rms, 'states': states, 'model': model}


def check_followed(trial: Trial, params: PlantParams, summary: dict, noise: dict,
                   max_residual: float) -> None:
    """CalibrationError if the fitted model leaves the physical range or misses ``trial`` by
    more than ``max_residual`` noise scales (RMS)."""
    states = summary['states']
    if not np.all(np.isfinite(states)):
        raise CalibrationError(f'{trial.label}: the fitted model\'s simulation is not finite')
    for signal, column in (('P1', 2), ('P2', 3)):
        low, high = states[:, column].min(), states[:, column].max()
        floor = VACUUM_FRACTION * params.atmospheric_pressure
        ceiling = OVERPRESSURE_FACTOR * params.supply_pressure_absolute
        if low < floor:
            raise CalibrationError(f'{trial.label}: the simulated {signal} drops to {low:.4g} Pa, '
                                   f'{floor - low:.4g} Pa below {VACUUM_FRACTION:g} x atmospheric '
                                   'pressure: the model leaves the physical range')
        if high > ceiling:
            raise CalibrationError(f'{trial.label}: the simulated {signal} reaches {high:.4g} Pa, '
                                   f'{high / params.supply_pressure_absolute:.3g} x the supply '
                                   'pressure (absolute): the model leaves the physical range')
    for signal, rms in summary['rms'].items():
        if rms is not None and rms > max_residual * noise[signal]:
            raise CalibrationError(
                f'{trial.label}: the model cannot follow it: {signal} residual RMS {rms:.4g} '
                f'{SIGNAL_UNITS[signal]} after the fit is {rms / noise[signal]:.1f} noise scales '
                f'({noise[signal]:g} {SIGNAL_UNITS[signal]}), above --max-residual '
                f'{max_residual:g}')


# -- outputs ----------------------------------------------------------------------------------
def parameters_yaml(params: PlantParams, fitted: Fit, files) -> str:
    """``calibrated.yaml``: a ROS 2 parameters file with every PlantParams field.

    The factors in it are the base set's (the design centre by default): harmless, since the
    experiment and ``batch`` set them per trial, and they keep the file a complete base set.
    """
    lines = ['# Plant parameters calibrated by `ros2 run pneu_offline calibrate` on '
             f'{len(files)} trial(s):']
    lines += [f'#   {f}' for f in files]
    for p in fitted.free:
        error = fitted.standard_errors[p.name]
        error = 'at a bound' if error is None else f'+- {error:.2g} {p.unit} (1 standard error)'
        lines.append(f'# fitted: {p.name} = {fitted.values[p.name]:.6g} {p.unit}, {error}; start '
                     f'{p.start:.6g}')
    lines.append('# Everything else is the base set; the factors (load_mass, supply_pressure, '
                 'bore) are set per trial by the experiment and batch.')
    document = {'/**': {'ros__parameters': params.to_ros_parameters()}}
    return '\n'.join(lines) + '\n' + yaml.safe_dump(document, sort_keys=False)


def trial_figure(trial: Trial, start: dict, fitted: dict, path: Path) -> None:
    """Measured, start and fitted x, P1, P2 of one trial (PNG)."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True)
    scale = {'x': (1e3, 'x [mm]'), 'P1': (1e-3, 'P1 [kPa abs]'), 'P2': (1e-3, 'P2 [kPa abs]')}
    for axis, signal in zip(axes, SIGNALS, strict=True):
        factor, label = scale[signal]
        axis.plot(trial.t, trial.measured[signal] * factor, '.', ms=1.5, color='0.55',
                  label='measured')
        axis.plot(trial.t, start['model'][signal] * factor, '--', lw=0.9, color='tab:orange',
                  label='start values')
        axis.plot(trial.t, fitted['model'][signal] * factor, lw=1.0, color='tab:blue',
                  label='fitted')
        axis.set_ylabel(label)
    axes[0].legend(fontsize=8, loc='best')
    axes[-1].set_xlabel('time from the first sample [s]')
    figure.suptitle(f'{trial.label}: {trial.factor_text}')
    figure.tight_layout()
    figure.savefig(path, dpi=90)
    plt.close(figure)


def _cell(value) -> str:
    if value is None:
        return ''
    if isinstance(value, float):
        return html.escape(f'{value:.5g}')
    return html.escape(str(value))


def _table(rows, columns) -> str:
    head = ''.join(f'<th>{html.escape(c)}</th>' for c in columns)
    body = ''.join('<tr>' + ''.join(f'<td>{_cell(row.get(c))}</td>' for c in columns) + '</tr>'
                   for row in rows)
    return f'<table><tr>{head}</tr>{body}</table>'


def report_html(result: dict, figures: list[str]) -> str:
    """``calibration.html``: the fit in tables, the traces as the PNGs beside it."""
    parameters = [{'parameter': name, 'value': entry['value'],
                   'standard error': entry['standard_error'], 'unit': entry['unit'],
                   'start': entry['start'], 'low': entry['low'], 'high': entry['high'],
                   'at bound': 'yes' if entry['at_bound'] else ''}
                  for name, entry in result['parameters'].items()]
    names = result['correlation']['names']
    correlation = [{'': a, **{b: result['correlation']['matrix'][i][j]
                              for j, b in enumerate(names)}} for i, a in enumerate(names)]
    trials = [{'trial': t['label'], 'factors': t['factor_text'],
               **{f'{s} RMS start': t['residual_rms_start'][s] for s in SIGNALS},
               **{f'{s} RMS fitted': t['residual_rms'][s] for s in SIGNALS}}
              for t in result['trials']]
    inputs = result['inputs']
    parts = [
        '<!DOCTYPE html><html><head><meta charset="utf-8"><title>pneu-rig calibration</title>',
        '<style>body{font-family:sans-serif;max-width:1100px;margin:auto}table{border-collapse:'
        'collapse;margin:8px 0}td,th{border:1px solid #bbb;padding:2px 6px;text-align:right}'
        'img{max-width:100%}</style></head><body>',
        '<h1>Servo-pneumatic rig: calibration of the plant model</h1>',
        f'<p>{len(result["trials"])} trial(s), {result["n_residuals"]} residuals; base set '
        f'{html.escape(str(inputs["plant_params"]))}; free: '
        f'{html.escape(", ".join(inputs["free"]))}.</p>',
        '<h2>Fitted parameters</h2>', _table(parameters, ['parameter', 'value', 'standard error',
                                                          'unit', 'start', 'low', 'high',
                                                          'at bound']),
        f'<p>Cost {result["cost"]:.6g}, residual variance per degree of freedom '
        f'{result["residual_variance"]:.4g} (noise scales squared: about 1 when the model '
        f'follows within the stated noise), {result["nfev"]} function evaluations, '
        f'{result["seconds"]:.2f} s. Optimiser: {html.escape(result["optimizer_message"])}</p>',
    ]
    if not result['identifiable']:
        parts.append('<p><b>The data do not identify the free parameters (rank-deficient '
                     'Jacobian): their standard errors are infinite.</b></p>')
    parts += ['<h3>Correlation of the estimates</h3>', _table(correlation, ['', *names]),
              '<h2>Residual RMS (model - measured)</h2>',
              _table([{'signal': s, 'unit': SIGNAL_UNITS[s], 'noise scale':
                       result['noise_scales'][s], 'start': result['residual_rms_start'][s],
                       'fitted': result['residual_rms'][s]} for s in SIGNALS],
                     ['signal', 'unit', 'noise scale', 'start', 'fitted']),
              _table(trials, ['trial', 'factors', *[f'{s} RMS start' for s in SIGNALS],
                              *[f'{s} RMS fitted' for s in SIGNALS]]),
              '<h2>Method</h2>',
              ''.join(f'<p><b>{html.escape(k)}</b>: {html.escape(v)}</p>'
                      for k, v in result['method'].items()),
              '<h2>Traces</h2>',
              *[f'<p><img src="{html.escape(name)}" alt="{html.escape(name)}"></p>'
                for name in figures],
              '</body></html>']
    return '\n'.join(parts)


def _rms_over(summaries, trials) -> dict:
    """RMS per signal over all trials' samples, from the per-trial RMS and sample counts."""
    total = {}
    for signal in SIGNALS:
        squares, count = 0.0, 0
        for summary, trial in zip(summaries, trials, strict=True):
            n = int(np.isfinite(trial.measured[signal]).sum())
            if n:
                squares += summary['rms'][signal] ** 2 * n
                count += n
        total[signal] = math.sqrt(squares / count) if count else None
    return total


def _finite(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_outputs(out: Path, trials, base: PlantParams, base_source: str, fitted: Fit,
                  summaries_start, summaries_fitted, noise: dict, inputs: dict) -> dict:
    """Write everything into a scratch folder, then move it into ``out`` (replacing the
    previous calibration's files only). Returns what ``calibration.json`` holds."""
    names = [p.name for p in fitted.free]
    result = {
        'parameters': {p.name: {'value': fitted.values[p.name],
                                'standard_error': _finite(fitted.standard_errors[p.name]),
                                'unit': p.unit, 'start': p.start, 'low': p.low, 'high': p.high,
                                'at_bound': fitted.at_bound[p.name]} for p in fitted.free},
        'correlation': {'names': names,
                        'matrix': [[_finite(float(v)) for v in row]
                                   for row in fitted.correlation]},
        'identifiable': fitted.identifiable,
        'residual_rms': _rms_over(summaries_fitted, trials),
        'residual_rms_start': _rms_over(summaries_start, trials),
        'residual_units': dict(SIGNAL_UNITS),
        'noise_scales': dict(noise),
        'trials': [{'file': str(t.path), 'label': t.label, 'trial': t.metadata.get('trial'),
                    'factors': t.factors, 'factor_text': t.factor_text,
                    'samples': int(t.t.size),
                    'clock_mode': t.metadata.get('clock_mode') or None,
                    'rig': t.metadata.get('rig'), 'incomplete': t.incomplete,
                    'valve_range': list(dataclasses.astuple(t.valve)),
                    'initial_state': {e.signal: {'recorded': e.start,
                                                 'fitted': float(y0[STATE_COLUMN[e.signal]]),
                                                 'standard_error': _finite(errors[e.signal])}
                                      for e in t.initial},
                    'residual_rms': fit_summary['rms'],
                    'residual_rms_start': start_summary['rms']}
                   for t, y0, errors, start_summary, fit_summary in zip(
                       trials, fitted.initial_states, fitted.initial_errors, summaries_start,
                       summaries_fitted, strict=True)],
        'cost': fitted.cost, 'residual_variance': fitted.residual_variance,
        'n_residuals': fitted.n_residuals, 'nfev': fitted.nfev, 'njev': fitted.njev,
        'optimizer_message': fitted.message, 'seconds': fitted.seconds,
        'inputs': {**inputs, 'plant_params': base_source},
        'method': {
            'residuals': 'model - measured at each recorded sample of x, P1 and P2, divided by '
                         'the signal\'s noise scale; the model replays the recorded commands '
                         'open loop from the first sample (zero-order hold onto 1 ms ticks, the '
                         'command in effect at each tick\'s midpoint) and is interpolated '
                         'linearly to the measured stamps',
            'loss': f'{LOSS}, f_scale = {LOSS_SCALE:g} noise scales (scipy least_squares, trf)',
            'scaling': 'parameters fitted as value / start (or / bound width for a zero start); '
                       f'Jacobian by finite differences, relative step {DIFF_STEP:g}',
            'bounds': 'ParameterSpec range, for a positive start narrowed to [start / '
                      f'{DEFAULT_BOUND_FACTOR:g}, {DEFAULT_BOUND_FACTOR:g} start], then by '
                      '--bounds and the cross-parameter rules',
            'initial_state': 'each trial starts from its first sample; the recorded position '
                             'and pressures there are fitted with the parameters (within '
                             f'{INITIAL_RANGE:g} noise scales), so the noise of one sample does '
                             'not bias them',
            'standard_errors': 'sqrt(diag(s^2 (J^T J)^-1)) with J the loss-weighted Jacobian of '
                               'the normalised residuals at the optimum (SVD; unknowns at a '
                               'bound held fixed) and s^2 = 2 cost / (n - p), p counting the '
                               'initial values; assumes independent residuals (a lower bound '
                               'when the model error is correlated in time)',
        },
    }
    parent = out.parent if out.parent.exists() else None
    with tempfile.TemporaryDirectory(prefix='.calibrate-', dir=parent) as scratch:
        scratch = Path(scratch)
        figures, used = [], set()
        for index, (trial, start_summary, fit_summary) in enumerate(
                zip(trials, summaries_start, summaries_fitted, strict=True)):
            name = f'calibration_{trial.path.stem}.png'
            if name in used:
                name = f'calibration_{trial.path.stem}_{index + 1}.png'
            used.add(name)
            trial_figure(trial, start_summary, fit_summary, scratch / name)
            figures.append(name)
        calibrated = dataclasses.replace(base, **fitted.values)
        (scratch / 'calibrated.yaml').write_text(
            parameters_yaml(calibrated, fitted, [str(t.path) for t in trials]))
        (scratch / 'calibration.json').write_text(json.dumps(result, indent=1))
        (scratch / 'calibration.html').write_text(report_html(result, figures))
        out.mkdir(parents=True, exist_ok=True)
        for stale in out.glob(FIGURE_GLOB):
            stale.unlink()
        for name in [*OUTPUT_FILES, *figures]:
            shutil.move(str(scratch / name), str(out / name))
    return result


# -- command line -----------------------------------------------------------------------------
def _positive(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f'{text!r} must be a positive number')
    return value


def _delay(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and 0.0 <= value <= 0.1):
        raise argparse.ArgumentTypeError(f'{text!r} s must be in [0, 0.1] s')
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='calibrate', description=__doc__.split('\n\n')[0].replace('``', ''),
        epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--mcap', nargs='+', required=True, metavar='DIR_OR_FILE',
                        help='folder(s) of MCAP trial files (one trial each) or single files')
    parser.add_argument('--free', action='append', required=True, metavar='NAME[,NAME...]',
                        help='plant parameter(s) to fit (PlantParams names; repeat or separate '
                             'with commas)')
    parser.add_argument('--out', required=True, help='output folder')
    parser.add_argument('--plant-params', help='base parameter set, a ROS 2 parameters YAML '
                                               '(default: the rig default)')
    parser.add_argument('--factors', help='factors YAML mapping the metadata\'s factors to plant '
                                          'parameters (default: the paper\'s Table 3)')
    parser.add_argument('--bounds', action='append', metavar='NAME=LOW:HIGH',
                        help='bounds of a free parameter [SI units] (default: its allowed range, '
                             'for a positive value at most 10x either way from the base set)')
    parser.add_argument('--position-noise', type=_positive, default=DEFAULT_POSITION_NOISE,
                        metavar='M', help='noise scale of the position [m] (default: '
                                          f'{DEFAULT_POSITION_NOISE:g})')
    parser.add_argument('--pressure-noise', type=_positive, default=DEFAULT_PRESSURE_NOISE,
                        metavar='PA', help='noise scale of the chamber pressures [Pa] (default: '
                                           f'{DEFAULT_PRESSURE_NOISE:g})')
    parser.add_argument('--command-delay', type=_delay, default=0.0, metavar='S',
                        help='from a state\'s stamp to the command answering it taking effect '
                             '[s] (default 0: the emulator in either clock mode; a physical '
                             'driver: its median loop latency)')
    parser.add_argument('--max-residual', type=_positive, default=DEFAULT_MAX_RESIDUAL,
                        metavar='K', help='largest residual RMS per trial and signal after the '
                                          'fit, in noise scales (default: '
                                          f'{DEFAULT_MAX_RESIDUAL:g})')
    return parser


def main(args=None) -> int:
    options = build_parser().parse_args(args)
    try:
        factors = read_factors(options.factors) if options.factors else paper_factors()
        base = (PlantParams.from_yaml(options.plant_params) if options.plant_params
                else PlantParams.default())
        names = [n.strip() for item in options.free for n in item.split(',') if n.strip()]
        free = free_parameters(names, base, factors, parse_bounds(options.bounds))
        noise = {'x': options.position_noise, 'P1': options.pressure_noise,
                 'P2': options.pressure_noise}
        files = recording.trial_files(options.mcap)
        trials = [load_trial(path, base, factors, noise, options.command_delay)
                  for path in files]
        for trial in trials:
            check_recording(trial, noise)
            if trial.incomplete:
                print(f'calibrate: warning: {trial.label} is partial ({trial.incomplete}); '
                      'fitted on the samples it has', file=sys.stderr)
        fitted = fit(trials, free, noise)
        starts = {p.name: p.start for p in free}
        summaries_start = [trial_summary(t, states) for t, states in zip(trials, simulate_many(
            trials, [dataclasses.replace(t.params, **starts) for t in trials]), strict=True)]
        fitted_params = [dataclasses.replace(t.params, **fitted.values) for t in trials]
        summaries_fitted = [trial_summary(t, states) for t, states in zip(trials, simulate_many(
            trials, fitted_params, fitted.initial_states), strict=True)]
        for trial, params, summary in zip(trials, fitted_params, summaries_fitted, strict=True):
            check_followed(trial, params, summary, noise, options.max_residual)
        inputs = {'files': [str(f) for f in files], 'free': names,
                  'bounds': {p.name: [p.low, p.high] for p in free},
                  'factors_file': options.factors or 'the paper\'s Table 3',
                  'command_delay': options.command_delay,
                  'max_residual': options.max_residual}
        result = write_outputs(Path(options.out), trials, base,
                               options.plant_params or 'default', fitted, summaries_start,
                               summaries_fitted, noise, inputs)
    except (ValueError, OSError) as error:
        print(f'calibrate: {error}', file=sys.stderr)
        return 2
    for name, entry in result['parameters'].items():
        error = entry['standard_error']
        print(f'{name} = {entry["value"]:.6g} +- {error if error is not None else math.inf:.2g} '
              f'{entry["unit"]} (start {entry["start"]:.6g})')
    rms = result['residual_rms']
    print(f'residual RMS: x {rms["x"]:.3g} m, P1 {rms["P1"] or math.nan:.4g} Pa, P2 '
          f'{rms["P2"] or math.nan:.4g} Pa over {len(trials)} trial(s); {fitted.nfev} '
          f'evaluations in {fitted.seconds:.2f} s')
    print(f'calibration written to {options.out}/calibrated.yaml, calibration.json and '
          'calibration.html')
    return 0


if __name__ == '__main__':
    sys.exit(main())
