"""What a sweep's dataset says: ``summary.json`` (the probability of each of the paper's
conclusions with a 95 % interval, quantiles of every %C, and with a Sobol sample the indices of
each unknown) and ``sweep.html`` (histograms and index bars)."""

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
        ``S1_conf``, ``ST``, ``ST_conf`` ({unknown: index [1]}) and ``decides`` (the unknown
        of the largest total index). A response with a missing value in any sample has
        ``output`` and ``why_none`` (the reason) instead: the Saltelli estimator needs every
        row.
    """
    from SALib.analyze import sobol  # late: only a Sobol study needs it

    found = {}
    for response in RESPONSES:
        column = f'C_{response}_{NAMED_FACTOR[response]}'
        if NAMED_FACTOR[response] not in factor_names:
            continue
        values = table[column].to_numpy(dtype=float)
        missing = int((~np.isfinite(values)).sum())
        if missing:
            found[response] = {'output': column,
                               'why_none': f'{missing} samples have no {column} (invalid plant '
                                           'or too few settled trials)'}
            continue
        result = sobol.analyze(spec.salib_problem(), values, calc_second_order=False,
                               seed=spec.seed)
        names = [p.name for p in spec.parameters]
        entry = {'output': column}
        for key in ('S1', 'S1_conf', 'ST', 'ST_conf'):
            entry[key] = {n: float(v) for n, v in zip(names, result[key], strict=True)}
        entry['decides'] = max(names, key=lambda n: entry['ST'][n])
        found[response] = entry
    return found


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
        ``conclusions`` {number: {text, responses, ``probability``'s keys}}; ``contribution_pct``
        {response: {factor: ``quantiles``}} [%]; ``settled`` and ``fmax_median_dev``,
        ``fmax_max_dev`` [1] quantiles; ``sobol`` (``sobol_indices``, or None for a random
        sample).
    """
    invalid = table[table['error'] != '']
    conclusions = {}
    for number, text, responses, _ in stats.PAPER_CONCLUSIONS:
        conclusions[number] = {'text': text, 'responses': [responses] if isinstance(
            responses, str) else list(responses), **probability(table[f'holds_{number}'])}
    return {'samples': int(len(table)), 'method': spec.method, 'seed': spec.seed,
            'parameters': [p.name for p in spec.parameters],
            'invalid': int(len(invalid)),
            'invalid_reasons': {str(k): int(v) for k, v in
                                invalid['error'].value_counts().items()},
            'conclusions': conclusions,
            'contribution_pct': {r: {f: quantiles(table[f'C_{r}_{f}']) for f in factor_names}
                                 for r in RESPONSES},
            'settled': quantiles(table['settled']),
            'fmax_median_dev': quantiles(table['fmax_median_dev']),
            'fmax_max_dev': quantiles(table['fmax_max_dev']),
            'sobol': sobol_indices(table, spec, factor_names) if spec.method == 'sobol'
            else None}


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

    names = list(entry['ST'])
    figure, axes = plt.subplots(figsize=(6, 3))
    positions = np.arange(len(names))
    axes.bar(positions - 0.2, [entry['S1'][n] for n in names], 0.4, label='first order',
             yerr=[entry['S1_conf'][n] for n in names])
    axes.bar(positions + 0.2, [entry['ST'][n] for n in names], 0.4, label='total',
             yerr=[entry['ST_conf'][n] for n in names])
    axes.set_xticks(positions, names, rotation=20, fontsize=8)
    axes.set_ylabel(f'Sobol index on {entry["output"]}')
    axes.legend()
    figure.tight_layout()
    name = f'sobol_{response}.png'
    figure.savefig(folder / name, dpi=90)
    plt.close(figure)
    return name


def write(out, table: pd.DataFrame, spec: Spec, factor_names) -> dict:
    """Write ``summary.json``, ``sweep.html`` and ``figures/`` into ``out``.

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
    (out / 'figures').mkdir(exist_ok=True)
    rows = [{'conclusion': f'({n}) {c["text"]}', 'tested': c['tested'],
             'P(holds)': c['probability'],
             '95 % interval': (None if c['interval_95'] is None else
                               f'{c["interval_95"][0]:.3f}-{c["interval_95"][1]:.3f}'),
             'decided by': _decider(result, c['responses'])}
            for n, c in result['conclusions'].items()]
    parts = [f'<h1>Sweep: {result["samples"]} samples ({spec.method}, seed {spec.seed})</h1>',
             f'<p>Uncertain: {", ".join(result["parameters"])}. Invalid plants: '
             f'{result["invalid"]}.</p>',
             html.table(rows, list(rows[0]))]
    for response in RESPONSES:
        parts.append(f'<h2>{response}</h2><img src="figures/'
                     f'{_histogram(table, response, factor_names, out / "figures")}">')
        entry = (result['sobol'] or {}).get(response, {})
        if 'ST' in entry:
            parts.append(f'<img src="figures/{_bars(entry, response, out / "figures")}">')
        elif 'why_none' in entry:
            parts.append(f'<p class="warning">No Sobol indices: {entry["why_none"]}</p>')
    (out / 'sweep.html').write_text(html.page('pneu-rig sweep', parts))
    return result


def _decider(result, responses) -> str | None:
    found = [f'{r}: {result["sobol"][r]["decides"]}' for r in responses
             if result['sobol'] and 'decides' in result['sobol'].get(r, {})]
    return ', '.join(found) if found else None
