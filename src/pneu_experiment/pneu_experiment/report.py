"""Figures (matplotlib, PNG) and the self-contained HTML report of an analysis."""

from __future__ import annotations

import html
import itertools

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from scipy import stats as scipy_stats  # noqa: E402

from pneu_experiment.metrics import UNITS  # noqa: E402
from pneu_experiment.stats import linear_coding  # noqa: E402


def _label(factor):
    return f'{factor.name} [{factor.unit}]'


def surface_figures(surfaces, factors, out_dir) -> list[str]:
    """A 3D surface and a contour plot per response and factor pair, the third factor at its
    centre (the paper's Figs. 6-9). Returns the file names."""
    names = [f'x{i}' for i in range(len(factors))]
    files = []
    for response, surface in surfaces.items():
        model = surface['_model']
        for (i, a), (j, b) in itertools.combinations(enumerate(factors), 2):
            grid_a, grid_b = np.meshgrid(np.linspace(-1, 1, 31), np.linspace(-1, 1, 31))
            frame = pd.DataFrame({n: np.zeros(grid_a.size) for n in names})
            frame[names[i]] = grid_a.ravel()
            frame[names[j]] = grid_b.ravel()
            for k, other in enumerate(factors):
                if k not in (i, j):
                    frame[names[k]] = (other.centre - linear_coding(other)[0]) / \
                        linear_coding(other)[1]
            z = np.asarray(model.predict(frame)).reshape(grid_a.shape)
            actual_a = linear_coding(a)[0] + grid_a * linear_coding(a)[1]
            actual_b = linear_coding(b)[0] + grid_b * linear_coding(b)[1]
            held = ', '.join(f'{f.name} = {f.centre:g} {f.unit}' for k, f in enumerate(factors)
                             if k not in (i, j))
            figure = plt.figure(figsize=(11, 4.5))
            axis = figure.add_subplot(1, 2, 1, projection='3d')
            axis.plot_surface(actual_a, actual_b, z, cmap='viridis', linewidth=0)
            axis.set_xlabel(_label(a))
            axis.set_ylabel(_label(b))
            axis.set_zlabel(f'{response} [{UNITS.get(response, "")}]')
            axis = figure.add_subplot(1, 2, 2)
            contour = axis.contourf(actual_a, actual_b, z, levels=15, cmap='viridis')
            axis.contour(actual_a, actual_b, z, levels=15, colors='k', linewidths=0.3)
            figure.colorbar(contour, ax=axis, label=f'{response} [{UNITS.get(response, "")}]')
            axis.set_xlabel(_label(a))
            axis.set_ylabel(_label(b))
            figure.suptitle(f'{response} vs {a.name} and {b.name} ({held})')
            name = f'surface_{response}_{a.name}_{b.name}.png'
            figure.savefig(out_dir / name, dpi=90, bbox_inches='tight')
            plt.close(figure)
            files.append(name)
    return files


def main_effects_figure(table, factors, responses, out_dir) -> str:
    """Mean response per factor level, one row per response."""
    figure, axes = plt.subplots(len(responses), len(factors), figsize=(3.2 * len(factors),
                                2.4 * len(responses)), squeeze=False, sharey='row')
    for r, response in enumerate(responses):
        for c, factor in enumerate(factors):
            means = table.groupby(factor.name)[response].mean()
            axes[r, c].plot(means.index, means.values, 'o-')
            axes[r, c].axhline(table[response].mean(), color='grey', linestyle='--', lw=0.8)
            axes[r, c].set_xlabel(_label(factor))
            if c == 0:
                axes[r, c].set_ylabel(f'{response} [{UNITS.get(response, "")}]')
    figure.suptitle('Main effects (mean of each level; dashed: grand mean)')
    figure.tight_layout()
    figure.savefig(out_dir / 'main_effects.png', dpi=90)
    plt.close(figure)
    return 'main_effects.png'


def residual_figures(surfaces, out_dir) -> list[str]:
    """Residuals vs fitted and a normal probability plot per response (the RSM fit)."""
    files = []
    for response, surface in surfaces.items():
        model = surface['_model']
        figure, (left, right) = plt.subplots(1, 2, figsize=(9, 3.6))
        left.scatter(model.fittedvalues, model.resid, s=14)
        left.axhline(0.0, color='grey', lw=0.8)
        left.set_xlabel(f'fitted {response}')
        left.set_ylabel('residual')
        left.set_title('Residuals vs fitted')
        scipy_stats.probplot(model.resid, dist='norm', plot=right)
        right.set_title('Normal probability plot of residuals')
        figure.suptitle(f'{response}: second-order model')
        figure.tight_layout()
        name = f'residuals_{response}.png'
        figure.savefig(out_dir / name, dpi=90)
        plt.close(figure)
        files.append(name)
    return files


def step_response_figure(trajectories: dict, table, out_dir, setpoint=0.1) -> str:
    """Step responses of all trials overlaid (the paper's Fig. 5)."""
    figure, axis = plt.subplots(figsize=(9, 4.5))
    for trial, data in sorted(trajectories.items()):
        axis.plot(data['t'], np.asarray(data['x']) * 1e3, lw=0.8, label=f'trial {trial}')
    axis.axhline(setpoint * 1e3, color='k', lw=0.6, linestyle='--')
    axis.fill_between([0, max(np.max(d['t']) for d in trajectories.values())],
                      setpoint * 0.98e3, setpoint * 1.02e3, color='grey', alpha=0.2,
                      label='+-2 % band')
    axis.set_xlabel('time [s]')
    axis.set_ylabel('position [mm]')
    axis.set_title('Step responses 0 -> 100 mm')
    if len(trajectories) <= 27:
        axis.legend(fontsize=6, ncol=3, loc='lower right')
    figure.tight_layout()
    figure.savefig(out_dir / 'step_responses.png', dpi=90)
    plt.close(figure)
    return 'step_responses.png'


def _table_html(rows, columns) -> str:
    head = ''.join(f'<th>{html.escape(c)}</th>' for c in columns)
    body = ''
    for row in rows:
        cells = ''
        for c in columns:
            value = row.get(c)
            text = '' if value is None else (f'{value:.5g}' if isinstance(value, float)
                                             else str(value))
            cells += f'<td>{html.escape(text)}</td>'
        body += f'<tr>{cells}</tr>'
    return f'<table><tr>{head}</tr>{body}</table>'


def _verdict(holds) -> str:
    return 'not tested' if holds is None else ('yes' if holds else 'no')


def write_html(path, analysis: dict, figures: list[str]) -> None:
    """The report: summary, tables and figures (PNG files beside it in figures/)."""
    parts = ['<!DOCTYPE html><html><head><meta charset="utf-8"><title>pneu-rig analysis</title>',
             '<style>body{font-family:sans-serif;max-width:1100px;margin:auto}table{border-'
             'collapse:collapse;margin:8px 0}td,th{border:1px solid #bbb;padding:2px 6px;'
             'text-align:right}img{max-width:100%}</style></head><body>',
             '<h1>Servo-pneumatic rig: RSM and ANOVA</h1>',
             f'<p>Trials analysed: {analysis["n_trials"]}; excluded: '
             f'{html.escape(str(analysis["excluded_trials"]) or "none")}.</p>']
    for response, reason in analysis.get('skipped', {}).items():
        parts.append(f'<p><b>{html.escape(response)}</b>: {html.escape(reason)}</p>')
    columns = ['source', 'df', 'ss', 'ms', 'f', 'p', 'contribution_pct']
    for response, anova in analysis['anova_main_effects'].items():
        parts.append(f'<h2>{response}: main-effects ANOVA (R-sq = '
                     f'{100 * anova["r_squared"]:.2f} %)</h2>')
        parts.append(_table_html(anova['rows'], columns))
        surface = analysis['rsm'].get(response)
        if surface:
            summary = surface['summary']
            parts.append(f'<h3>Second-order model (coded units)</h3><p>S = {summary["S"]:.4g}, '
                         f'R-sq = {100 * summary["r_squared"]:.2f} %, R-sq(adj) = '
                         f'{100 * summary["r_squared_adj"]:.2f} %, R-sq(pred) = '
                         f'{100 * (summary["r_squared_pred"] or float("nan")):.2f} %</p>')
            parts.append(_table_html(surface['coefficients'],
                                     ['term', 'coef', 'se', 't', 'p', 'vif']))
            parts.append(_table_html(surface['anova'], ['source', 'df', 'ss', 'ms', 'f', 'p']))
            parts.append(f'<p>Uncoded: <code>{html.escape(surface["equation_uncoded"])}</code>'
                         f'</p><p>Stationary point: '
                         f'{html.escape(str(surface["stationary_point"]))}</p>')
    if analysis.get('optimum'):
        optimum = analysis['optimum']
        parts.append(f'<h2>Desirability optimum (D = {optimum["composite_desirability"]:.3f})'
                     f'</h2><p>{html.escape(str(optimum["actual"]))}</p>')
        parts.append(_table_html([{'response': r, 'predicted': v['predicted'],
                                   'PI low': v['prediction_interval_95'][0],
                                   'PI high': v['prediction_interval_95'][1],
                                   'd': v['desirability']}
                                  for r, v in optimum['responses'].items()],
                                 ['response', 'predicted', 'PI low', 'PI high', 'd']))
    if analysis.get('comparison'):
        parts.append('<h2>Comparison with the paper</h2>')
        rows = [{'conclusion': c['conclusion'], 'text': c['text'],
                 'holds on rig': _verdict(c['holds_on_rig']),
                 'holds in Table 4': _verdict(c['holds_in_paper_table4'])}
                for c in analysis['comparison']['conclusions']]
        parts.append(_table_html(rows, ['conclusion', 'text', 'holds on rig',
                                        'holds in Table 4']))
        for response, entry in analysis['comparison']['responses'].items():
            rig, paper = entry['contribution_pct']['rig'], entry['contribution_pct']['paper']
            parts.append(_table_html([{'response': response, 'source': s, 'rig %C': rig[s],
                                       'paper %C': paper.get(s)} for s in rig],
                                     ['response', 'source', 'rig %C', 'paper %C']))
    parts.append('<h2>Figures</h2>')
    parts += [f'<p><img src="figures/{name}" alt="{name}"></p>' for name in figures]
    parts.append('</body></html>')
    path.write_text('\n'.join(parts))
