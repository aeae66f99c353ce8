"""The statistics of the paper's Sect. 3, with statsmodels for every fit (ROS-free).

* ``anova_main_effects``: Tables 5-8: each factor categorical (3 levels, 2 DF), main effects only,
  Type II SS (each factor adjusted for the others: for the paper's orthogonal design it equals
  the sequential SS the paper reports; for an unbalanced table, e.g. a full factorial with failed
  trials excluded, it does not depend on the order of the factors as sequential SS would),
  %C = 100 SS / SS_total (the shares add up to 100 % only for an orthogonal design).
* ``response_surface``: the full second-order model in coded units, as Minitab's "Analyze
  Response Surface Design" reports it. Coding is Minitab's linear one from each factor's low and
  high level, so the equation in uncoded units is the same model; for m (3/5/10 kg) the centre
  level codes to -0.43, not 0.
* ``desirability_optimum``: Derringer-Suich composite desirability over the fitted surfaces.
* ``compare_with_paper``: contributions side by side and a verdict on each of the paper's three
  conclusions.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pandas as pd
import statsmodels.formula.api as smf
from scipy.optimize import minimize
from scipy.stats import f as f_distribution
from statsmodels.stats.anova import anova_lm
from statsmodels.stats.outliers_influence import OLSInfluence, variance_inflation_factor

from pneu_analysis.metrics import impossible

PAPER_CONCLUSIONS = (
    ('i', 'The external load contributes most to settling time.', 'Ts', ('m',)),
    ('ii', 'Supply pressure contributes most to maximum overshoot and ITAE.', ('OS', 'ITAE'),
     ('Ps',)),
    ('iii', 'The cylinder bore (cross-sectional area) contributes most to the maximum force.',
     'Fmax', ('d',)),
)


def _safe(names):
    """Formula-safe column names (a factor called C would clash with patsy's C())."""
    return {name: f'x{i}' for i, name in enumerate(names)}


def anova_main_effects(table: pd.DataFrame, factor_names, response: str) -> dict:
    """Main-effects ANOVA with categorical factors (the paper's Tables 5-8).

    Returns ``{'rows': [{source, df, ss, ms, f, p, contribution_pct}], 'r_squared'}`` with
    sources the factors, ``error`` and ``total``.
    """
    names = _safe(factor_names)
    data = table[[*factor_names, response]].rename(columns={**names, response: 'y'})
    model_df = sum(int(table[f].nunique()) - 1 for f in factor_names)
    if len(data) <= model_df + 1:
        raise ValueError(f'{response}: {len(data)} runs cannot fit the {model_df + 1} terms of '
                         'a main-effects ANOVA with an error estimate')
    formula = 'y ~ ' + ' + '.join(f'C({names[f]})' for f in factor_names)
    model = _full_rank_fit(formula, data, response)
    aov = anova_lm(model, typ=2)
    total_ss = float(((data['y'] - data['y'].mean()) ** 2).sum())
    rows = []
    for factor in factor_names:
        entry = aov.loc[f'C({names[factor]})']
        rows.append(_row(factor, entry['df'], entry['sum_sq'], entry['F'], entry['PR(>F)'],
                         total_ss))
    residual = aov.loc['Residual']
    rows.append(_row('error', residual['df'], residual['sum_sq'], None, None, total_ss))
    rows.append({'source': 'total', 'df': int(len(data) - 1), 'ss': total_ss, 'ms': None,
                 'f': None, 'p': None, 'contribution_pct': 100.0 if total_ss > 0 else None})
    return {'rows': rows, 'r_squared': float(model.rsquared)}


def _row(source, df, ss, f, p, total_ss):
    return {'source': source, 'df': int(df), 'ss': float(ss), 'ms': float(ss / df),
            'f': _num(f), 'p': _num(p),
            'contribution_pct': float(100.0 * ss / total_ss) if total_ss > 0 else None}


def _num(value):
    return None if value is None or not math.isfinite(float(value)) else float(value)


def linear_coding(factor):
    """(centre, half range) of Minitab's coding: coded = (x - centre) / half range."""
    return (factor.low + factor.high) / 2.0, (factor.high - factor.low) / 2.0


def quadratic_terms(names):
    """Patsy terms of the full quadratic model in ``names``, grouped as Minitab groups them."""
    return {
        'Linear': list(names),
        'Square': [f'I({n} ** 2)' for n in names],
        '2-Way Interaction': [f'{a}:{b}' for a, b in itertools.combinations(names, 2)],
    }


def _full_rank_fit(formula, data, response):
    """OLS fit; a design whose columns are not independent (confounded factors) is refused
    rather than fitted with a pseudo-inverse whose effects mean nothing."""
    model = smf.ols(formula, data=data)
    rank, terms = np.linalg.matrix_rank(model.exog), model.exog.shape[1]
    if rank < terms:
        raise ValueError(f'{response}: the design confounds terms of the model {formula!r} '
                         f'(rank {rank} < {terms} terms)')
    return model.fit()


def _fit(data, terms):
    return smf.ols('y ~ ' + ' + '.join(terms), data=data).fit()


def response_surface(table: pd.DataFrame, factors, response: str) -> dict:
    """Full second-order RSM in coded units (see module docstring)."""
    names = _safe([f.name for f in factors])
    coded = pd.DataFrame({names[f.name]: (table[f.name] - linear_coding(f)[0])
                          / linear_coding(f)[1] for f in factors})
    coded['y'] = table[response].to_numpy(dtype=float)
    groups = quadratic_terms(list(names.values()))
    all_terms = [t for ts in groups.values() for t in ts]
    if len(coded) <= len(all_terms) + 1:
        raise ValueError(f'{response}: {len(coded)} runs cannot fit the {len(all_terms) + 1} '
                         'terms of a full quadratic model with an error estimate')
    model = _full_rank_fit('y ~ ' + ' + '.join(all_terms), coded, response)
    pretty = {v: k for k, v in names.items()}

    def label(term):
        for safe, name in sorted(pretty.items(), key=lambda kv: -len(kv[0])):
            term = term.replace(safe, name)
        return term.replace('I(', '').replace(' ** 2)', '^2').replace(':', '*')

    exog = model.model.exog
    coefficients = []
    for i, term in enumerate(model.model.exog_names):
        vif = None if term == 'Intercept' else float(variance_inflation_factor(exog, i))
        coefficients.append({'term': 'Constant' if term == 'Intercept' else label(term),
                             'coef': float(model.params[term]), 'se': float(model.bse[term]),
                             't': _num(model.tvalues[term]), 'p': _num(model.pvalues[term]),
                             'vif': vif})
    sse, dfe = float(model.ssr), float(model.df_resid)
    total_ss = float(model.centered_tss)
    anova = [{'source': 'Model', 'df': int(model.df_model), 'ss': total_ss - sse}]
    for group, terms in groups.items():
        reduced = _fit(coded, [t for t in all_terms if t not in terms])
        anova.append({'source': group, 'df': len(terms), 'ss': float(reduced.ssr) - sse})
        for term in terms:
            single = _fit(coded, [t for t in all_terms if t != term])
            anova.append({'source': '  ' + label(term), 'df': 1, 'ss': float(single.ssr) - sse})
    anova.append({'source': 'Error', 'df': int(dfe), 'ss': sse})
    lack_of_fit = _lack_of_fit(coded, list(names.values()), sse, dfe)
    anova += lack_of_fit
    anova.append({'source': 'Total', 'df': int(len(coded) - 1), 'ss': total_ss})
    mse = sse / dfe
    pure_error = next((row for row in anova if row['source'] == 'Pure Error'), None)
    for row in anova:
        row['ms'] = None if row['source'] == 'Total' else row['ss'] / row['df']
    for row in anova:
        row['f'] = row['p'] = None
        if row['source'] in ('Error', 'Total', 'Pure Error'):
            continue
        denominator, denominator_df = ((pure_error['ms'], pure_error['df'])
                                       if row['source'] == 'Lack-of-Fit' else (mse, dfe))
        if denominator > 0:
            row['f'] = row['ms'] / denominator
            row['p'] = float(f_distribution.sf(row['f'], row['df'], denominator_df))
    hat = OLSInfluence(model).hat_matrix_diag
    press = float(np.sum((model.resid / (1.0 - hat)) ** 2))
    summary = {'S': math.sqrt(mse), 'r_squared': float(model.rsquared),
               'r_squared_adj': float(model.rsquared_adj),
               'r_squared_pred': 1.0 - press / total_ss if total_ss > 0 else None,
               'press': press}
    actual = pd.DataFrame({names[f.name]: table[f.name].to_numpy(dtype=float) for f in factors})
    actual['y'] = coded['y']
    uncoded = _fit(actual, all_terms)
    equation = ' + '.join(f'{uncoded.params[t]:.6g} {label(t)}'.strip() if t != 'Intercept'
                          else f'{uncoded.params[t]:.6g}' for t in uncoded.model.exog_names)
    return {
        'coding': {f.name: {'centre': linear_coding(f)[0], 'half_range': linear_coding(f)[1]}
                   for f in factors},
        'coefficients': coefficients,
        'anova': anova,
        'summary': summary,
        'equation_uncoded': f'{response} = {equation}',
        'stationary_point': _canonical(model, list(names.values()), factors),
        '_model': model,
    }


def _lack_of_fit(coded, names, sse, dfe):
    groups = coded.groupby(names)['y']
    pure_ss = float(groups.apply(lambda g: ((g - g.mean()) ** 2).sum()).sum())
    pure_df = int(len(coded) - groups.ngroups)
    if pure_df <= 0:
        return []
    return [{'source': 'Lack-of-Fit', 'df': int(dfe - pure_df), 'ss': sse - pure_ss},
            {'source': 'Pure Error', 'df': pure_df, 'ss': pure_ss}]


def _canonical(model, names, factors):
    """Stationary point x_s = -B^-1 b / 2 and the eigenvalues of B (coded units)."""
    k = len(names)
    b = np.array([model.params[n] for n in names])
    quadratic = np.zeros((k, k))
    for i, name in enumerate(names):
        quadratic[i, i] = model.params[f'I({name} ** 2)']
    for (i, a), (j, c) in itertools.combinations(enumerate(names), 2):
        quadratic[i, j] = quadratic[j, i] = model.params[f'{a}:{c}'] / 2.0
    eigenvalues = np.linalg.eigvalsh(quadratic)
    try:
        point = -0.5 * np.linalg.solve(quadratic, b)
    except np.linalg.LinAlgError:
        return {'kind': 'none (singular quadratic part)', 'eigenvalues': eigenvalues.tolist()}
    kind = ('maximum' if np.all(eigenvalues < 0) else 'minimum' if np.all(eigenvalues > 0)
            else 'saddle')
    value = float(model.predict(pd.DataFrame([dict(zip(names, point, strict=True))]))[0])
    return {'kind': kind, 'eigenvalues': eigenvalues.tolist(),
            'coded': dict(zip([f.name for f in factors], point.tolist(), strict=True)),
            'actual': {f.name: float(linear_coding(f)[0] + p * linear_coding(f)[1])
                       for f, p in zip(factors, point, strict=True)},
            'predicted': value,
            'inside_design': bool(np.all(np.abs(point) <= 1.0))}


def quadratic_row(point, exog_names, names) -> np.ndarray:
    """The model-matrix row of a coded point for terms named as ``quadratic_terms`` names them
    (evaluated directly: the optimiser calls this thousands of times, patsy is too slow)."""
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
    """Derringer-Suich desirability d in [0, 1] of one predicted ``value`` for a complete goal
    (``goal``, ``low``, ``high``, ``target``, ``weight``)."""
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
    """Goals with every key set (bounds default to the observed range of the response), each
    checked with ``check_goal``."""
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


def coded_point(factors, actual: dict) -> dict:
    """Coded levels (Minitab's linear coding, as the surfaces are fitted) of actual factor values,
    keyed by the formula-safe names the surfaces use."""
    names = _safe([f.name for f in factors])
    return {names[f.name]: (float(actual[f.name]) - linear_coding(f)[0]) / linear_coding(f)[1]
            for f in factors}


def predict(surface: dict, coded: dict) -> dict:
    """A fitted surface's prediction at one coded point (``coded_point``): ``predicted`` and the
    95 % ``prediction_interval_95`` [lo, hi] of a single new observation."""
    frame = pd.DataFrame([coded])
    summary = surface['_model'].get_prediction(frame).summary_frame(alpha=0.05)
    return {'predicted': float(summary['mean'].iloc[0]),
            'prediction_interval_95': [float(summary['obs_ci_lower'].iloc[0]),
                                       float(summary['obs_ci_upper'].iloc[0])]}


def desirability_optimum(surfaces: dict, table: pd.DataFrame, factors, goals=None,
                         starts: int = 20, seed: int = 0) -> dict:
    """Derringer-Suich optimum over the coded box [-1, 1]^k.

    ``goals``: response -> {goal: minimize|maximize|target, low, high, target, weight,
    importance}; bounds default to the observed range (``complete_goals``). The composite is
    D = (prod d_i ^ importance_i) ^ (1 / sum importance_i). Multi-start L-BFGS-B from the 3^k
    grid and ``starts`` random points. ``warnings`` lists every predicted response that cannot
    happen (``metrics.impossible``): the surface is extrapolating there.
    """
    goals = complete_goals(goals, surfaces, table)
    names = list(_safe([f.name for f in factors]).values())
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


def contributions(anova: dict) -> dict:
    """%C per factor (no error/total) from an ``anova_main_effects`` result."""
    return {row['source']: row['contribution_pct'] for row in anova['rows']
            if row['source'] not in ('error', 'total')}


def compare_with_paper(ours: dict, paper: dict) -> dict:
    """Side by side per response and a verdict on each conclusion of the paper.

    ``ours`` and ``paper``: response -> ``anova_main_effects`` result. A verdict is None where
    the response it needs was not analysed (e.g. a design too small for the ANOVA).
    """
    rig_shares = {r: contributions(a) for r, a in ours.items()}
    paper_shares = {r: contributions(a) for r, a in paper.items()}
    rig_dominant = {r: max(c, key=c.get) for r, c in rig_shares.items()}
    paper_dominant = {r: max(c, key=c.get) for r, c in paper_shares.items()}
    per_response = {}
    for response in ours:
        if response not in paper:
            continue
        mine, theirs = rig_shares[response], paper_shares[response]
        per_response[response] = {
            'contribution_pct': {'rig': mine, 'paper': theirs},
            'ranking': {'rig': sorted(mine, key=mine.get, reverse=True),
                        'paper': sorted(theirs, key=theirs.get, reverse=True)},
            'dominant': {'rig': rig_dominant[response], 'paper': paper_dominant[response]},
        }

    def verdict(found, expected):
        return all(d in expected for d in found.values()) if found else None

    verdicts = []
    for number, text, responses, expected in PAPER_CONCLUSIONS:
        responses = (responses,) if isinstance(responses, str) else responses
        on_rig = {r: rig_dominant[r] for r in responses if r in rig_dominant}
        in_paper = {r: paper_dominant[r] for r in responses if r in paper_dominant}
        verdicts.append({'conclusion': number, 'text': text, 'responses': list(responses),
                         'dominant_factor': {'rig': on_rig, 'paper': in_paper},
                         'holds_on_rig': verdict(on_rig, expected),
                         'holds_in_paper_table4': verdict(in_paper, expected)})
    return {'responses': per_response, 'conclusions': verdicts}
