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
to a temporary folder first). A DIR that a running experiment holds (``pneu_runtime.results_lock``)
is refused the same way, naming the holder; the experiment's own analysis of its folder is not.
The analysis itself is ``pneu_analysis.analysis``; this module reads the inputs and writes DIR.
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

import pneu_recording as recording
from pneu_analysis import confirmation, desirability, report
from pneu_analysis.analysis import analyse, model_step, replay
from pneu_analysis.design import config_path, load_design, paper_factors, read_factors
from pneu_analysis.jsonsafe import json_safe
from pneu_analysis.metrics import RESPONSES
from pneu_analysis.trials import LOOP_QUALITY, TrialsError, columns, read_trials
from pneu_runtime.results_lock import FolderInUseError, refuse_if_held
from pneu_runtime.status import ExitStatus

EXAMPLES = """examples:
  ros2 run pneu_analysis analyze --table results/trials.csv --mcap results/mcap \\
      --out results/reanalysed
  ros2 run pneu_analysis analyze --mcap results/mcap --out results/replay
  ros2 run pneu_analysis analyze --table results/trials.csv --goals goals.yaml \\
      --out results/goals
  ros2 run pneu_analysis analyze --table results/batch/trials.csv \\
      --plant-params src/pneu_plant/config/default.yaml --out results/batch
"""

GOAL_KEYS = {'goal', 'low', 'high', 'target', 'weight', 'importance'}
PAPER_FACTORS = ('m', 'Ps', 'd')  # the factor columns of the packaged Table 4


def read_goals(path) -> dict:
    """Desirability goals from a YAML file (see the module docstring).

    Parameters
    ----------
    path : path-like
        The goals file: response -> a kind, or a mapping with ``goal`` and some of ``low``,
        ``high``, ``target``, ``weight``, ``importance``.

    Returns
    -------
    dict
        Response -> goal (the file's; ``desirability.complete_goals`` fills the rest).

    Raises
    ------
    ValueError
        Naming the file and the response when one is not understood or not well posed
        (``desirability.check_goal``).
    """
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
            desirability.check_goal(response, goal)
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
    """The levels a design gives its factors.

    Parameters
    ----------
    spec : str or None
        A design kind or a CSV of runs; None: the factors' three levels.
    factors : sequence of Factor
        The factors.

    Returns
    -------
    dict
        Factor name -> its levels [actual units].
    """
    if spec is None:
        return {f.name: (f.low, f.centre, f.high) for f in factors}
    return load_design(spec, factors).levels()


def read_plant_params(path):
    """The plant parameter set of a ROS 2 parameters file. The plant package is imported here
    only: no other option needs it.

    Parameters
    ----------
    path : path-like
        A plant parameters YAML file.

    Returns
    -------
    PlantParams

    Raises
    ------
    ValueError
        Naming the file: not YAML, or a parameter the plant refuses.
    """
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
    """The trajectories of a batch run.

    Parameters
    ----------
    path : path-like
        A batch ``trajectories.npz``: arrays ``trial_<n>``, their ``columns`` and the step's
        ``setpoint`` [m] (absent in files written before it was recorded).

    Returns
    -------
    trajectories : dict
        trial -> {``t`` [s], ``x`` [m]}.
    setpoints : dict
        trial -> setpoint [m]; {} when the file records none.

    Raises
    ------
    ValueError
        Naming the file when it is not a batch trajectories file.
    """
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


def main(args=None) -> ExitStatus:
    """The ``analyze`` command.

    Parameters
    ----------
    args : list of str, optional
        The command line (default: ``sys.argv[1:]``); see the module docstring.

    Returns
    -------
    ExitStatus
        ``OK``, or ``USAGE`` for bad input or an ``--out`` folder a running experiment holds
        (one line on stderr; nothing in the folder touched).
    """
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
    try:  # the experiment running into this folder owns it (its own analysis is let through)
        refuse_if_held(out, 'analyze --out')
    except FolderInUseError as error:
        print(error, file=sys.stderr)
        return ExitStatus.USAGE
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
        return ExitStatus.USAGE
    print(summary(result))
    print(f'analysis written to {out}/analysis.json and {out}/report.html')
    return ExitStatus.OK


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
    except desirability.GoalsError as error:  # goals that the data make ill posed
        raise ValueError(f'{options.goals}: {error}' if options.goals else str(error)) from None
    result['recording_problems'] = [{'file': p, 'reason': r} for p, r in problems]
    result['trials'] = _rows(pd.concat([table, excluded_rows], ignore_index=True), names)
    result['loop_quality_columns'] = [c for c in LOOP_QUALITY if c in table.columns]
    (scratch / 'figures').mkdir()
    figures = report.surface_figures(result['rsm'], result['_modelled'],
                                     scratch / 'figures')
    plotted = [r for r in RESPONSES if r in table.columns and table[r].notna().any()]
    if plotted:  # level means need no model: shown even where the ANOVA was skipped
        figures.append(report.main_effects_figure(table, factors, plotted, scratch / 'figures'))
    figures += report.residual_figures(result['rsm'], scratch / 'figures')
    if trajectories:
        result['step_responses'] = {'setpoints': sorted(set(setpoints.values())),
                                    'title': report.step_title(trajectories, setpoints)}
        figures.append(report.step_response_figure(trajectories, setpoints,
                                                   scratch / 'figures'))
    (scratch / 'analysis.json').write_text(json.dumps(json_safe(result), indent=1))
    report.write_html(scratch / 'report.html', json_safe(result), figures)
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
    """The lines ``analyze`` prints.

    Parameters
    ----------
    result : dict
        An ``analysis.analyse`` result (with ``recording_problems``).

    Returns
    -------
    str
        Trials analysed and excluded, the recordings not used, %C and R-sq per response, the
        verdict on each of the paper's conclusions, the optimum and the confirmation run.
    """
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
