"""``ros2 run pneu_analysis analyze``: RSM and ANOVA of a trials table or MCAP recordings.

    analyze --table TRIALS.csv --out DIR [--mcap DIR_OR_FILES...] [--trajectories NPZ]
            [--design KIND_OR_CSV] [--goals GOALS.yaml] [--plant-params YAML]
            [--confirmation CONFIRMATION.json]
    analyze --mcap results/mcap --out DIR          (replay: metrics recomputed from the MCAP)

``--mcap`` replays each trial file (the setpoint and the factors from its ``trial`` metadata
record); a file that cannot be replayed (not MCAP, truncated, an interrupted ``.partial`` trial,
a record that does not cover the trial, metadata missing) is named with what is wrong, left out
and listed in ``recording_problems`` (and, when the table is the replay, in ``excluded_trials``);
the others are analysed. With ``--table`` as well, the table is analysed and the recordings give
the step-response figure.

``--design`` gives the design the trials were run from (a kind or a CSV of runs; default: the
factors' three levels, as the full factorial, Box-Behnken and face-centred designs use them): a
factor value that is not one of the design's levels is an error.

GOALS.yaml sets the desirability optimum's goals (default: Ts, OS, ITAE minimized, Fmax
maximized, bounds the observed range), one entry per response that takes part::

    Ts: minimize
    Fmax: {goal: target, low: 50.0, high: 400.0, target: 200.0, weight: 1.0, importance: 2.0}

``--plant-params`` (a ROS 2 parameters file of the plant) adds the model's time constants and
regime per bore to the comparison with the paper; without it the analysis never imports the
plant package, as on a physical rig. ``--confirmation`` compares a confirmation run of the
optimum (``pneu_analysis.confirmation``) with the surfaces' predictions.

Writes ``DIR/analysis.json``, ``DIR/report.html`` and ``DIR/figures/*.png`` (and
``DIR/trials_replayed.csv`` for a replay) and prints a short summary. Bad input: a message naming
the file, row/column and problem, exit status 2, and nothing in DIR touched (everything is written
to a temporary folder first).
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from pneu_analysis import confirmation, explain, report, stats
from pneu_analysis.design import (
    DEFAULT_SETPOINT,
    config_path,
    load_design,
    paper_factors,
    read_factors,
)
from pneu_analysis.metrics import RESPONSES, UNITS, step_metrics
from pneu_analysis.trials import (
    LOOP_QUALITY,
    TrialsError,
    columns,
    level_problem,
    read_trials,
    trial_status,
)
from pneu_recording import recording

EXAMPLES = """examples:
  ros2 run pneu_analysis analyze --table results/trials.csv --mcap results/mcap \\
      --out results/reanalysed
  ros2 run pneu_analysis analyze --mcap results/mcap --out results/replay
  ros2 run pneu_analysis analyze --table results/trials.csv --goals goals.yaml \\
      --out results/goals
  ros2 run pneu_analysis analyze --table results/batch/trials.csv \\
      --plant-params src/pneu_plant/config/default.yaml --out results/batch
"""

def replay(recordings, factor_names, levels=None) -> tuple[pd.DataFrame, dict, list]:
    """Trials from replayed MCAP trial files (metrics recomputed from the recorded arrays).

    ``recordings``: ``recording.read_trials``'s readable [(path, metadata, arrays)]; ``levels``:
    factor -> the design's levels (``design_levels``), or None. Returns (table, {trial: {file,
    setpoint [m], arrays}}, problems [(path, reason)]): a file whose ``trial`` metadata lacks
    the trial number, the setpoint or a factor, or whose factors are not levels of the design
    (e.g. a confirmation run recorded beside the design's trials), is a problem, not a trial.
    A trial's status is ``ok``/``not_settled`` from its metrics, unless its record says it
    failed. The same trial number in two files is an error naming both.
    """
    rows, trials, problems = [], {}, []
    for path, metadata, arrays in recordings:
        missing = [k for k in ('trial', 'setpoint', *factor_names) if k not in metadata]
        if missing:
            problems.append((path, f'its trial metadata lacks {missing} (has {sorted(metadata)})'))
            continue
        try:
            trial = int(metadata['trial'])
            setpoint = float(metadata['setpoint'])
            factors = {f: float(metadata[f]) for f in factor_names}
            metrics = step_metrics(arrays['t'], arrays['x'], arrays['force'], setpoint,
                                   arrays['x'][0])
        except ValueError as error:
            problems.append((path, f'cannot be replayed: {error}'))
            continue
        off_design = [problem for problem in (level_problem(f, v, levels[f])
                                              for f, v in factors.items()) if problem] \
            if levels is not None else []
        if off_design:
            problems.append((path, f'not a run of the design: {off_design[0]}'))
            continue
        if trial in trials:
            raise TrialsError(f'trial {trial} is recorded twice: {trials[trial]["file"]} and '
                              f'{path}')
        # A failure the experiment recorded (e.g. 'failed: loop ...' of a realtime trial whose
        # loop broke its limits) stands: the metrics alone would call the trial ok.
        recorded = str(metadata.get('status', '')).strip()
        status = recorded if recorded.startswith('failed') else trial_status(metrics)
        rows.append({'trial': trial, **factors, **metrics, 'status': status})
        trials[trial] = {'file': str(path), 'setpoint': setpoint, 'arrays': arrays}
    table = pd.DataFrame(rows, columns=columns(factor_names)).sort_values('trial')
    return table, trials, problems


GOAL_KEYS = {'goal', 'low', 'high', 'target', 'weight', 'importance'}
PAPER_FACTORS = ('m', 'Ps', 'd')  # the factor columns of the packaged Table 4


def read_goals(path) -> dict:
    """Desirability goals from a YAML file (see the module docstring); ValueError naming the
    file and the response when one is not understood or not well posed (``stats.check_goal``)."""
    path = Path(path)
    document = _yaml(path, 'desirability goals')
    if not isinstance(document, dict) or not document:
        raise ValueError(f'{path}: expected a mapping response -> goal')
    goals = {}
    for response, goal in document.items():
        if response not in RESPONSES:
            raise ValueError(f'{path}: {response!r} is not a response (one of {list(RESPONSES)})')
        goal = {'goal': goal} if isinstance(goal, str) else goal
        if not isinstance(goal, dict) or 'goal' not in goal or set(goal) - GOAL_KEYS:
            raise ValueError(f'{path}: {response}: a goal is minimize, maximize or target, or a '
                             f'mapping with "goal" and some of {sorted(GOAL_KEYS - {"goal"})}; '
                             f'got {goal!r}')
        try:
            stats.check_goal(response, goal)
        except ValueError as error:
            raise ValueError(f'{path}: {error}') from None
        goals[response] = goal
    return goals


def _yaml(path: Path, what: str):
    try:
        return yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as error:
        raise ValueError(f'{path}: not a YAML file of {what}: {error}') from None


def design_levels(spec, factors) -> dict:
    """Factor -> the values the design gives it: the factors' three levels, or those of the
    design ``spec`` (a kind or a CSV of runs)."""
    if spec is None:
        return {f.name: (f.low, f.centre, f.high) for f in factors}
    return load_design(spec, factors).levels()


def read_plant_params(path):
    """The plant parameter set of a ROS 2 parameters file (imports the plant package, lazily:
    only this option needs it)."""
    from pneu_plant.params import PlantParams

    try:
        return PlantParams.from_yaml(path)
    except yaml.YAMLError as error:
        raise ValueError(f'{path}: not a YAML parameters file: {error}') from None
    except ValueError as error:
        message = str(error)
        raise ValueError(message if message.startswith(str(path)) else f'{path}: {message}') \
            from None


def read_trajectories(path) -> tuple[dict, dict]:
    """(trajectories {trial: {t, x}}, setpoints {trial: m}) of a batch ``trajectories.npz``:
    arrays ``trial_<n>``, their ``columns`` and the step's ``setpoint`` [m] (absent in files
    written before it was recorded: then no setpoint is known)."""
    try:
        with np.load(path) as data:
            keys = list(data['columns'])
            trajectories = {int(k.split('_')[1]): {c: data[k][:, keys.index(c)]
                                                   for c in ('t', 'x')}
                            for k in data.files if k.startswith('trial_')}
            setpoint = float(data['setpoint']) if 'setpoint' in data.files else None
    except (OSError, ValueError, KeyError, IndexError) as error:
        raise ValueError(f'{path}: not a batch trajectories file ({type(error).__name__}: '
                         f'{error})') from None
    setpoints = {} if setpoint is None else dict.fromkeys(trajectories, setpoint)
    return trajectories, setpoints


def model_step(trajectories, setpoints) -> tuple[float, str]:
    """The step [m] the model's limits are computed for, and where it comes from."""
    steps = [abs(setpoints[t] - float(trajectories[t]['x'][0])) for t in setpoints
             if t in trajectories]
    if steps:
        return float(np.median(steps)), 'the recorded setpoints and initial positions'
    return DEFAULT_SETPOINT, f'the default step 0 -> {DEFAULT_SETPOINT:g} m (none was recorded)'


def analyse(table: pd.DataFrame, factors, excluded, paper_table=None, goals=None, plant=None,
            step=(DEFAULT_SETPOINT, 'the default step'), confirmation_record=None) -> dict:
    """Everything ``analysis.json`` holds (plus the fitted models, for the figures).

    ``excluded``: [{trial, file, reason, ...}] of the trials left out; ``plant``: a plant
    parameter set for the model's part of the comparison; ``step``: (size [m], its source).
    """
    names = [f.name for f in factors]
    responses = [r for r in RESPONSES if r in table.columns]
    result = {'n_trials': int(len(table)),
              'excluded_trials': list(excluded),
              'factors': [{'name': f.name, 'unit': f.unit, 'levels': [f.low, f.centre, f.high]}
                          for f in factors],
              'units': {r: UNITS[r] for r in RESPONSES},
              'anova_main_effects': {}, 'rsm': {}, 'optimum': None, 'comparison': None,
              'confirmation': None, 'skipped': {}}

    def skip(response, reason):
        result['skipped'][response] = reason
        warnings.warn(reason, stacklevel=3)

    for response in responses:
        if table[response].nunique() < 2:
            skip(response, f'{response} is the same in every trial: no ANOVA or RSM for it')
            continue
        try:  # a design too small for a model loses that model, not the whole analysis
            result['anova_main_effects'][response] = stats.anova_main_effects(table, names,
                                                                              response)
        except ValueError as error:
            skip(response, f'no ANOVA: {error}')
            continue
        try:
            result['rsm'][response] = stats.response_surface(table, factors, response)
        except ValueError as error:
            skip(response, f'no response surface: {error}')
    if result['rsm']:
        if goals is not None and set(goals) - set(result['rsm']):
            raise stats.GoalsError(f'desirability goals for '
                                   f'{sorted(set(goals) - set(result["rsm"]))}: no response '
                                   'surface was fitted for them')
        result['optimum'] = stats.desirability_optimum(result['rsm'], table, factors, goals)
        for warning in result['optimum']['warnings']:
            warnings.warn(warning, stacklevel=2)
    if paper_table is not None:
        paper = {r: stats.anova_main_effects(paper_table, names, r)
                 for r in RESPONSES if r in paper_table.columns}
        comparison = stats.compare_with_paper(result['anova_main_effects'], paper)
        comparison['model_step'] = {'size': step[0], 'source': step[1]}
        result['comparison'] = explain.explain(comparison, table, paper_table, factors, plant,
                                               step[0])
    if confirmation_record is not None:
        result['confirmation'] = confirmation.compare(confirmation_record, result['rsm'],
                                                      factors)
        for warning in result['confirmation']['warnings']:
            warnings.warn(f'confirmation: {warning}', stacklevel=2)
    return result


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items() if not str(k).startswith('_')}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return None if not math.isfinite(float(value)) else float(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, Path):
        return str(value)
    return value


def _rows(table: pd.DataFrame, names) -> list[dict]:
    """Table rows for the report: numbers as floats, other cells as text, empty as None."""
    rows = []
    for record in table.to_dict('records'):
        row = {}
        for column in [c for c in columns(names) if c in record]:
            value = record[column]
            if value is None or (isinstance(value, float) and math.isnan(value)):
                row[column] = None
                continue
            try:
                row[column] = float(value) if column != 'status' else str(value)
            except (TypeError, ValueError):
                row[column] = str(value)
            if column == 'trial':
                row[column] = int(row[column])
        rows.append(row)
    return sorted(rows, key=lambda r: r['trial'])


def main(args=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=EXAMPLES,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--table', help='trials CSV')
    parser.add_argument('--mcap', nargs='+', help='MCAP trial files or folders of them')
    parser.add_argument('--trajectories', help='trajectories.npz from the batch path')
    parser.add_argument('--out', required=True, help='output folder')
    parser.add_argument('--factors', help='factors YAML (default: the paper\'s Table 3)')
    parser.add_argument('--design', help='the design the trials ran (a kind or a CSV of runs; '
                                         'default: the factors\' three levels)')
    parser.add_argument('--goals', help='desirability goals YAML (default: minimize Ts, OS, '
                                        'ITAE, maximize Fmax)')
    parser.add_argument('--paper', default=None,
                        help='the paper\'s Table 4 CSV to compare with (default: the packaged '
                             'copy; "none" to skip)')
    parser.add_argument('--plant-params', help='plant parameters YAML (ROS 2 parameters file): '
                                               'adds the model\'s regimes per bore')
    parser.add_argument('--confirmation', help='confirmation run JSON (see '
                                               'pneu_analysis.confirmation)')
    options = parser.parse_args(args)
    if not options.table and not options.mcap:
        parser.error('give --table, --mcap or both')
    out = Path(options.out)
    try:
        with tempfile.TemporaryDirectory(prefix='.analysis-', dir=out.parent if
                                         out.parent.exists() else None) as scratch:
            result, table = _analyse_into(options, Path(scratch))
            out.mkdir(parents=True, exist_ok=True)
            if (out / 'figures').exists():
                shutil.rmtree(out / 'figures')
            for item in ('figures', 'analysis.json', 'report.html', 'trials_replayed.csv'):
                if (Path(scratch) / item).exists():
                    shutil.move(str(Path(scratch) / item), str(out / item))
    except (TrialsError, ValueError, OSError, KeyError) as error:
        print(f'analyze: {error}', file=sys.stderr)
        return 2
    print(summary(result))
    print(f'analysis written to {out}/analysis.json and {out}/report.html')
    return 0


def _analyse_into(options, scratch: Path) -> tuple[dict, pd.DataFrame]:
    """Read and check every input, analyse, and write everything into ``scratch``."""
    factors = read_factors(options.factors) if options.factors else paper_factors()
    names = [f.name for f in factors]
    levels = design_levels(options.design, factors)
    goals = read_goals(options.goals) if options.goals else None
    plant = read_plant_params(options.plant_params) if options.plant_params else None
    record = (confirmation.read_confirmation(options.confirmation, names)
              if options.confirmation else None)
    table_path = Path(options.table) if options.table else scratch / 'trials_replayed.csv'
    trajectories, setpoints, problems, replayed_trials = {}, {}, [], {}
    if options.mcap:
        replayed_trials, problems = _replay_into(options.mcap, names, levels,
                                                 None if options.table else table_path)
        trajectories = {t: v['arrays'] for t, v in replayed_trials.items()}
        setpoints = {t: v['setpoint'] for t, v in replayed_trials.items()}
    if options.trajectories:
        trajectories, setpoints = read_trajectories(options.trajectories)
        if not setpoints:
            warnings.warn(f'{options.trajectories}: no setpoint recorded: the step-response '
                          'figure shows none', stacklevel=2)
    table, excluded_rows = read_trials(table_path, names, levels=levels)
    shown = str(table_path) if options.table else 'trials_replayed.csv'
    excluded = [{'trial': int(r['trial']),
                 'file': (shown if options.table
                          else replayed_trials[int(r['trial'])]['file']),
                 'status': str(r['status']), 'reason': f'status {str(r["status"])!r}'}
                for _, r in excluded_rows.iterrows()]
    if len(excluded_rows):
        warnings.warn(f'{shown}: excluded trials (status not ok): '
                      + ', '.join(f'{e["trial"]} ({e["status"]})' for e in excluded),
                      stacklevel=2)
    if not options.table:  # a recording left out of a replay is a trial left out
        excluded += [{'trial': None, 'file': path, 'status': 'not replayed', 'reason': reason}
                     for path, reason in problems]
    paper_table = None
    if options.paper is None and not set(names) <= set(PAPER_FACTORS):
        warnings.warn(f'factors {names} are not the paper\'s {list(PAPER_FACTORS)}: no '
                      'comparison with Table 4 (give --paper to compare with another table)',
                      stacklevel=2)
    elif options.paper != 'none':
        paper_table = read_trials(options.paper or config_path('paper_table4.csv'), names)[0]
    try:
        result = analyse(table, factors, excluded, paper_table, goals, plant,
                         model_step(trajectories, setpoints), record)
    except stats.GoalsError as error:  # goals that the data make ill posed
        raise ValueError(f'{options.goals}: {error}' if options.goals else str(error)) from None
    result['recording_problems'] = [{'file': p, 'reason': r} for p, r in problems]
    result['trials'] = _rows(pd.concat([table, excluded_rows], ignore_index=True), names)
    result['loop_quality_columns'] = [c for c in LOOP_QUALITY if c in table.columns]
    (scratch / 'figures').mkdir()
    figures = report.surface_figures(result['rsm'], factors, scratch / 'figures')
    plotted = [r for r in RESPONSES if r in table.columns and table[r].notna().any()]
    if plotted:  # level means need no model: shown even where the ANOVA was skipped
        figures.append(report.main_effects_figure(table, factors, plotted, scratch / 'figures'))
    figures += report.residual_figures(result['rsm'], scratch / 'figures')
    if trajectories:
        result['step_responses'] = {'setpoints': sorted(set(setpoints.values())),
                                    'title': report.step_title(trajectories, setpoints)}
        figures.append(report.step_response_figure(trajectories, setpoints,
                                                   scratch / 'figures'))
    (scratch / 'analysis.json').write_text(json.dumps(_jsonable(result), indent=1))
    report.write_html(scratch / 'report.html', _jsonable(result), figures)
    return result, table


def _replay_into(specs, names, levels, table_path) -> tuple[dict, list]:
    """Replay the recordings ``specs`` (warning for each one left out); with ``table_path``,
    write the replayed trials there as the table to analyse. Returns (``replay``'s trials,
    problems [(file, reason)])."""
    readable, problems = recording.read_trials(recording.trial_files(specs, partial=True))
    replayed, trials, unusable = replay(readable, names, levels)
    problems = [(str(path), reason) for path, reason in [*problems, *unusable]]
    for path, reason in problems:
        warnings.warn(f'{path}: not replayed: {reason}', stacklevel=3)
    if table_path is not None:
        if replayed.empty:
            raise TrialsError('no trial could be replayed: '
                              + '; '.join(f'{p}: {r}' for p, r in problems))
        replayed.to_csv(table_path, index=False)
    return trials, problems


def summary(result: dict) -> str:
    lines = [f'{result["n_trials"]} trials analysed, {len(result["excluded_trials"])} excluded']
    for entry in result['excluded_trials']:
        lines.append(f'  excluded: trial {entry["trial"] if entry["trial"] is not None else "?"}'
                     f' ({entry["file"]}): {entry["reason"]}')
    if result.get('recording_problems'):
        lines.append(f'{len(result["recording_problems"])} recording(s) not used (see '
                     'recording_problems)')
    for response, anova in result['anova_main_effects'].items():
        shares = ', '.join(f'{row["source"]} {row["contribution_pct"]:.1f} %'
                           for row in anova['rows'] if row['source'] != 'total')
        lines.append(f'{response}: %C {shares}; R-sq {100 * anova["r_squared"]:.2f} %')
    if result.get('comparison'):
        for verdict in result['comparison']['conclusions']:
            reason = f' ({verdict["reason"]})' if verdict.get('reason') else ''
            lines.append(f'paper conclusion ({verdict["conclusion"]}): rig '
                         f'{_agreement(verdict["holds_on_rig"])}; '
                         f'Table 4 {_agreement(verdict["holds_in_paper_table4"])}{reason}')
    if result.get('optimum'):
        lines.append(f'desirability optimum D = {result["optimum"]["composite_desirability"]:.3f}'
                     f' at {result["optimum"]["actual"]}')
        lines += [f'  WARNING: {w}' for w in result['optimum']['warnings']]
    if result.get('confirmation'):
        lines.append(f'confirmation run (trial {result["confirmation"]["trial"]}, '
                     f'{result["confirmation"]["status"]}):')
        for response, entry in result['confirmation']['responses'].items():
            low, high = entry['prediction_interval_95']
            measured = 'not measured' if entry['measured'] is None else f'{entry["measured"]:.4g}'
            inside = {None: '', True: ', inside', False: ', OUTSIDE'}[entry['inside_interval']]
            lines.append(f'  {response}: predicted {entry["predicted"]:.4g}, 95 % PI '
                         f'[{low:.4g}, {high:.4g}], measured {measured}{inside}')
        lines += [f'  WARNING: {w}' for w in result['confirmation']['warnings']]
    return '\n'.join(lines)


def _agreement(holds) -> str:
    return 'not tested' if holds is None else ('agrees' if holds else 'disagrees')


if __name__ == '__main__':
    sys.exit(main())
