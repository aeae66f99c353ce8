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

from pneu_analysis.html import page  # noqa: E402
from pneu_analysis.html import table as html_table  # noqa: E402
from pneu_analysis.metrics import UNITS  # noqa: E402
from pneu_analysis.stats import linear_coding  # noqa: E402


def _label(factor):
    return f'{factor.name} [{factor.unit}]'


def surface_figures(surfaces, factors, out_dir) -> list[str]:
    """A 3D surface and a contour plot per response and factor pair, the other factors at their
    centre (the paper's Figs. 6-9).

    Parameters
    ----------
    surfaces : dict
        Response -> ``stats.response_surface`` result.
    factors : sequence of Factor
        The factors the surfaces were fitted in.
    out_dir : Path
        Where the PNG files are written.

    Returns
    -------
    list of str
        The file names (``surface_<response>_<a>_<b>.png``).
    """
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
            # a fixed layout: bbox_inches='tight' would draw every figure twice
            figure.subplots_adjust(left=0.02, right=0.93, bottom=0.12, top=0.88, wspace=0.25)
            name = f'surface_{response}_{a.name}_{b.name}.png'
            figure.savefig(out_dir / name, dpi=90)
            plt.close(figure)
            files.append(name)
    return files


def main_effects_figure(table, factors, responses, out_dir) -> str:
    """Mean response per factor level, one row per response.

    Parameters
    ----------
    table : DataFrame
        The trials.
    factors : sequence of Factor
        One column of plots each.
    responses : sequence of str
        One row of plots each.
    out_dir : Path
        Where the PNG file is written.

    Returns
    -------
    str
        The file name, ``main_effects.png``.
    """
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
    """Residuals vs fitted and a normal probability plot of each RSM fit.

    Parameters
    ----------
    surfaces : dict
        Response -> ``stats.response_surface`` result.
    out_dir : Path
        Where the PNG files are written.

    Returns
    -------
    list of str
        The file names (``residuals_<response>.png``).
    """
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


def step_title(trajectories: dict, setpoints: dict) -> str:
    """The step-response figure's title, from the data.

    Parameters
    ----------
    trajectories : dict
        trial -> {``t`` [s], ``x`` [m]}.
    setpoints : dict
        trial -> setpoint [m] ({} when none was recorded).

    Returns
    -------
    str
        The median initial position -> the setpoints, in mm.
    """
    start = np.median([float(np.asarray(d['x'])[0]) for d in trajectories.values()])
    targets = sorted(set(setpoints.values()))
    if not targets:
        return 'Step responses (setpoint not recorded)'
    return (f'Step responses {start * 1e3:.3g} -> '
            + ', '.join(f'{t * 1e3:.3g}' for t in targets) + ' mm')


def step_response_figure(trajectories: dict, setpoints: dict, out_dir) -> str:
    """Step responses of all trials overlaid (the paper's Fig. 5), each setpoint dashed with
    its +-2 % band.

    Parameters
    ----------
    trajectories : dict
        trial -> {``t`` [s], ``x`` [m]}.
    setpoints : dict
        trial -> setpoint [m] ({} when none was recorded: no setpoint drawn).
    out_dir : Path
        Where the PNG file is written.

    Returns
    -------
    str
        The file name, ``step_responses.png``.
    """
    figure, axis = plt.subplots(figsize=(9, 4.5))
    for trial, data in sorted(trajectories.items()):
        axis.plot(data['t'], np.asarray(data['x']) * 1e3, lw=0.8, label=f'trial {trial}')
    end = max(np.max(d['t']) for d in trajectories.values())
    for setpoint in sorted(set(setpoints.values())):
        trials = [t for t in trajectories if setpoints.get(t) == setpoint]
        step = abs(setpoint - np.median([np.asarray(trajectories[t]['x'])[0] for t in trials]))
        axis.axhline(setpoint * 1e3, color='k', lw=0.6, linestyle='--')
        axis.fill_between([0, end], (setpoint - 0.02 * step) * 1e3,
                          (setpoint + 0.02 * step) * 1e3, color='grey', alpha=0.2,
                          label=f'{setpoint * 1e3:.3g} mm +-2 % of the step')
    axis.set_xlabel('time [s]')
    axis.set_ylabel('position [mm]')
    axis.set_title(step_title(trajectories, setpoints))
    if len(trajectories) <= 27:
        axis.legend(fontsize=6, ncol=3, loc='lower right')
    figure.tight_layout()
    figure.savefig(out_dir / 'step_responses.png', dpi=90)
    plt.close(figure)
    return 'step_responses.png'


def _text(value) -> str:
    """A cell: numbers to 5 significant digits, None and non-finite numbers as a dash."""
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return '-'
    if isinstance(value, bool):
        return 'yes' if value else 'no'
    if isinstance(value, float):
        return f'{value:.5g}'
    return str(value)


def _percent(fraction) -> str:
    return '-' if fraction is None else f'{100 * fraction:.2f} %'


def _table_html(rows, columns, headers=None) -> str:
    return html_table(rows, columns, headers, text=_text)


def _verdict(holds) -> str:
    return 'not tested' if holds is None else ('yes' if holds else 'no')


def _warnings_html(items) -> str:
    return ''.join(f'<p class="warning">WARNING: {html.escape(w)}</p>' for w in items)


def write_html(path, analysis: dict, figures: list[str]) -> None:
    """The report: summary, trials, tables, the comparison with the paper and the figures.

    Parameters
    ----------
    path : Path
        The HTML file written.
    analysis : dict
        The analysis in its JSON form (``json_safe``; None for what is missing).
    figures : list of str
        PNG file names in ``figures/`` beside ``path``.
    """
    parts = ['<h1>Servo-pneumatic rig: RSM and ANOVA</h1>',
             f'<p>Trials analysed: {analysis["n_trials"]}; excluded: '
             f'{len(analysis["excluded_trials"])}.</p>']
    if analysis['excluded_trials']:
        parts.append(_table_html(analysis['excluded_trials'], ['trial', 'file', 'reason']))
    if analysis.get('recording_problems'):
        parts.append('<h2>Recordings not used</h2>')
        parts.append(_table_html(analysis['recording_problems'], ['file', 'reason']))
    for response, reason in analysis.get('skipped', {}).items():
        parts.append(f'<p><b>{html.escape(response)}</b>: {html.escape(reason)}</p>')
    if analysis.get('trials'):
        shown = [c for c in analysis['trials'][0] if c != 'status'] + ['status']
        loop = analysis.get('loop_quality_columns') or []
        parts.append('<h2>Trials</h2>'
                     + ('<p>Loop quality per trial (empty where not measured, e.g. the batch '
                        'path): ' + ', '.join(f'{c} [{UNITS.get(c, "")}]' for c in loop)
                        + '. The ANOVA and RSM do not use them.</p>' if loop else ''))
        units = {**UNITS, **{f['name']: f['unit'] for f in analysis['factors']}}
        parts.append(_table_html(analysis['trials'], shown,
                                 [f'{c} [{units[c]}]' if units.get(c, '1') != '1' else c
                                  for c in shown]))
    columns = ['source', 'df', 'ss', 'ms', 'f', 'p', 'contribution_pct']
    for response, anova in analysis['anova_main_effects'].items():
        parts.append(f'<h2>{response}: main-effects ANOVA (R-sq = '
                     f'{_percent(anova["r_squared"])})</h2>')
        parts.append(_table_html(anova['rows'], columns))
        surface = analysis['rsm'].get(response)
        if surface:
            summary = surface['summary']
            parts.append(f'<h3>Second-order model (coded units)</h3><p>S = '
                         f'{_text(summary["S"])}, R-sq = {_percent(summary["r_squared"])}, '
                         f'R-sq(adj) = {_percent(summary["r_squared_adj"])}, R-sq(pred) = '
                         f'{_percent(summary["r_squared_pred"])}</p>')
            parts.append(_table_html(surface['coefficients'],
                                     ['term', 'coef', 'se', 't', 'p', 'vif']))
            parts.append(_table_html(surface['anova'], ['source', 'df', 'ss', 'ms', 'f', 'p']))
            parts.append(f'<p>Uncoded: <code>{html.escape(surface["equation_uncoded"])}</code>'
                         f'</p><p>Stationary point: '
                         f'{html.escape(str(surface["stationary_point"]))}</p>')
    if analysis.get('optimum'):
        optimum = analysis['optimum']
        parts.append(f'<h2>Desirability optimum (D = '
                     f'{_text(optimum["composite_desirability"])})</h2>'
                     f'<p>{html.escape(str(optimum["actual"]))}</p>')
        parts.append(_warnings_html(optimum.get('warnings', [])))
        parts.append(_table_html([{'response': r, 'predicted': v['predicted'],
                                   'PI low': v['prediction_interval_95'][0],
                                   'PI high': v['prediction_interval_95'][1],
                                   'd': v['desirability']}
                                  for r, v in optimum['responses'].items()],
                                 ['response', 'predicted', 'PI low', 'PI high', 'd']))
    if analysis.get('confirmation'):
        parts += _confirmation_html(analysis['confirmation'])
    if analysis.get('comparison'):
        parts += _comparison_html(analysis['comparison'])
    parts.append('<h2>Figures</h2>')
    if analysis.get('step_responses'):
        parts.append(f'<p>{html.escape(analysis["step_responses"]["title"])}</p>')
    parts += [f'<p><img src="figures/{name}" alt="{name}"></p>' for name in figures]
    path.write_text(page('pneu-rig analysis', parts))


MODEL_UNITS = {'bore': 'm', 'moving_mass': 'kg', 'viscous_friction': 'N s/m',
               'sonic_conductance': 'm^3/(s Pa)', 'A_Ps': 'N', 'mechanical_time_constant': 's',
               'viscous_velocity': 'm/s', 'viscous_time': 's', 'flow_velocity': 'm/s',
               'flow_time': 's', 'fill_time': 's', 'inertial_time': 's'}


def _confirmation_html(confirmation) -> list[str]:
    parts = [f'<h2>Confirmation run (trial {confirmation["trial"]}, '
             f'{html.escape(confirmation["status"])})</h2>',
             f'<p>Factors: {html.escape(str(confirmation["factors"]))}</p>',
             _warnings_html(confirmation['warnings'])]
    rows = [{'response': r, 'predicted': v['predicted'], 'PI low': v['prediction_interval_95'][0],
             'PI high': v['prediction_interval_95'][1], 'measured': v['measured'],
             'inside': v['inside_interval']} for r, v in confirmation['responses'].items()]
    parts.append(_table_html(rows, ['response', 'predicted', 'PI low', 'PI high', 'measured',
                                    'inside'],
                             ['response', 'predicted', '95 % PI low', '95 % PI high',
                              'measured', 'inside the PI']))
    return parts


def _comparison_html(comparison) -> list[str]:
    parts = ['<h2>Comparison with the paper</h2>']
    rows = [{'conclusion': c['conclusion'], 'text': c['text'],
             'holds on rig': _verdict(c['holds_on_rig']),
             'holds in Table 4': _verdict(c['holds_in_paper_table4'])}
            for c in comparison['conclusions']]
    parts.append(_table_html(rows, ['conclusion', 'text', 'holds on rig', 'holds in Table 4']))
    for conclusion in comparison['conclusions']:
        parts.append(f'<h3>({conclusion["conclusion"]}) {html.escape(conclusion["text"])}</h3>'
                     f'<p>{html.escape(conclusion.get("explanation", ""))}</p>')
    for response, entry in comparison['responses'].items():
        rig, paper = entry['contribution_pct']['rig'], entry['contribution_pct']['paper']
        parts.append(_table_html([{'response': response, 'source': s, 'rig %C': rig[s],
                                   'paper %C': paper.get(s)} for s in rig],
                                 ['response', 'source', 'rig %C', 'paper %C']))
    if comparison.get('itae'):
        parts.append(f'<h3>ITAE</h3><p>{html.escape(comparison["itae"]["reason"])}</p>')
    if comparison.get('bores'):
        parts.append('<h3>Per bore</h3><p>Measured Fmax / (A Ps) and Ts ranges; with '
                     '--plant-params, the model\'s limits at each design level of load and '
                     f'pressure for a step of {comparison["model_step"]["size"]:g} m '
                     f'({html.escape(comparison["model_step"]["source"])}): each time is a lower '
                     'bound set by one effect alone, the largest names the regime.</p>')
        rows = []
        for bore in comparison['bores']:
            row = {'bore': bore['bore'], 'A [m^2]': bore['piston_area']}
            for source in ('rig', 'paper'):
                for key, label, spec in (('fmax_over_A_Ps', 'Fmax/(A Ps)', '.3f'),
                                         ('Ts', 'Ts [s]', '.3g')):
                    low_high = bore.get(source, {}).get(key)
                    row[f'{source} {label}'] = (None if low_high is None else
                                                f'{low_high[0]:{spec}}-{low_high[1]:{spec}}')
            rows.append(row)
        parts.append(_table_html(rows, list(rows[0])))
        model_rows = [{'bore': bore['bore'], **condition}
                      for bore in comparison['bores']
                      for condition in bore.get('model', {}).get('conditions', [])]
        if model_rows:
            keys = ['bore', *[k for k in model_rows[0] if k not in ('bore', 'piston_area')]]
            parts.append(_table_html(model_rows, keys,
                                     [f'{k} [{MODEL_UNITS[k]}]' if k in MODEL_UNITS else k
                                      for k in keys]))
    if comparison.get('fmax_rows'):
        agreement = comparison['fmax_agreement']
        parts.append('<h3>Fmax row by row</h3><p>Ratios to A Ps, the largest force a supply '
                     'pressure Ps can give; a Table 4 row above it is marked inconsistent and '
                     'left out of the agreement: over '
                     f'{agreement["rows"]} consistent rows the rig differs from the paper by a '
                     f'median {_percent(agreement["median_abs_relative_difference"])}, max '
                     f'{_percent(agreement["max_abs_relative_difference"])}.</p>')
        parts.append(_table_html(comparison['fmax_rows'],
                                 ['trial', 'paper_trial', 'rig', 'paper', 'A_Ps', 'rig_ratio',
                                  'paper_ratio', 'paper_inconsistent'],
                                 ['trial', 'Table 4 trial', 'rig Fmax [N]', 'paper Fmax [N]',
                                  'A Ps [N]', 'rig / (A Ps)', 'paper / (A Ps)',
                                  'paper inconsistent']))
    return parts
