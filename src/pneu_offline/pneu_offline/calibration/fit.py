"""The fit of the free parameters and each trial's initial values to all trials at once
(scipy ``least_squares``), with standard errors from the Jacobian at the optimum."""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix

from pneu_offline.calibration.loading import SIGNALS, CalibrationError
from pneu_offline.calibration.replay import simulate_many, trial_residuals

LOSS = 'soft_l1'
LOSS_SCALE = 3.0  # [noise scales] where the soft-L1 loss turns from quadratic to linear
# Finite-difference step of the Jacobian, relative to the normalised unknowns: far above rounding,
# so the timing of the stepper's events (stick/slip, stops), which makes the residuals only
# piecewise smooth, perturbs the differences less than at scipy's default 1.5e-8; below the
# standard errors (1e-5 to 1e-4 relative in the tests), so J is the slope at the optimum. On the
# tests' recordings 1e-3, 1e-5 and the default give the same estimates within 0.1 standard
# errors; 1e-5 reached the lowest cost.
DIFF_STEP = 1.0e-5
# A combination of relative parameter changes whose standard error exceeds this is undetermined.
UNDETERMINED = 0.01
# An unknown with a component above this in a null direction of the Jacobian is not determined
# (far above the SVD's rounding, 1e-16, far below any real share in a trade-off).
NULL_COMPONENT = 1e-9


@dataclass
class Fit:
    """Result of ``fit``: values and errors [SI units of each parameter] and the optimiser's
    account.

    ``standard_errors`` is None for a parameter at a bound (no error estimate there) and inf
    for a parameter in a combination the data do not determine at all (a null direction of the
    Jacobian: ``identifiable`` false); the others keep their errors. ``initial_states``:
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
    identifiability: dict = dataclasses.field(default_factory=dict)


def fit(trials, free, noise: dict, start_values: dict | None = None) -> Fit:
    """Fit the free parameters and each trial's initial values to all ``trials`` at once. See
    the package docstring for the loss, scaling and standard errors.

    Unknowns z, each the normalised value (value - origin) / scale: the free parameters (origin
    0, scale ``FreeParameter.scale``), then per trial its initial values (origin the recorded
    value, scale the noise scale). A trial's residuals depend on the free parameters and on its
    own initial values only; the Jacobian's sparsity says so, and the finite differences perturb
    one initial value of every trial at once.

    Parameters
    ----------
    trials : list of Trial
        The recorded trials (``loading.load_trial``).
    free : list of FreeParameter
        The parameters to fit, with their bounds [SI].
    noise : dict
        Signal -> noise scale [m or Pa].
    start_values : dict, optional
        Name -> the value [SI] the fit starts from (default each ``FreeParameter.start``; the
        global stage gives its best start).

    Returns
    -------
    Fit
        Values and standard errors [SI], correlations, bounds reached, each trial's fitted
        initial state [x m, v m/s, P1 Pa, P2 Pa, spool 1] with its errors [m or Pa], the cost,
        the identifiability report and the optimiser's account (``seconds`` [s]).

    Raises
    ------
    CalibrationError
        A trial whose simulation is not finite at values the optimiser tries.
    """
    masks = [trial.masks() for trial in trials]
    rows = [sum(int(mask[s].sum()) for s in SIGNALS) for mask in masks]
    origin = [0.0] * len(free) + [e.start for trial in trials for e in trial.initial]
    scale = [p.scale for p in free] + [e.scale for trial in trials for e in trial.initial]
    low = [p.low for p in free] + [e.low for trial in trials for e in trial.initial]
    high = [p.high for p in free] + [e.high for trial in trials for e in trial.initial]
    start_values = start_values or {}
    start = [start_values.get(p.name, p.start) for p in free] + [e.start for trial in trials
                                                                  for e in trial.initial]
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
    # x_scale 'jac' as in the global stage's local fits (search._local).
    result = least_squares(residuals, z0, bounds=((np.array(low) - origin) / scale,
                                                  (np.array(high) - origin) / scale),
                           x_scale='jac', loss=LOSS, f_scale=LOSS_SCALE, diff_step=DIFF_STEP,
                           jac_sparsity=sparsity.tocsr(), method='trf')
    seconds = time.perf_counter() - started
    named, states0 = unpack(result.x)
    n = result.fun.size
    residual_variance = 2.0 * result.cost / max(n - offset, 1)
    # Covariance of the unknowns not held by a bound (a bound fixes its unknown).
    jacobian = result.jac.toarray() if hasattr(result.jac, 'toarray') else result.jac
    inside = result.active_mask == 0
    errors, covariance, identifiable = _covariance(jacobian[:, inside], residual_variance,
                                                   scale[inside], inside)
    correlation = covariance[:p, :p] / np.outer(errors[:p], errors[:p])
    report = identifiability(jacobian[:, :p], residual_variance, [q.name for q in free])
    return Fit(identifiability=report, free=list(free), values=named,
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


def _covariance(jacobian: np.ndarray, residual_variance: float, scale: np.ndarray,
                inside: np.ndarray) -> tuple:
    """(errors, covariance, identifiable) of all unknowns from the Jacobian of those ``inside``
    the bounds (the others: NaN, no estimate at a bound).

    The SVD pseudo-inverse s^2 (J^T J)^+ covers the determined combinations. An unknown with a
    component in a null direction (a singular value at rounding level) is not determined: its
    error is inf and its covariances NaN, while the unknowns outside every null direction keep
    their errors (a parameter the trials cannot inform does not void the others).
    """
    count = inside.size
    errors, covariance = np.full(count, math.nan), np.full((count, count), math.nan)
    _, singular, vt = np.linalg.svd(jacobian, full_matrices=False)
    if not singular.size:
        return errors, covariance, False
    threshold = np.finfo(float).eps * max(jacobian.shape) * singular[0]
    kept = singular > threshold
    block = (vt[kept].T / singular[kept] ** 2) @ vt[kept] * residual_variance
    block *= np.outer(scale, scale)
    undetermined = np.any(np.abs(vt[~kept]) > NULL_COMPONENT, axis=0)
    block[undetermined, :] = math.nan
    block[:, undetermined] = math.nan
    covariance[np.ix_(inside, inside)] = block
    inner = np.sqrt(np.diag(block))
    inner[undetermined] = math.inf
    errors[inside] = inner
    return errors, covariance, bool(kept.all())


def identifiability(jacobian: np.ndarray, residual_variance: float, names) -> dict:
    """What the data determine of the free parameters: the scaled Jacobian's singular values and
    the combinations left undetermined, in words.

    Parameters
    ----------
    jacobian : ndarray
        The Jacobian of the normalised residuals (noise scales) by the free parameters'
        normalised values (value / start: relative changes), at the optimum.
    residual_variance : float
        s^2 [noise scales squared].
    names : list of str
        The free parameters.

    Returns
    -------
    dict
        ``singular_values`` (descending), ``directions`` (per singular value the unit vector of
        relative changes, one entry per name), ``direction_errors`` (the standard error of the
        relative change along each direction), ``undetermined`` (sentences, one per direction
        whose error exceeds ``UNDETERMINED``) and ``identified`` (no such direction).
    """
    _, singular, vt = np.linalg.svd(jacobian, full_matrices=False)
    errors = [math.sqrt(residual_variance) / v if v > 0.0 else math.inf for v in singular]
    sentences = []
    for error, direction in zip(errors, vt, strict=True):
        if error <= UNDETERMINED:
            continue
        involved = [(n, c) for n, c in zip(names, direction, strict=True) if abs(c) >= 0.3]
        if len(involved) == 1:
            sentences.append(f'{involved[0][0]} is not determined by these trials (standard '
                             f'error {error:.2g} relative)')
            continue
        moves = ' and '.join(f'{n} by {c:+.2f}' for n, c in involved)
        sentences.append(f'{" and ".join(n for n, _ in involved)} trade off: a change of '
                         f'{moves} (relative, together) is known only to +- {error:.2g}; only '
                         'their other combinations are determined by these trials')
    return {'singular_values': [float(v) for v in singular],
            'directions': [dict(zip(names, map(float, row), strict=True)) for row in vt],
            'direction_errors': errors, 'undetermined': sentences,
            'identified': not sentences}
