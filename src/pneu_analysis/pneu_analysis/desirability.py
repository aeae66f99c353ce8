"""The Derringer-Suich desirability optimum over the fitted response surfaces (ROS-free): goals
per response, each response's desirability d in [0, 1], and the composite D maximized over the
coded box of the design.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pandas as pd
from scipy.optimize import minimize

from pneu_analysis.metrics import impossible
from pneu_analysis.stats import formula_names, linear_coding, predict

DEFAULT_GOALS = {'Ts': 'minimize', 'OS': 'minimize', 'ITAE': 'minimize', 'Fmax': 'maximize'}
GOALS = ('minimize', 'maximize', 'target')


class GoalsError(ValueError):
    """Desirability goals that are not well posed (the message names the response)."""


def check_goal(response: str, goal: dict) -> None:
    """Reject a desirability goal that is not well posed (GoalsError naming the response).

    The given ones of ``low``, ``high``, ``target``, ``weight`` and ``importance`` must be finite
    numbers with ``low < high``, ``low < target < high`` (a target on a bound would divide by
    zero, one outside makes every value on that side fully desirable), and ``weight`` and
    ``importance`` positive; ``target`` belongs to target goals only.

    Parameters
    ----------
    response : str
        The response, for the message.
    goal : dict
        ``goal`` (``minimize``, ``maximize`` or ``target``) and some of ``low``, ``high``,
        ``target`` [the response's unit], ``weight``, ``importance``.

    Raises
    ------
    GoalsError
        Naming the response and the key.
    """
    kind = goal.get('goal')
    if kind not in GOALS:
        raise GoalsError(f'{response}: goal {kind!r} must be minimize, maximize or target')
    for key in ('low', 'high', 'target', 'weight', 'importance'):
        if key not in goal:
            continue
        value = goal[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value):
            raise GoalsError(f'{response}: {key} = {value!r} must be a finite number')
        if key in ('weight', 'importance') and value <= 0:
            raise GoalsError(f'{response}: {key} = {value!r} must be positive')
    if 'target' in goal and kind != 'target':
        raise GoalsError(f'{response}: a {kind} goal takes no target (got target = '
                         f'{goal["target"]!r})')
    low, high = goal.get('low', -math.inf), goal.get('high', math.inf)
    if not low < high:
        raise GoalsError(f'{response}: desirability needs low < high, got low = {low!r}, '
                         f'high = {high!r}')
    if 'target' in goal and not low < goal['target'] < high:
        raise GoalsError(f'{response}: the target must lie strictly between low and high, got '
                         f'low = {low!r}, target = {goal["target"]!r}, high = {high!r}')


def desirability(value: float, goal: dict) -> float:
    """Derringer-Suich desirability of one predicted value.

    Parameters
    ----------
    value : float
        The prediction [the response's unit].
    goal : dict
        A complete goal (``complete_goals``): ``goal``, ``low``, ``high``, ``weight`` and, for a
        target goal, ``target``.

    Returns
    -------
    float
        d in [0, 1].
    """
    kind, low, high, weight = goal['goal'], goal['low'], goal['high'], goal['weight']
    if kind == 'minimize':
        ratio = (high - value) / (high - low)
    elif kind == 'maximize':
        ratio = (value - low) / (high - low)
    else:
        target = goal['target']
        ratio = ((value - low) / (target - low) if value <= target
                 else (high - value) / (high - target))
    return float(np.clip(ratio, 0.0, 1.0) ** weight)


def complete_goals(goals, surfaces, table) -> dict:
    """Goals with every key set, each checked with ``check_goal``.

    Parameters
    ----------
    goals : dict or None
        Response -> goal (a mapping, or just its kind); None: ``DEFAULT_GOALS`` for the
        responses with a surface.
    surfaces : dict
        Response -> ``response_surface`` result.
    table : DataFrame
        The trials, for the observed range.

    Returns
    -------
    dict
        Response -> {``goal``, ``low``, ``high`` (default: the observed range), ``target``
        (target goals; default: the middle), ``weight`` and ``importance`` (default 1)}.

    Raises
    ------
    GoalsError
        A goal that is not well posed, naming the response.
    """
    goals = {r: dict(g) if isinstance(g, dict) else {'goal': g}
             for r, g in (goals or {r: g for r, g in DEFAULT_GOALS.items()
                                    if r in surfaces}).items()}
    for response, goal in goals.items():
        check_goal(response, goal)
        observed = table[response].to_numpy(dtype=float)
        goal.setdefault('low', float(np.min(observed)))
        goal.setdefault('high', float(np.max(observed)))
        if goal['goal'] == 'target':
            goal.setdefault('target', (goal['low'] + goal['high']) / 2.0)
        goal.setdefault('weight', 1.0)
        goal.setdefault('importance', 1.0)
        try:
            check_goal(response, goal)
        except ValueError as error:
            raise GoalsError(f'{error} (a bound not given is the observed range, '
                             f'{np.min(observed):.4g} to {np.max(observed):.4g})') from None
    return goals


def quadratic_row(point, exog_names, names) -> np.ndarray:
    """The model-matrix row of a coded point, evaluated directly: the optimiser calls this
    thousands of times, patsy is too slow.

    Parameters
    ----------
    point : sequence of float
        Coded levels, in the order of ``names``.
    exog_names : sequence of str
        The model's terms, named as ``quadratic_terms`` names them (and ``Intercept``).
    names : sequence of str
        The formula-safe factor names.

    Returns
    -------
    ndarray
        One value per term.
    """
    values = dict(zip(names, point, strict=True))
    row = np.empty(len(exog_names))
    for i, term in enumerate(exog_names):
        if term == 'Intercept':
            row[i] = 1.0
        elif term.startswith('I('):
            row[i] = values[term[2:].split(' ')[0]] ** 2
        elif ':' in term:
            a, b = term.split(':')
            row[i] = values[a] * values[b]
        else:
            row[i] = values[term]
    return row


def desirability_optimum(surfaces: dict, table: pd.DataFrame, factors, goals=None,
                         starts: int = 20, seed: int = 0) -> dict:
    """Derringer-Suich optimum over the coded box [-1, 1]^k.

    ``goals``: response -> {goal: minimize|maximize|target, low, high, target, weight,
    importance}; bounds default to the observed range (``complete_goals``). The composite is
    D = (prod d_i ^ importance_i) ^ (1 / sum importance_i). Multi-start L-BFGS-B from the 3^k
    grid and ``starts`` random points. ``warnings`` lists every predicted response that cannot
    happen (``metrics.impossible``): the surface is extrapolating there.

    Parameters
    ----------
    surfaces : dict
        Response -> ``response_surface`` result.
    table : DataFrame
        The trials (for the goals' default bounds).
    factors : sequence of Factor
        The factors of the surfaces.
    goals : dict, optional
        See above; None: ``DEFAULT_GOALS``.
    starts : int, optional
        Random starting points (and how many of the best candidates are polished).
    seed : int, optional
        Of the random starting points.

    Returns
    -------
    dict
        ``coded`` and ``actual`` (factor -> level at the optimum), ``responses`` (response ->
        {``predicted``, ``prediction_interval_95``, ``desirability``, ``goal``}),
        ``composite_desirability`` (D in [0, 1]) and ``warnings`` (list of str).
    """
    goals = complete_goals(goals, surfaces, table)
    names = list(formula_names([f.name for f in factors]).values())
    importance = sum(g['importance'] for g in goals.values())

    models = {r: (surfaces[r]['_model'].model.exog_names,
                  surfaces[r]['_model'].params.to_numpy()) for r in goals}

    def composite(point):
        total = 0.0
        for response, goal in goals.items():
            exog_names, params = models[response]
            d = desirability(float(quadratic_row(point, exog_names, names) @ params), goal)
            if d <= 0.0:
                return 0.0
            total += goal['importance'] * math.log(d)
        return math.exp(total / importance)

    rng = np.random.default_rng(seed)
    k = len(factors)
    candidates = [np.array(p, dtype=float) for p in itertools.product((-1.0, 0.0, 1.0), repeat=k)]
    candidates += list(rng.uniform(-1.0, 1.0, size=(starts, k)))
    best = max(candidates, key=composite)
    for start in sorted(candidates, key=composite, reverse=True)[:starts]:
        result = minimize(lambda p: -composite(p), start, method='L-BFGS-B',
                          bounds=[(-1.0, 1.0)] * k)
        if -result.fun > composite(best):
            best = result.x
    coded = dict(zip(names, best, strict=True))
    predictions, warnings = {}, []
    for response, goal in goals.items():
        prediction = predict(surfaces[response], coded)
        predictions[response] = {**prediction,
                                 'desirability': desirability(prediction['predicted'], goal),
                                 'goal': goal}
        reason = impossible(response, prediction['predicted'])
        if reason:
            warnings.append(f'the optimum predicts {reason}; the surface extrapolates there, so '
                            'this optimum cannot be trusted')
    return {'coded': dict(zip([f.name for f in factors], best.tolist(), strict=True)),
            'actual': {f.name: float(linear_coding(f)[0] + c * linear_coding(f)[1])
                       for f, c in zip(factors, best, strict=True)},
            'responses': predictions, 'composite_desirability': composite(best),
            'warnings': warnings}
