"""``ros2 run pneu_experiment analyze``: RSM and ANOVA of a trials table or MCAP recordings.

    analyze --table TRIALS.csv --out DIR [--mcap DIR_OR_FILES...] [--trajectories NPZ]
            [--goals GOALS.yaml]
    analyze --mcap results/mcap --out DIR          (replay: metrics recomputed from the MCAP)

GOALS.yaml sets the desirability optimum's goals (default: Ts, OS, ITAE minimized, Fmax
maximized, bounds the observed range), one entry per response that takes part::

    Ts: minimize
    Fmax: {goal: target, low: 50.0, high: 400.0, target: 200.0, weight: 1.0, importance: 2.0}

Writes ``DIR/analysis.json``, ``DIR/report.html`` and ``DIR/figures/*.png`` and prints a short
summary. Bad input: a message naming the file, row/column and problem, exit status 2, and
nothing in DIR touched (everything is written to a temporary folder first).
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

from pneu_experiment import recording, report, stats
from pneu_experiment.design import config_path, paper_factors, read_factors
from pneu_experiment.metrics import RESPONSES, step_metrics
from pneu_experiment.trials import TrialsError, columns, read_trials, trial_status


def replay(paths, factor_names) -> tuple[pd.DataFrame, dict]:
    """Trials table and trajectories from MCAP trial files (metrics recomputed)."""
    rows, trajectories = [], {}
    for path in paths:
        metadata, arrays = recording.read_trial(path)
        trial = int(metadata.get('trial', len(rows) + 1))
        setpoint = float(metadata.get('setpoint', 0.1))
        metrics = step_metrics(arrays['t'], arrays['x'], arrays['force'], setpoint,
                               arrays['x'][0])
        rows.append({'trial': trial, **{f: float(metadata[f]) for f in factor_names},
                     **metrics, 'status': trial_status(metrics)})
        trajectories[trial] = arrays
    table = pd.DataFrame(rows, columns=columns(factor_names)).sort_values('trial')
    return table, trajectories


def mcap_files(specs) -> list[Path]:
    files = []
    for spec in specs:
        path = Path(spec)
        files += sorted(path.glob('*.mcap')) if path.is_dir() else [path]
    if not files:
        raise TrialsError(f'no .mcap files in {list(specs)}')
    return files


GOAL_KEYS = {'goal', 'low', 'high', 'target', 'weight', 'importance'}


def read_goals(path) -> dict:
    """Desirability goals from a YAML file (see the module docstring); ValueError naming the
    file and the entry when one is not understood."""
    path = Path(path)
    document = yaml.safe_load(path.read_text())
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
        goals[response] = goal
    return goals


def analyse(table: pd.DataFrame, factors, excluded, paper_table=None, goals=None) -> dict:
    """Everything ``analysis.json`` holds (plus the fitted models, for the figures)."""
    names = [f.name for f in factors]
    responses = [r for r in RESPONSES if r in table.columns]
    result = {'n_trials': int(len(table)),
              'excluded_trials': [{'trial': int(r['trial']), 'status': str(r['status'])}
                                  for _, r in excluded.iterrows()],
              'factors': [{'name': f.name, 'unit': f.unit, 'levels': [f.low, f.centre, f.high]}
                          for f in factors],
              'units': {'Ts': 's', 'OS': '%', 'ITAE': 'm s^2', 'Fmax': 'N'},
              'anova_main_effects': {}, 'rsm': {}, 'optimum': None, 'comparison': None,
              'skipped': {}}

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
            raise ValueError(f'desirability goals for {sorted(set(goals) - set(result["rsm"]))}: '
                             'no response surface was fitted for them')
        result['optimum'] = stats.desirability_optimum(result['rsm'], table, factors, goals)
    if paper_table is not None:
        paper = {r: stats.anova_main_effects(paper_table, names, r)
                 for r in RESPONSES if r in paper_table.columns}
        result['comparison'] = stats.compare_with_paper(result['anova_main_effects'], paper)
    return result


def _jsonable(value):
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items() if not k.startswith('_')}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return None if not math.isfinite(float(value)) else float(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def main(args=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--table', help='trials CSV')
    parser.add_argument('--mcap', nargs='+', help='MCAP trial files or folders of them')
    parser.add_argument('--trajectories', help='trajectories.npz from the batch path')
    parser.add_argument('--out', required=True, help='output folder')
    parser.add_argument('--factors', help='factors YAML (default: the paper\'s Table 3)')
    parser.add_argument('--goals', help='desirability goals YAML (default: minimize Ts, OS, '
                                        'ITAE, maximize Fmax)')
    parser.add_argument('--paper', default=None,
                        help='the paper\'s Table 4 CSV to compare with (default: the packaged '
                             'copy; "none" to skip)')
    options = parser.parse_args(args)
    if not options.table and not options.mcap:
        parser.error('give --table, --mcap or both')
    out = Path(options.out)
    try:
        factors = read_factors(options.factors) if options.factors else paper_factors()
        names = [f.name for f in factors]
        trajectories = {}
        if options.mcap:
            replayed, trajectories = replay(mcap_files(options.mcap), names)
            table_path = Path(options.table) if options.table else None
            if table_path is None:
                out.mkdir(parents=True, exist_ok=True)
                table_path = out / 'trials_replayed.csv'
                replayed.to_csv(table_path, index=False)
        else:
            table_path = Path(options.table)
        if options.trajectories:
            with np.load(options.trajectories) as data:
                keys = list(data['columns'])
                trajectories = {int(k.split('_')[1]): {c: data[k][:, keys.index(c)]
                                                      for c in ('t', 'x')}
                                for k in data.files if k.startswith('trial_')}
        table, excluded = read_trials(table_path, names)
        if len(excluded):
            warnings.warn(f'{table_path}: excluded trials (status not ok): '
                          + ', '.join(f'{int(r.trial)} ({r.status})'
                                      for r in excluded.itertuples()), stacklevel=1)
        paper_path = options.paper or str(config_path('paper_table4.csv'))
        paper_table = None if paper_path == 'none' else pd.read_csv(paper_path)
        goals = read_goals(options.goals) if options.goals else None
        result = analyse(table, factors, excluded, paper_table, goals)
        with tempfile.TemporaryDirectory(prefix='.analysis-', dir=out.parent if
                                         out.parent.exists() else None) as scratch:
            scratch = Path(scratch)
            (scratch / 'figures').mkdir()
            figures = report.surface_figures(result['rsm'], factors, scratch / 'figures')
            plotted = [r for r in RESPONSES if r in table.columns and table[r].notna().any()]
            if plotted:  # level means need no model: shown even where the ANOVA was skipped
                figures.append(report.main_effects_figure(table, factors, plotted,
                                                          scratch / 'figures'))
            figures += report.residual_figures(result['rsm'], scratch / 'figures')
            if trajectories:
                figures.append(report.step_response_figure(trajectories, table,
                                                           scratch / 'figures'))
            (scratch / 'analysis.json').write_text(json.dumps(_jsonable(result), indent=1))
            report.write_html(scratch / 'report.html', _jsonable(result), figures)
            out.mkdir(parents=True, exist_ok=True)
            if (out / 'figures').exists():
                shutil.rmtree(out / 'figures')
            for item in ('figures', 'analysis.json', 'report.html'):
                shutil.move(str(scratch / item), str(out / item))
    except (TrialsError, ValueError, OSError, KeyError) as error:
        print(f'analyze: {error}', file=sys.stderr)
        return 2
    print(summary(result))
    print(f'analysis written to {out}/analysis.json and {out}/report.html')
    return 0


def summary(result: dict) -> str:
    lines = [f'{result["n_trials"]} trials analysed, {len(result["excluded_trials"])} excluded']
    for response, anova in result['anova_main_effects'].items():
        shares = ', '.join(f'{row["source"]} {row["contribution_pct"]:.1f} %'
                           for row in anova['rows'] if row['source'] != 'total')
        lines.append(f'{response}: %C {shares}; R-sq {100 * anova["r_squared"]:.2f} %')
    if result.get('comparison'):
        for verdict in result['comparison']['conclusions']:
            lines.append(f'paper conclusion ({verdict["conclusion"]}): rig '
                         f'{_agreement(verdict["holds_on_rig"])}; '
                         f'Table 4 {_agreement(verdict["holds_in_paper_table4"])}')
    if result.get('optimum'):
        lines.append(f'desirability optimum D = {result["optimum"]["composite_desirability"]:.3f}'
                     f' at {result["optimum"]["actual"]}')
    return '\n'.join(lines)


def _agreement(holds) -> str:
    return 'not tested' if holds is None else ('agrees' if holds else 'disagrees')


if __name__ == '__main__':
    sys.exit(main())
