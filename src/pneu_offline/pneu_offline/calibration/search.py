"""The global stage before the local fit (issue 18): the local fit from the base set alone stops
in a local minimum when the rig is tens of percent off it (f1, C and Fk 18-37 % off: Fk ended
29 % low at 17 noise scales).

Method: a Latin hypercube of ``COARSE_PER_PARAMETER`` points per free parameter over the bounds
(log-uniform for positive bounds: the bounds span a factor of 100), each trial replayed once per
point (all points in one parallel replay), the recorded initial values held. The local fit then
runs, free parameters only, from the base set and from the ``LOCAL_STARTS`` best distinct points;
the best of those starts the full fit (``fit.fit``: parameters and initial values). The whole
stage integrates with at most ``STAGE_SUBSTEPS`` substeps per tick, the full fit with the trials'
own.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from pneu_offline.calibration.loading import SIGNALS
from pneu_offline.calibration.replay import simulate_many, trial_residuals

COARSE_PER_PARAMETER = 24  # Latin hypercube points per free parameter
LOCAL_STARTS = 2  # local fits from the best distinct hypercube points (besides the base set)
DISTINCT = 0.15  # [log units per parameter] hypercube points closer than this count as one
SAME_COST = 0.01  # starts within 1 % of the best cost ended at the best
SAME_VALUES = 0.01  # and within 1 % of its values found the best again
CLOSE_SECOND = 0.10  # a second minimum within 10 % of the best cost is a real ambiguity
LOCAL_TOLERANCE = 1e-4  # ftol and xtol of the starts' local fits (the final fit refines)
# The stage integrates with at most this many substeps per 1 ms tick (the default set has 20):
# it halves the stage's cost, and on the issue-18 case it moved the starts' optimum by 0.5 % at
# most (the exponential Euler of the pressures is stable at any step), well inside the basin
# the full fit, at the trials' own substeps, then refines.
STAGE_SUBSTEPS = 10


@dataclass
class Search:
    """The global stage's account.

    Attributes
    ----------
    starts : list of dict
        Per local start: ``origin`` ('base set' or 'latin hypercube'), ``start`` and ``fitted``
        (name -> value [SI]), ``cost`` (final, soft-L1 cost of the normalised residuals),
        ``nfev``.
    best : int
        Index of the best start.
    within_1_percent : int
        Starts that ended within 1 % of the best cost.
    best_found_again : bool
        Whether another start ended there (within 1 % in cost and in every value).
    second : dict or None
        A start within 10 % of the best cost at values more than 1 % away: a second minimum.
    coarse_points : int
        Latin hypercube points evaluated.
    seconds : float
        Wall time of the stage [s].
    """

    starts: list
    best: int
    within_1_percent: int
    best_found_again: bool
    second: dict | None
    coarse_points: int
    seconds: float

    def agreement(self) -> str:
        """The starts' agreement in words, for messages.

        Returns
        -------
        str
            That the starts agreed (more than one ended at the best cost and there is no close
            second minimum) or disagreed, with the count within 1 % of the best cost.
        """
        n = len(self.starts)
        if self.within_1_percent > 1 and self.second is None:
            return (f'the global stage\'s {n} starts agreed ({self.within_1_percent} ended at the '
                    'best cost)')
        return (f'the global stage\'s {n} starts disagreed ({self.within_1_percent} ended within '
                '1 % of the best cost)')


def latin_hypercube(n: int, dimensions: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` points in [0, 1)^dimensions, one in each of ``n`` strata per dimension.

    Parameters
    ----------
    n : int
        Points.
    dimensions : int
        Coordinates per point.
    rng : numpy.random.Generator

    Returns
    -------
    ndarray
        Shape (n, dimensions).
    """
    strata = np.array([rng.permutation(n) for _ in range(dimensions)]).T
    return (strata + rng.random((n, dimensions))) / n


def _to_values(free, unit_points: np.ndarray) -> np.ndarray:
    """Unit-cube points -> parameter values [SI]: log-uniform for positive bounds."""
    values = np.empty_like(unit_points)
    for j, p in enumerate(free):
        if p.low > 0.0:
            values[:, j] = np.exp(np.log(p.low) + unit_points[:, j] * np.log(p.high / p.low))
        else:
            values[:, j] = p.low + unit_points[:, j] * (p.high - p.low)
    return values


def _log_distance(free, a, b) -> float:
    return max(abs(math.log(x / y)) if p.low > 0.0 else abs(x - y) / (p.high - p.low)
               for p, x, y in zip(free, a, b, strict=True))


def soft_l1_cost(residuals: np.ndarray, f_scale: float) -> float:
    """scipy's soft-L1 cost of ``residuals`` [noise scales] at ``f_scale`` [noise scales].

    Parameters
    ----------
    residuals : ndarray
    f_scale : float

    Returns
    -------
    float
        0.5 f_scale^2 sum(2 (sqrt(1 + (r / f_scale)^2) - 1)).
    """
    z = (residuals / f_scale) ** 2
    return float(0.5 * f_scale ** 2 * np.sum(2.0 * (np.sqrt(1.0 + z) - 1.0)))


def _coarse(params, values: dict):
    """``params`` with ``values``, integrated with at most ``STAGE_SUBSTEPS`` substeps."""
    return dataclasses.replace(params, substeps=min(params.substeps, STAGE_SUBSTEPS), **values)


def _coarse_costs(trials, free, values, noise, masks, f_scale) -> np.ndarray:
    """The cost at each row of ``values``, the trials of all points replayed in one call."""
    rows = [dict(zip([p.name for p in free], map(float, point), strict=True)) for point in values]
    simulated = simulate_many([t for _ in rows for t in trials],
                              [_coarse(t.params, row) for row in rows
                               for t in trials])
    costs = np.empty(len(rows))
    for k in range(len(rows)):
        chunk = simulated[k * len(trials):(k + 1) * len(trials)]
        if not all(np.all(np.isfinite(s)) for s in chunk):
            costs[k] = math.inf
            continue
        residuals = np.concatenate([trial_residuals(t, s, noise, m)
                                    for t, s, m in zip(trials, chunk, masks, strict=True)])
        costs[k] = soft_l1_cost(residuals, f_scale)
    return costs


def _local(trials, free, start, noise, masks, loss, f_scale, diff_step):
    """The local fit of the free parameters only from ``start`` (values [SI])."""
    scale = np.array([p.scale for p in free])
    names = [p.name for p in free]

    def residuals(z):
        named = dict(zip(names, map(float, z * scale), strict=True))
        simulated = simulate_many(trials, [_coarse(t.params, named) for t in trials])
        if not all(np.all(np.isfinite(s)) for s in simulated):
            return np.full(sum(int(m[s].sum()) for m in masks for s in SIGNALS), 1e6)
        return np.concatenate([trial_residuals(t, s, noise, m)
                               for t, s, m in zip(trials, simulated, masks, strict=True)])

    # x_scale 'jac' (the trust region scaled by the Jacobian's column norms): 65 evaluations
    # for the starts of the issue-18 case instead of 89 at unit scale, the same optimum.
    result = least_squares(residuals, np.asarray(start) / scale,
                           bounds=(np.array([p.low for p in free]) / scale,
                                   np.array([p.high for p in free]) / scale),
                           loss=loss, f_scale=f_scale, diff_step=diff_step, method='trf',
                           x_scale='jac', ftol=LOCAL_TOLERANCE, xtol=LOCAL_TOLERANCE)
    return result.x * scale, float(result.cost), int(result.nfev)


def _summarise(free, starts) -> tuple:
    """(best, within 1 %, best found again, second minimum) of the starts' local fits."""
    costs = np.array([s['cost'] for s in starts])
    best = int(np.argmin(costs))
    best_values = [starts[best]['fitted'][p.name] for p in free]
    within = costs <= costs[best] * (1.0 + SAME_COST)
    again, second = False, None
    for k, entry in enumerate(starts):
        if k == best:
            continue
        values = [entry['fitted'][p.name] for p in free]
        same = all(abs(v - b) <= SAME_VALUES * abs(b) for v, b in zip(values, best_values,
                                                                          strict=True))
        again |= bool(within[k] and same)
        close = entry['cost'] <= costs[best] * (1.0 + CLOSE_SECOND)
        if close and not same and (second is None or entry['cost'] < second['cost']):
            second = entry
    return best, int(within.sum()), again, second


def search(trials, free, noise: dict, loss: str, f_scale: float, diff_step: float,
           seed: int = 0, progress=sys.stderr) -> Search:
    """The global stage: the best start for the full fit, and the starts' account.

    Parameters
    ----------
    trials : list of Trial
    free : list of FreeParameter
    noise : dict
        Signal -> noise scale [m or Pa].
    loss, f_scale, diff_step
        As the full fit's (``fit.LOSS``, ``fit.LOSS_SCALE`` [noise scales], ``fit.DIFF_STEP``).
    seed : int
        Of the Latin hypercube (the stage is reproducible).
    progress : file or None
        Where the progress lines go (start k of n, the best cost so far, an ETA).

    Returns
    -------
    Search
    """
    started = time.perf_counter()
    masks = [t.masks() for t in trials]
    rng = np.random.default_rng(seed)
    points = _to_values(free, latin_hypercube(COARSE_PER_PARAMETER * len(free), len(free), rng))
    costs = _coarse_costs(trials, free, points, noise, masks, f_scale)
    candidates = [('base set', np.array([p.start for p in free]))]
    for k in np.argsort(costs):
        if len(candidates) > LOCAL_STARTS or not math.isfinite(costs[k]):
            break
        if all(_log_distance(free, points[k], c) > DISTINCT for _, c in candidates):
            candidates.append(('latin hypercube', points[k]))
    starts = []
    for index, (origin, start) in enumerate(candidates):
        fitted, cost, nfev = _local(trials, free, start, noise, masks, loss, f_scale, diff_step)
        names = [p.name for p in free]
        starts.append({'origin': origin, 'start': dict(zip(names, map(float, start), strict=True)),
                       'fitted': dict(zip(names, map(float, fitted), strict=True)),
                       'cost': cost, 'nfev': nfev})
        if progress is not None:
            elapsed = time.perf_counter() - started
            eta = elapsed / (index + 1) * (len(candidates) - index - 1)
            print(f'calibrate: start {index + 1} of {len(candidates)}: cost {cost:.6g}, best so '
                  f'far {min(s["cost"] for s in starts):.6g}; ETA {eta:.0f} s', file=progress,
                  flush=True)
    best, within, again, second = _summarise(free, starts)
    return Search(starts, best, within, again, second, len(points),
                  time.perf_counter() - started)
