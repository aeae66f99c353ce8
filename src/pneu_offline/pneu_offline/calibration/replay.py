"""The replay of recorded trials through the plant: the recorded commands open loop through the
compiled kernel (the trials in parallel), the model at the measured stamps, the residuals, and
whether the model followed a trial."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from pneu_offline.calibration.loading import (
    SIGNAL_UNITS,
    SIGNALS,
    STATE_COLUMN,
    CalibrationError,
    Trial,
)
from pneu_plant import kernel
from pneu_plant.model import TICK, PlantParams

# The simulation has left the physical range when a chamber pressure drops below this fraction
# of atmospheric pressure (the valve only vents to atmosphere) or rises above this multiple of
# the supply pressure (absolute; compression by the moving load stays well below it).
VACUUM_FRACTION = 0.01
OVERPRESSURE_FACTOR = 3.0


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
    """The model's signals at the measured stamps (linear between ticks).

    Parameters
    ----------
    trial : Trial
        The trial (its stamps ``t`` [s]).
    states : ndarray
        Its model states at every tick (``simulate_many``), shape (ticks + 1, 5).

    Returns
    -------
    dict
        Signal -> array over the samples: ``x`` [m], ``P1`` and ``P2`` [Pa abs].
    """
    grid = np.arange(states.shape[0]) * TICK
    return {s: np.interp(trial.t, grid, states[:, STATE_COLUMN[s]]) for s in SIGNALS}


def trial_residuals(trial: Trial, states: np.ndarray, noise: dict, masks: dict) -> np.ndarray:
    """Model minus measurement over each signal's noise scale, at the recorded samples.

    Parameters
    ----------
    trial : Trial
        The trial.
    states : ndarray
        Its model states at every tick (``simulate_many``).
    noise : dict
        Signal -> noise scale [m or Pa].
    masks : dict
        Signal -> the samples where it was recorded (``Trial.masks``).

    Returns
    -------
    ndarray
        The residuals [noise scales] of x, then P1, then P2.
    """
    model = at_samples(trial, states)
    return np.concatenate([(model[s][masks[s]] - trial.measured[s][masks[s]]) / noise[s]
                           for s in SIGNALS])



def trial_summary(trial: Trial, states: np.ndarray) -> dict:
    """How far the model's ``states`` are from the trial's measurements.

    Parameters
    ----------
    trial : Trial
        The trial.
    states : ndarray
        Its model states at every tick (``simulate_many``).

    Returns
    -------
    dict
        ``rms`` (signal -> residual RMS, x [m], P1 and P2 [Pa]; None for a signal never
        recorded), ``states`` (as given) and ``model`` (``at_samples``: x [m], P1, P2 [Pa
        abs]).
    """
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
    """Refuse a fit whose model leaves the physical range or misses ``trial``.

    Parameters
    ----------
    trial : Trial
        The trial.
    params : PlantParams
        The trial's fitted set.
    summary : dict
        ``trial_summary`` of the trial at the fit.
    noise : dict
        Signal -> noise scale [m or Pa].
    max_residual : float
        Largest residual RMS per signal [noise scales].

    Raises
    ------
    CalibrationError
        A simulation that is not finite, a chamber pressure below ``VACUUM_FRACTION`` x
        atmospheric or above ``OVERPRESSURE_FACTOR`` x the absolute supply pressure [Pa], or
        a residual RMS above ``max_residual`` noise scales (the worst signal named).
    """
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
    ratios = {s: rms / noise[s] for s, rms in summary['rms'].items() if rms is not None}
    for signal in sorted(ratios, key=ratios.get, reverse=True):  # the worst signal first
        rms = summary['rms'][signal]
        if rms > max_residual * noise[signal]:
            raise CalibrationError(
                f'{trial.label}: the model cannot follow it: {signal} residual RMS {rms:.4g} '
                f'{SIGNAL_UNITS[signal]} after the fit is {rms / noise[signal]:.1f} noise scales '
                f'({noise[signal]:g} {SIGNAL_UNITS[signal]}), above --max-residual '
                f'{max_residual:g}')



def check_all_followed(trials, params, summaries, noise: dict, max_residual: float,
                       agreement: str) -> None:
    """``check_followed`` for every trial, the worst first (the largest residual RMS in noise
    scales), so that the message names the worst trial and signal.

    Parameters
    ----------
    trials : list of Trial
    params : list of PlantParams
        The fitted set of each trial.
    summaries : list of dict
        ``trial_summary`` of each trial at the fit.
    noise : dict
        Signal -> noise scale [m or Pa].
    max_residual : float
        Largest residual RMS per trial and signal [noise scales].
    agreement : str
        Whether the global stage's starts agreed, in words (``Search.agreement``), appended to
        the message.
    """
    def worst(index):
        rms = summaries[index]['rms']
        return max((rms[s] / noise[s] for s in rms if rms[s] is not None), default=0.0)

    for index in sorted(range(len(trials)), key=worst, reverse=True):
        try:
            check_followed(trials[index], params[index], summaries[index], noise, max_residual)
        except CalibrationError as error:
            raise CalibrationError(f'{error}; {agreement}') from None
