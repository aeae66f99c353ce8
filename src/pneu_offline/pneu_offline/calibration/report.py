"""The calibration's outputs: ``calibrated.yaml`` (a ROS 2 parameters file), ``calibration.json``,
``calibration.html`` and one figure per trial, written together or not at all."""

from __future__ import annotations

import dataclasses
import html
import json
import math
import shutil
import tempfile
from pathlib import Path

import numpy as np
import yaml

from pneu_analysis.html import page, table
from pneu_analysis.jsonsafe import json_safe
from pneu_offline.calibration.fit import DIFF_STEP, LOSS, LOSS_SCALE, Fit
from pneu_offline.calibration.loading import (
    DEFAULT_BOUND_FACTOR,
    INITIAL_RANGE,
    SIGNAL_UNITS,
    SIGNALS,
    STATE_COLUMN,
    Trial,
)
from pneu_offline.calibration.search import (
    COARSE_PER_PARAMETER,
    LOCAL_STARTS,
    STAGE_SUBSTEPS,
    Search,
)
from pneu_plant.model import PlantParams

OUTPUT_FILES = ('calibrated.yaml', 'calibration.json', 'calibration.html')
FIGURE_GLOB = 'calibration_*.png'


def parameters_yaml(params: PlantParams, fitted: Fit, files) -> str:
    """``calibrated.yaml``: a ROS 2 parameters file with every PlantParams field.

    The factors in it are the base set's (the design centre by default): harmless, since the
    experiment and ``batch`` set them per trial, and they keep the file a complete base set.

    Parameters
    ----------
    params : PlantParams
        The calibrated set: the base set with the fitted values.
    fitted : Fit
        The fit, for the header's fitted values, standard errors and starts [SI].
    files : list of str
        The trial files, listed in the header.

    Returns
    -------
    str
        The file's text: a comment header, then ``/**: ros__parameters:`` with every field
        [SI].
    """
    lines = ['# Plant parameters calibrated by `ros2 run pneu_offline calibrate` on '
             f'{len(files)} trial(s):']
    lines += [f'#   {f}' for f in files]
    for p in fitted.free:
        error = fitted.standard_errors[p.name]
        error = 'at a bound' if error is None else f'+- {error:.2g} {p.unit} (1 standard error)'
        lines.append(f'# fitted: {p.name} = {fitted.values[p.name]:.6g} {p.unit}, {error}; start '
                     f'{p.start:.6g}')
    lines.append('# Everything else is the base set; the factors (load_mass, supply_pressure, '
                 'bore) are set per trial by the experiment and batch.')
    document = {'/**': {'ros__parameters': params.to_ros_parameters()}}
    return '\n'.join(lines) + '\n' + yaml.safe_dump(document, sort_keys=False)


def trial_figure(trial: Trial, start: dict, fitted: dict, path: Path) -> None:
    """Measured, start and fitted x [mm], P1, P2 [kPa abs] of one trial over time [s] (PNG).

    Parameters
    ----------
    trial : Trial
        The trial (its measurements, label and factors).
    start : dict
        ``replay.trial_summary`` of the trial at the start values.
    fitted : dict
        ``replay.trial_summary`` of the trial at the fit.
    path : pathlib.Path
        The PNG to write.
    """
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True)
    scale = {'x': (1e3, 'x [mm]'), 'P1': (1e-3, 'P1 [kPa abs]'), 'P2': (1e-3, 'P2 [kPa abs]')}
    for axis, signal in zip(axes, SIGNALS, strict=True):
        factor, label = scale[signal]
        axis.plot(trial.t, trial.measured[signal] * factor, '.', ms=1.5, color='0.55',
                  label='measured')
        axis.plot(trial.t, start['model'][signal] * factor, '--', lw=0.9, color='tab:orange',
                  label='start values')
        axis.plot(trial.t, fitted['model'][signal] * factor, lw=1.0, color='tab:blue',
                  label='fitted')
        axis.set_ylabel(label)
    axes[0].legend(fontsize=8, loc='best')
    axes[-1].set_xlabel('time from the first sample [s]')
    figure.suptitle(f'{trial.label}: {trial.factor_text}')
    figure.tight_layout()
    figure.savefig(path, dpi=90)
    plt.close(figure)


def report_html(result: dict, figures: list[str]) -> str:
    """``calibration.html``: the fit in tables, the traces as the PNGs beside it.

    Parameters
    ----------
    result : dict
        What ``calibration.json`` holds (``write_outputs``).
    figures : list of str
        The file names of the trials' PNGs, in the same folder.

    Returns
    -------
    str
        The HTML page: fitted parameters [SI], identifiability, global stage, correlations,
        residual RMS [m, Pa] overall and per trial, method and traces.
    """
    parameters = [{'parameter': name, 'value': entry['value'],
                   'standard error': entry['standard_error'], 'unit': entry['unit'],
                   'start': entry['start'], 'low': entry['low'], 'high': entry['high'],
                   'at bound': 'yes' if entry['at_bound'] else ''}
                  for name, entry in result['parameters'].items()]
    names = result['correlation']['names']
    correlation = [{'': a, **{b: result['correlation']['matrix'][i][j]
                              for j, b in enumerate(names)}} for i, a in enumerate(names)]
    trials = [{'trial': t['label'], 'factors': t['factor_text'],
               **{f'{s} RMS start': t['residual_rms_start'][s] for s in SIGNALS},
               **{f'{s} RMS fitted': t['residual_rms'][s] for s in SIGNALS}}
              for t in result['trials']]
    inputs = result['inputs']
    parts = [
        '<h1>Servo-pneumatic rig: calibration of the plant model</h1>',
        f'<p>{len(result["trials"])} trial(s), {result["n_residuals"]} residuals; base set '
        f'{html.escape(str(inputs["plant_params"]))}; free: '
        f'{html.escape(", ".join(inputs["free"]))}.</p>',
        '<h2>Fitted parameters</h2>', table(parameters, ['parameter', 'value', 'standard error',
                                                          'unit', 'start', 'low', 'high',
                                                          'at bound']),
        f'<p>Cost {result["cost"]:.6g}, residual variance per degree of freedom '
        f'{result["residual_variance"]:.4g} (noise scales squared: about 1 when the model '
        f'follows within the stated noise), {result["nfev"]} function evaluations, '
        f'{result["seconds"]:.2f} s. Optimiser: {html.escape(result["optimizer_message"])}</p>',
    ]
    if not result['identifiable']:
        parts.append('<p><b>The data do not determine every free parameter (rank-deficient '
                     'Jacobian): the standard errors of those in an undetermined combination '
                     'are infinite (blank above).</b></p>')
    parts += _identifiability_html(result['identifiability'], names)
    parts += _global_stage_html(result['global_stage'], names)
    parts += ['<h3>Correlation of the estimates</h3>', table(correlation, ['', *names]),
              '<h2>Residual RMS (model - measured)</h2>',
              table([{'signal': s, 'unit': SIGNAL_UNITS[s], 'noise scale':
                       result['noise_scales'][s], 'start': result['residual_rms_start'][s],
                       'fitted': result['residual_rms'][s]} for s in SIGNALS],
                     ['signal', 'unit', 'noise scale', 'start', 'fitted']),
              table(trials, ['trial', 'factors', *[f'{s} RMS start' for s in SIGNALS],
                              *[f'{s} RMS fitted' for s in SIGNALS]]),
              '<h2>Method</h2>',
              ''.join(f'<p><b>{html.escape(k)}</b>: {html.escape(v)}</p>'
                      for k, v in result['method'].items()),
              '<h2>Traces</h2>',
              *[f'<p><img src="{html.escape(name)}" alt="{html.escape(name)}"></p>'
                for name in figures]]
    return page('pneu-rig calibration', parts)


def _identifiability_html(report: dict, names) -> list:
    rows = [{'singular value': v, 'standard error (relative)': e,
             **{n: d[n] for n in names}} for v, e, d in zip(
                report['singular_values'], report['direction_errors'], report['directions'],
                strict=True)]
    words = (''.join(f'<p class="warning">{html.escape(t)}</p>' for t in report['undetermined'])
             or '<p>Every combination of the free parameters is determined by these trials.</p>')
    return ['<h2>Identifiability</h2>', '<p>Singular values of the Jacobian of the normalised '
            'residuals by the relative parameter changes, with their directions:</p>',
            table(rows, ['singular value', 'standard error (relative)', *names]), words]


def _global_stage_html(stage: dict, names) -> list:
    rows = [{'start': k + 1, 'origin': s['origin'], 'cost': s['cost'], 'evaluations': s['nfev'],
             **{f'{n} start': s['start'][n] for n in names},
             **{f'{n} fitted': s['fitted'][n] for n in names}}
            for k, s in enumerate(stage['starts'])]
    second = stage['second_minimum']
    text = (f'{stage["within_1_percent_of_best"]} of {len(rows)} starts ended within 1 % of the '
            f'best cost (start {stage["best"] + 1}); found more than once: '
            f'{"yes" if stage["best_found_more_than_once"] else "no"}; '
            f'{stage["coarse_points"]} hypercube points, {stage["seconds"]:.1f} s.')
    if second is not None:
        text += (f' A second minimum close to the best: cost {second["cost"]:.6g} at '
                 + ', '.join(f'{n} = {second["fitted"][n]:.6g}' for n in names) + '.')
    return ['<h2>Global stage</h2>', f'<p>{html.escape(text)}</p>',
            table(rows, ['start', 'origin', 'cost', 'evaluations',
                         *[f'{n} start' for n in names], *[f'{n} fitted' for n in names]])]


def _rms_over(summaries, trials) -> dict:
    """RMS per signal over all trials' samples, from the per-trial RMS and sample counts."""
    total = {}
    for signal in SIGNALS:
        squares, count = 0.0, 0
        for summary, trial in zip(summaries, trials, strict=True):
            n = int(np.isfinite(trial.measured[signal]).sum())
            if n:
                squares += summary['rms'][signal] ** 2 * n
                count += n
        total[signal] = math.sqrt(squares / count) if count else None
    return total


def write_outputs(out: Path, trials, base: PlantParams, base_source: str, fitted: Fit,
                  stage: Search, summaries_start, summaries_fitted, noise: dict,
                  inputs: dict) -> dict:
    """Write everything into a scratch folder, then move it into ``out`` (replacing the
    previous calibration's files only).

    Parameters
    ----------
    out : Path
        The output folder.
    trials : list of Trial
    base : PlantParams
        The base set.
    base_source : str
        Where it came from (a file or 'default').
    fitted : Fit
    stage : Search
        The global stage.
    summaries_start, summaries_fitted : list of dict
        ``trial_summary`` per trial at the start values and at the fit.
    noise : dict
        Signal -> noise scale [m or Pa].
    inputs : dict
        The command line's inputs, recorded as given.

    Returns
    -------
    dict
        What ``calibration.json`` holds: ``parameters`` (name -> value, standard_error, unit,
        start, low, high, at_bound), ``correlation``, ``identifiable``, ``identifiability``
        (``fit.identifiability``), ``global_stage`` (the starts, their costs, how many ended
        within 1 % of the best, whether it was found again, a second minimum), residual RMS
        [m, Pa] at the start and the fit, ``trials``, cost, evaluations, ``seconds`` (the final
        fit), ``total_seconds`` (with the global stage), ``inputs`` and ``method``.
    """
    names = [p.name for p in fitted.free]
    result = json_safe({
        'parameters': {p.name: {'value': fitted.values[p.name],
                                'standard_error': fitted.standard_errors[p.name],
                                'unit': p.unit, 'start': p.start, 'low': p.low, 'high': p.high,
                                'at_bound': fitted.at_bound[p.name]} for p in fitted.free},
        'correlation': {'names': names,
                        'matrix': fitted.correlation.tolist()},
        'identifiable': fitted.identifiable,
        'identifiability': fitted.identifiability,
        'global_stage': {'starts': stage.starts, 'best': stage.best,
                         'within_1_percent_of_best': stage.within_1_percent,
                         'best_found_more_than_once': stage.best_found_again,
                         'second_minimum': stage.second, 'coarse_points': stage.coarse_points,
                         'agreement': stage.agreement(), 'seconds': stage.seconds},
        'residual_rms': _rms_over(summaries_fitted, trials),
        'residual_rms_start': _rms_over(summaries_start, trials),
        'residual_units': dict(SIGNAL_UNITS),
        'noise_scales': dict(noise),
        'trials': [{'file': str(t.path), 'label': t.label, 'trial': t.metadata.get('trial'),
                    'factors': t.factors, 'factor_text': t.factor_text,
                    'samples': int(t.t.size),
                    'clock_mode': t.metadata.get('clock_mode') or None,
                    'rig': t.metadata.get('rig'), 'incomplete': t.incomplete,
                    'valve_range': list(dataclasses.astuple(t.valve)),
                    'initial_state': {e.signal: {'recorded': e.start,
                                                 'fitted': float(y0[STATE_COLUMN[e.signal]]),
                                                 'standard_error': errors[e.signal]}
                                      for e in t.initial},
                    'residual_rms': fit_summary['rms'],
                    'residual_rms_start': start_summary['rms']}
                   for t, y0, errors, start_summary, fit_summary in zip(
                       trials, fitted.initial_states, fitted.initial_errors, summaries_start,
                       summaries_fitted, strict=True)],
        'cost': fitted.cost, 'residual_variance': fitted.residual_variance,
        'n_residuals': fitted.n_residuals, 'nfev': fitted.nfev, 'njev': fitted.njev,
        'optimizer_message': fitted.message, 'seconds': fitted.seconds,
        'total_seconds': fitted.seconds + stage.seconds,
        'inputs': {**inputs, 'plant_params': base_source},
        'method': {
            'residuals': 'model - measured at each recorded sample of x, P1 and P2, divided by '
                         'the signal\'s noise scale; the model replays the recorded commands '
                         'open loop from the first sample (zero-order hold onto 1 ms ticks, the '
                         'command in effect at each tick\'s midpoint) and is interpolated '
                         'linearly to the measured stamps',
            'global_stage': f'Latin hypercube of {COARSE_PER_PARAMETER} points per free '
                            'parameter over the bounds (log-uniform), one replay each; local '
                            f'fits of the free parameters from the base set and the '
                            f'{LOCAL_STARTS} best distinct points; the best starts the full fit; '
                            f'the stage integrates with at most {STAGE_SUBSTEPS} substeps per '
                            'tick',
            'loss': f'{LOSS}, f_scale = {LOSS_SCALE:g} noise scales (scipy least_squares, trf)',
            'scaling': 'parameters fitted as value / start (or / bound width for a zero start), '
                       'the trust region scaled by the Jacobian\'s column norms; '
                       f'Jacobian by finite differences, relative step {DIFF_STEP:g}',
            'bounds': 'ParameterSpec range, for a positive start narrowed to [start / '
                      f'{DEFAULT_BOUND_FACTOR:g}, {DEFAULT_BOUND_FACTOR:g} start], then by '
                      '--bounds and the cross-parameter rules',
            'initial_state': 'each trial starts from its first sample; the recorded position '
                             'and pressures there are fitted with the parameters (within '
                             f'{INITIAL_RANGE:g} noise scales), so the noise of one sample does '
                             'not bias them',
            'standard_errors': 'sqrt(diag(s^2 (J^T J)^-1)) with J the loss-weighted Jacobian of '
                               'the normalised residuals at the optimum (SVD; unknowns at a '
                               'bound held fixed) and s^2 = 2 cost / (n - p), p counting the '
                               'initial values; assumes independent residuals (a lower bound '
                               'when the model error is correlated in time)',
        },
    })
    parent = out.parent if out.parent.exists() else None
    with tempfile.TemporaryDirectory(prefix='.calibrate-', dir=parent) as scratch:
        scratch = Path(scratch)
        figures, used = [], set()
        for index, (trial, start_summary, fit_summary) in enumerate(
                zip(trials, summaries_start, summaries_fitted, strict=True)):
            name = f'calibration_{trial.path.stem}.png'
            if name in used:
                name = f'calibration_{trial.path.stem}_{index + 1}.png'
            used.add(name)
            trial_figure(trial, start_summary, fit_summary, scratch / name)
            figures.append(name)
        calibrated = dataclasses.replace(base, **fitted.values)
        (scratch / 'calibrated.yaml').write_text(
            parameters_yaml(calibrated, fitted, [str(t.path) for t in trials]))
        (scratch / 'calibration.json').write_text(json.dumps(result, indent=1))
        (scratch / 'calibration.html').write_text(report_html(result, figures))
        out.mkdir(parents=True, exist_ok=True)
        for stale in out.glob(FIGURE_GLOB):
            stale.unlink()
        for name in [*OUTPUT_FILES, *figures]:
            shutil.move(str(scratch / name), str(out / name))
    return result

