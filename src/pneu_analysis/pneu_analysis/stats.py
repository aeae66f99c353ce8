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
* ``coded_point`` and ``predict``: a surface's prediction, with its interval, at a point (the
  desirability optimum over the surfaces is in ``desirability``).
* ``compare_with_paper``: contributions side by side and a verdict on each of the paper's three
  conclusions.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pandas as pd
import statsmodels.formula.api as smf
from scipy.stats import f as f_distribution
from statsmodels.stats.anova import anova_lm
from statsmodels.stats.outliers_influence import OLSInfluence, variance_inflation_factor

PAPER_CONCLUSIONS = (
    ('i', 'The external load contributes most to settling time.', 'Ts', ('m',)),
    ('ii', 'Supply pressure contributes most to maximum overshoot and ITAE.', ('OS', 'ITAE'),
     ('Ps',)),
    ('iii', 'The cylinder bore (cross-sectional area) contributes most to the maximum force.',
     'Fmax', ('d',)),
)


def formula_names(names) -> dict:
    """The names the models use for the factors (a factor called C would clash with patsy's
    C()).

    Parameters
    ----------
    names : sequence of str
        The factor names.

    Returns
    -------
    dict of str to str
        Factor name -> ``x0``, ``x1``, ... in ``names`` order.
    """
    return {name: f'x{i}' for i, name in enumerate(names)}


def anova_main_effects(table: pd.DataFrame, factor_names, response: str) -> dict:
    """Main-effects ANOVA with categorical factors (the paper's Tables 5-8).

    Parameters
    ----------
    table : DataFrame
        The trials: the factor columns and ``response``.
    factor_names : sequence of str
        The factors, each taken as categorical.
    response : str
        The response column.

    Returns
    -------
    dict
        ``rows``: one {``source``, ``df``, ``ss``, ``ms``, ``f``, ``p``, ``contribution_pct``}
        per factor, then ``error`` and ``total`` (SS in the response's unit squared, %C in %;
        None where undefined); ``r_squared`` [1].

    Raises
    ------
    ValueError
        Too few runs for an error estimate, or confounded factors (naming the response).
    """
    names = formula_names(factor_names)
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
    """Minitab's linear coding of a factor: coded = (x - centre) / half range.

    Parameters
    ----------
    factor : Factor

    Returns
    -------
    centre, half_range : float
        (low + high) / 2 and (high - low) / 2 [the factor's unit].
    """
    return (factor.low + factor.high) / 2.0, (factor.high - factor.low) / 2.0


def quadratic_terms(names):
    """The terms of the full quadratic model, grouped as Minitab groups them.

    Parameters
    ----------
    names : sequence of str
        Formula-safe factor names.

    Returns
    -------
    dict of str to list of str
        ``Linear``, ``Square`` and ``2-Way Interaction`` -> their patsy terms.
    """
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
    """Full second-order RSM in coded units (see the module docstring).

    Parameters
    ----------
    table : DataFrame
        The trials: factor columns [actual units] and ``response``.
    factors : sequence of Factor
        The factors of the model (each with at least two levels in ``table``).
    response : str
        The response column.

    Returns
    -------
    dict
        ``coding`` (factor -> {``centre``, ``half_range``}), ``coefficients`` ([{``term``,
        ``coef``, ``se``, ``t``, ``p``, ``vif``}], coded units), ``anova`` ([{``source``,
        ``df``, ``ss``, ``ms``, ``f``, ``p``}]: model, term groups and terms, error, lack of fit
        and pure error where there are replicates, total), ``summary`` ({``S``, ``r_squared``,
        ``r_squared_adj``, ``r_squared_pred``, ``press``}), ``equation_uncoded`` (str),
        ``stationary_point`` ({``kind``, ``eigenvalues``, and unless singular ``coded``,
        ``actual``, ``predicted``, ``inside_design``}) and ``_model`` (the statsmodels fit).

    Raises
    ------
    ValueError
        Too few runs for the model with an error estimate, or confounded terms.
    """
    names = formula_names([f.name for f in factors])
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


def coded_point(factors, actual: dict) -> dict:
    """Coded levels of actual factor values, as the surfaces are fitted (Minitab's coding).

    Parameters
    ----------
    factors : sequence of Factor
        The factors of the surfaces, in their order.
    actual : dict
        Factor name -> value [actual units] (other names are ignored).

    Returns
    -------
    dict of str to float
        Formula-safe name (``x0``, ``x1``, ... in ``factors`` order) -> coded level.
    """
    names = formula_names([f.name for f in factors])
    return {names[f.name]: (float(actual[f.name]) - linear_coding(f)[0]) / linear_coding(f)[1]
            for f in factors}


def predict(surface: dict, coded: dict) -> dict:
    """A fitted surface's prediction at one coded point.

    Parameters
    ----------
    surface : dict
        A ``response_surface`` result.
    coded : dict
        ``coded_point``'s coded levels.

    Returns
    -------
    dict
        ``predicted`` and ``prediction_interval_95`` ([low, high] of a single new observation,
        95 %), both in the response's unit.
    """
    frame = pd.DataFrame([coded])
    summary = surface['_model'].get_prediction(frame).summary_frame(alpha=0.05)
    return {'predicted': float(summary['mean'].iloc[0]),
            'prediction_interval_95': [float(summary['obs_ci_lower'].iloc[0]),
                                       float(summary['obs_ci_upper'].iloc[0])]}


def contributions(anova: dict) -> dict:
    """The contributions of the factors in an ANOVA.

    Parameters
    ----------
    anova : dict
        An ``anova_main_effects`` result.

    Returns
    -------
    dict of str to float
        Factor -> %C [%] (no error or total row).
    """
    return {row['source']: row['contribution_pct'] for row in anova['rows']
            if row['source'] not in ('error', 'total')}


def compare_with_paper(ours: dict, paper: dict) -> dict:
    """Side by side per response and a verdict on each conclusion of the paper.

    A verdict is None where the response it needs was not analysed (e.g. a design too small
    for the ANOVA) or where the factor it names was not varied (one level).

    Parameters
    ----------
    ours, paper : dict
        Response -> ``anova_main_effects`` result, of the rig and of Table 4.

    Returns
    -------
    dict
        ``responses``: per response in both, {``contribution_pct``, ``ranking``, ``dominant``},
        each {``rig``, ``paper``}; ``conclusions``: per conclusion of the paper, {``conclusion``
        (i, ii, iii), ``text``, ``responses``, ``dominant_factor`` ({``rig``, ``paper``}),
        ``holds_on_rig``, ``holds_in_paper_table4`` (bool or None)}.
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
        # A factor the rig did not vary (one level) cannot dominate: not tested there.
        on_rig = {r: rig_dominant[r] for r in responses
                  if r in rig_dominant and set(expected) <= set(rig_shares[r])}
        in_paper = {r: paper_dominant[r] for r in responses if r in paper_dominant}
        verdicts.append({'conclusion': number, 'text': text, 'responses': list(responses),
                         'dominant_factor': {'rig': on_rig, 'paper': in_paper},
                         'holds_on_rig': verdict(on_rig, expected),
                         'holds_in_paper_table4': verdict(in_paper, expected)})
    return {'responses': per_response, 'conclusions': verdicts}
