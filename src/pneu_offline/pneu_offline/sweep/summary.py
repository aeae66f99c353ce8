"""What a sweep's dataset says: ``summary.json`` (the probability of each of the paper's
conclusions with a 95 % interval, quantiles of every %C, and with a Sobol sample the indices of
each unknown), ``summary.md`` (the same as tables, for the docs) and ``sweep.html`` (histograms
and index bars)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.stats import binomtest

from pneu_analysis import html, stats
from pneu_analysis.jsonsafe import json_safe
from pneu_analysis.metrics import RESPONSES
from pneu_offline.sweep.spec import Spec

QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)
# Per-sample levels whose quantiles the summary gives, with their units.
LEVELS = {'settled': 'trials', 'Ts_mean': 's', 'Ts_max': 's', 'OS_max': '%',
          'fmax_median_dev': '1', 'fmax_max_dev': '1'}
# The given-data estimator's class means carry an upward bias of about (classes - 1) / n: below
# 100 values it is no longer small against the indices it should tell apart.
MIN_GIVEN_DATA = 100
# The factor each response's conclusion names (m for Ts, Ps for OS and ITAE, d for Fmax): its %C
# decides the verdict, so the Sobol indices are computed on it.
NAMED_FACTOR = {response: expected[0] for _, _, responses, expected in stats.PAPER_CONCLUSIONS
                for response in ((responses,) if isinstance(responses, str) else responses)}


def probability(holds: pd.Series) -> dict:
    """The share of samples in which a conclusion holds, over those that tested it.

    Parameters
    ----------
    holds : pandas.Series
        One verdict per sample: True, False or missing (not tested: invalid plant or no ANOVA).

    Returns
    -------
    dict
        ``tested`` and ``holds`` (counts), ``probability`` [1] and ``interval_95`` [1]
        (Clopper-Pearson, exact), None when no sample tested it.
    """
    tested = holds.dropna().astype(bool)
    count, hits = int(len(tested)), int(tested.sum())
    if not count:
        return {'tested': 0, 'holds': 0, 'probability': None, 'interval_95': None}
    interval = binomtest(hits, count).proportion_ci(0.95, method='exact')
    return {'tested': count, 'holds': hits, 'probability': hits / count,
            'interval_95': [float(interval.low), float(interval.high)]}


def quantiles(values: pd.Series) -> dict:
    """Quantiles of the finite values.

    Parameters
    ----------
    values : pandas.Series
        One value per sample (NaN where there is none), in the column's unit.

    Returns
    -------
    dict
        ``n`` (finite values) and {str(q): value} at each of ``QUANTILES`` (None without
        values).
    """
    finite = values.to_numpy(dtype=float)
    finite = finite[np.isfinite(finite)]
    found = {str(q): (float(np.quantile(finite, q)) if len(finite) else None) for q in QUANTILES}
    return {'n': int(len(finite)), **found}


def _dominant_outputs(table: pd.DataFrame, factor_names):
    """(response, column, values) of each response's %C for its named factor, for the factors
    of this design."""
    for response in RESPONSES:
        if NAMED_FACTOR[response] in factor_names:
            column = f'C_{response}_{NAMED_FACTOR[response]}'
            yield response, column, table[column].to_numpy(dtype=float)


def sobol_indices(table: pd.DataFrame, spec: Spec, factor_names) -> dict:
    """First-order and total Sobol indices of each unknown on the named factor's %C of each
    response (``NAMED_FACTOR``), with 95 % confidence half widths.

    Parameters
    ----------
    table : pandas.DataFrame
        The dataset of a Sobol sweep (``engine.read_dataset``), in Saltelli's row order.
    spec : Spec
        The sweep's spec (``method: sobol``).
    factor_names : sequence of str
        The design's factors; a response whose named factor is not among them is left out.

    Returns
    -------
    dict
        {response: entry}: ``output`` (the column, ``C_<response>_<factor>`` [%]), ``S1``,
        ``S1_conf``, ``ST``, ``ST_conf`` ({unknown: index [1]}), ``decides`` (the unknown
        of the largest total index) and ``clear`` (``_lead``). Saltelli's estimator needs every
        row: a response that some samples lack gets ``given_data``'s entry from the rows that
        have it (first-order indices only) and ``why_no_total`` (how many lack it and why).
    """
    from SALib.analyze import sobol  # late: only a Sobol study needs it

    found = {}
    for response, column, values in _dominant_outputs(table, factor_names):
        lacking = ~np.isfinite(values)
        if lacking.any():
            invalid = int((lacking & (table['error'] != '').to_numpy()).sum())
            found[response] = {**given_data(table, spec, column, values), 'why_no_total': (
                f'{int(lacking.sum())} samples have no {column}: {invalid} invalid plants, the '
                f'others no ANOVA of {response} (the same {response} in every settled trial, '
                'e.g. no overshoot, or too few settled trials)')}
            continue
        result = sobol.analyze(spec.salib_problem(), values, calc_second_order=False,
                               seed=spec.seed)
        names = [p.name for p in spec.parameters]
        entry = {'output': column}
        for key in ('S1', 'S1_conf', 'ST', 'ST_conf'):
            entry[key] = {n: float(v) for n, v in zip(names, result[key], strict=True)}
        entry.update(_lead(entry, 'ST'))
        found[response] = entry
    return found


def first_order_indices(table: pd.DataFrame, spec: Spec, factor_names) -> dict:
    """First-order indices of each unknown on the named factor's %C of each response, estimated
    from an independent (``random``) sample as it is (``given_data``). Total indices need a
    Saltelli sample.

    Parameters
    ----------
    table : pandas.DataFrame
        The dataset of a ``random`` sweep (``engine.read_dataset``).
    spec : Spec
        The sweep's spec (its draws are recomputed from the seed).
    factor_names : sequence of str
        The design's factors; a response whose named factor is not among them is left out.

    Returns
    -------
    dict
        {response: ``given_data``'s entry}.
    """
    return {response: given_data(table, spec, column, values)
            for response, column, values in _dominant_outputs(table, factor_names)}


def given_data(table: pd.DataFrame, spec: Spec, column: str, values) -> dict:
    """First-order indices of each unknown on one output, from the samples that have a value:
    the share of the output's variance that each unknown's classes explain (SALib's given-data
    estimator, ``delta.analyze`` with ``method='sobol'``), with bootstrap 95 % half widths.

    Parameters
    ----------
    table : pandas.DataFrame
        The dataset (its ``sample`` column: the draws are recomputed from the seed).
    spec : Spec
        The sweep's spec.
    column : str
        The output's column (``C_<response>_<factor>`` [%]).
    values : numpy.ndarray
        Its values, one per row of ``table`` (NaN where a sample has none).

    Returns
    -------
    dict
        ``output`` (``column``), ``n`` (the samples with a value), ``S1`` and ``S1_conf``
        ({unknown: index [1]}), ``decides`` (the unknown of the largest S1) and ``clear``
        (``_lead``); with fewer than ``MIN_GIVEN_DATA`` values, ``output``, ``n`` and
        ``why_none`` instead.
    """
    from SALib.analyze import delta  # late: only a summary with indices needs it

    keep = np.isfinite(values)
    entry = {'output': column, 'n': int(keep.sum())}
    if entry['n'] < MIN_GIVEN_DATA:
        return {**entry, 'why_none': f'{entry["n"]} samples have {column}, fewer than '
                                     f'{MIN_GIVEN_DATA}'}
    unit = spec.unit_draws()[table['sample'].to_numpy()]
    result = delta.analyze(spec.salib_problem(), unit[keep], values[keep], method='sobol',
                           seed=spec.seed)
    names = [p.name for p in spec.parameters]
    for key in ('S1', 'S1_conf'):
        entry[key] = {n: float(v) for n, v in zip(names, result[key], strict=True)}
    return {**entry, **_lead(entry, 'S1')}


def _lead(entry: dict, index: str) -> dict:
    """The unknown of the largest ``index`` and whether its 95 % interval is clear of every
    other's (else the estimate does not tell it from the runner-up)."""
    ranked = sorted(entry[index], key=lambda n: entry[index][n], reverse=True)
    top, low = ranked[0], entry[index][ranked[0]] - entry[f'{index}_conf'][ranked[0]]
    clear = all(entry[index][n] + entry[f'{index}_conf'][n] < low for n in ranked[1:])
    return {'decides': top, 'clear': bool(clear)}


def summarize(table: pd.DataFrame, spec: Spec, factor_names) -> dict:
    """``summary.json``'s content.

    Parameters
    ----------
    table : pandas.DataFrame
        The dataset (``engine.read_dataset``).
    spec : Spec
        The sweep's spec.
    factor_names : sequence of str
        The design's factors.

    Returns
    -------
    dict
        ``samples``, ``invalid`` (count) and ``invalid_reasons`` ({reason: count});
        ``conclusions`` {number: {text, responses, ``probability``'s keys, ``on_every_response``
        (``probability``'s keys over the samples that judged it on every one of its responses)}};
        ``contribution_pct``
        {response: {factor: ``quantiles``}} [%]; quantiles of ``settled``, ``Ts_mean``,
        ``Ts_max`` [s], ``OS_max`` [%], ``fmax_median_dev`` and ``fmax_max_dev`` [1]; ``sobol``
        (``sobol_indices``, or None without a Sobol sample); ``first_order``
        (``first_order_indices`` of a ``random`` sample, else None).
    """
    invalid = table[table['error'] != '']
    conclusions = {}
    for number, text, responses, expected in stats.PAPER_CONCLUSIONS:
        responses = [responses] if isinstance(responses, str) else list(responses)
        holds = table[f'holds_{number}']
        # The analysis judges a conclusion on the responses that have an ANOVA: where no trial
        # overshoots, (ii) is judged on ITAE alone. on_every_response counts only the samples
        # that judged it on all of its responses.
        every = np.logical_and.reduce([np.isfinite(table[f'C_{r}_{expected[0]}'].to_numpy(
            dtype=float)) for r in responses])
        conclusions[number] = {'text': text, 'responses': responses, **probability(holds),
                               'on_every_response': probability(holds[every])}
    return {'samples': int(len(table)), 'method': spec.method, 'seed': spec.seed,
            'parameters': [p.name for p in spec.parameters],
            'invalid': int(len(invalid)),
            'invalid_reasons': {str(k): int(v) for k, v in
                                invalid['error'].value_counts().items()},
            'conclusions': conclusions,
            'contribution_pct': {r: {f: quantiles(table[f'C_{r}_{f}']) for f in factor_names}
                                 for r in RESPONSES},
            **{column: quantiles(table[column]) for column in LEVELS},
            'sobol': sobol_indices(table, spec, factor_names) if spec.method == 'sobol'
            else None,
            'first_order': first_order_indices(table, spec, factor_names)
            if spec.method == 'random' else None}


def _histogram(table, response, factor_names, folder: Path) -> str:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(figsize=(6, 3))
    for factor in factor_names:
        values = table[f'C_{response}_{factor}'].to_numpy(dtype=float)
        axes.hist(values[np.isfinite(values)], bins=40, range=(0, 100), alpha=0.5, label=factor)
    axes.set_xlabel(f'%C on {response} [%]')
    axes.set_ylabel('samples')
    axes.legend()
    figure.tight_layout()
    name = f'hist_{response}.png'
    figure.savefig(folder / name, dpi=90)
    plt.close(figure)
    return name


def _bars(entry, response, folder: Path) -> str:
    import matplotlib.pyplot as plt

    names = list(entry['S1'])
    figure, axes = plt.subplots(figsize=(6, 3))
    positions = np.arange(len(names))
    axes.bar(positions - 0.2, [entry['S1'][n] for n in names], 0.4, label='first order',
             yerr=[entry['S1_conf'][n] for n in names])
    if 'ST' in entry:  # a Saltelli sample's; a random sample has first-order indices only
        axes.bar(positions + 0.2, [entry['ST'][n] for n in names], 0.4, label='total',
                 yerr=[entry['ST_conf'][n] for n in names])
    axes.set_xticks(positions, names, rotation=20, fontsize=8)
    axes.set_ylabel(f'Sobol index on {entry["output"]}')
    axes.legend()
    figure.tight_layout()
    name = f'indices_{response}.png'
    figure.savefig(folder / name, dpi=90)
    plt.close(figure)
    return name


def write(out, table: pd.DataFrame, spec: Spec, factor_names) -> dict:
    """Write ``summary.json``, ``summary.md``, ``sweep.html`` and ``figures/`` into ``out``.

    Parameters
    ----------
    out : path-like
        The sweep folder.
    table, spec, factor_names
        As for ``summarize``.

    Returns
    -------
    dict
        The summary (``summarize``).
    """
    out = Path(out)
    result = summarize(table, spec, factor_names)
    (out / 'summary.json').write_text(json.dumps(json_safe(result), indent=1))
    (out / 'summary.md').write_text(markdown(result, factor_names))
    (out / 'figures').mkdir(exist_ok=True)
    rows = [{'conclusion': f'({n}) {c["text"]}', 'tested': c['tested'],
             'P(holds)': c['probability'],
             '95 % interval': (None if c['interval_95'] is None else
                               f'{c["interval_95"][0]:.3f}-{c["interval_95"][1]:.3f}'),
             'judged on every response: tested': c['on_every_response']['tested'],
             'P(holds) there': c['on_every_response']['probability'],
             'decided by': _decider(result, c['responses'])}
            for n, c in result['conclusions'].items()]
    parts = [f'<h1>Sweep: {result["samples"]} samples ({spec.method}, seed {spec.seed})</h1>',
             f'<p>Uncertain: {", ".join(result["parameters"])}. Invalid plants: '
             f'{result["invalid"]}.</p>',
             html.table(rows, list(rows[0]))]
    for response in RESPONSES:
        parts.append(f'<h2>{response}</h2><img src="figures/'
                     f'{_histogram(table, response, factor_names, out / "figures")}">')
        entry = (result['sobol'] or result['first_order'] or {}).get(response, {})
        if 'S1' in entry:
            parts.append(f'<img src="figures/{_bars(entry, response, out / "figures")}">')
            if 'why_no_total' in entry:
                parts.append(f'<p class="warning">First-order indices only (given-data '
                             f'estimate): {entry["why_no_total"]}</p>')
        elif 'why_none' in entry:
            parts.append(f'<p class="warning">No Sobol indices: {entry["why_none"]}</p>')
    (out / 'sweep.html').write_text(html.page('pneu-rig sweep', parts))
    return result


def _decider(result, responses) -> str | None:
    indices = result['sobol'] or result['first_order'] or {}
    found = []
    for response in responses:
        entry = indices.get(response, {})
        if 'decides' in entry:
            notes = [note for note, shown in (('first order only', 'why_no_total' in entry),
                                              ('not clear of the others', not entry['clear']))
                     if shown]
            found.append(f'{response}: {entry["decides"]}'
                         + (f' ({", ".join(notes)})' if notes else ''))
    return ', '.join(found) if found else None


def _interval(entry) -> str:
    low, high = entry['interval_95']
    return f'{entry["probability"]:.3f} ({low:.3f}-{high:.3f})'


def markdown(result: dict, factor_names) -> str:
    """``summary.json``'s content as a markdown page (what docs/sweep-report/ shows).

    Parameters
    ----------
    result : dict
        The summary (``summarize``).
    factor_names : sequence of str
        The design's factors.

    Returns
    -------
    str
        The page: the probability of each conclusion with its 95 % interval [1] and the unknown
        that decides it, the median and 5-95 % range of every %C [%] and level (units as
        ``LEVELS``), and with a Sobol sample the indices [1] with their 95 % half widths.
    """
    lines = [f'# Sweep: {result["samples"]} samples ({result["method"]}, seed {result["seed"]})',
             '', 'Written by `ros2 run pneu_offline sweep` from this folder\'s dataset '
             '(`summary.json` holds the same numbers; `sweep.html` the figures).', '',
             f'Unknowns: {", ".join(f"`{p}`" for p in result["parameters"])}. Samples whose '
             f'draws make an invalid plant: {result["invalid"]}.', '',
             '| conclusion | tested | holds | P(holds) (95 % interval) | judged on every response: '
             'tested, P(holds) | decided by |', '| --- | --- | --- | --- | --- | --- |']
    for number, entry in result['conclusions'].items():
        shown = 'not tested' if entry['probability'] is None else _interval(entry)
        every = entry['on_every_response']
        shown_every = (f'{every["tested"]}, '
                       + ('not tested' if every['probability'] is None else _interval(every)))
        lines.append(f'| ({number}) {entry["text"]} | {entry["tested"]} | {entry["holds"]} | '
                     f'{shown} | {shown_every} | {_decider(result, entry["responses"]) or "-"} |')
    lines += ['', '%C of each factor (main-effects ANOVA of the settled trials), median '
              '[5 %-95 %]:', '', '| response | ' + ' | '.join(factor_names) + ' |',
              '| --- |' + ' --- |' * len(factor_names)]
    for response, by_factor in result['contribution_pct'].items():
        lines.append(f'| {response} | ' + ' | '.join(_spread(by_factor[f])
                                                    for f in factor_names) + ' |')
    lines += ['', '| per sample | median [5 %-95 %] |', '| --- | --- |']
    lines += [f'| {column} [{unit}] | {_spread(result[column])} |'
              for column, unit in LEVELS.items()]
    for response, entry in (result['sobol'] or result['first_order'] or {}).items():
        lines += ['', _index_heading(entry, response), '']
        if 'why_none' in entry:
            lines.append(f'none: {entry["why_none"]}')
            continue
        total = 'ST' in entry
        lines += ['| unknown | first order S1 |' + (' total ST |' if total else ''),
                  '| --- | --- |' + (' --- |' if total else '')]
        lines += [f'| {name}{" (decides)" if name == entry["decides"] else ""} | '
                  f'{entry["S1"][name]:.3f} +- {entry["S1_conf"][name]:.3f} |'
                  + (f' {entry["ST"][name]:.3f} +- {entry["ST_conf"][name]:.3f} |' if total
                     else '') for name in entry['S1']]
    return '\n'.join(lines) + '\n'


def _index_heading(entry, response) -> str:
    if 'why_no_total' in entry:
        return (f'First-order indices on `{entry["output"]}` ({response}), given-data estimate '
                f'from the {entry["n"]} samples that have it (95 % bootstrap half widths); no '
                f'total indices, as Saltelli\'s estimator needs every sample and '
                f'{entry["why_no_total"]}:')
    if 'n' in entry:
        return (f'First-order indices on `{entry["output"]}` ({response}), given-data estimate '
                f'from {entry["n"]} independent samples (95 % bootstrap half widths; total '
                'indices need a Saltelli sample):')
    return f'Sobol indices on `{entry["output"]}` ({response}), 95 % half widths:'


def _spread(entry) -> str:
    if not entry['n']:
        return '-'
    return f'{entry["0.5"]:.3g} [{entry["0.05"]:.3g}-{entry["0.95"]:.3g}]'
