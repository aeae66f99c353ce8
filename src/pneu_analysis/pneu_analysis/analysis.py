"""The analysis of a trials table (ROS-free, no files): main-effects ANOVA and response surface
per response, the desirability optimum, the comparison with the paper and the confirmation run;
and the trials of replayed recordings. ``analyze`` is its command line.

A design too small for a model loses that model only, with the reason under ``skipped``: a
response that is the same in every trial, too few runs for a model, a factor with one level
(it drops out of every model; the others are fitted without it).
"""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd

from pneu_analysis import confirmation, desirability, explain, stats
from pneu_analysis.design import DEFAULT_SETPOINT
from pneu_analysis.metrics import RESPONSES, UNITS, step_metrics
from pneu_analysis.trials import TrialsError, columns, level_problem, trial_status


def replay(recordings, factor_names, levels=None) -> tuple[pd.DataFrame, dict, list]:
    """Trials from replayed MCAP trial files, metrics recomputed from the recorded arrays.

    A file whose ``trial`` metadata lacks the trial number, the setpoint or a factor, or whose
    factors are not levels of the design (e.g. a confirmation run recorded beside the design's
    trials), is a problem, not a trial. A trial's status is ``ok``/``not_settled`` from its
    metrics, unless its record says it failed.

    Parameters
    ----------
    recordings : iterable of (path, metadata, arrays)
        ``recording.read_trials``'s readable trials.
    factor_names : sequence of str
        The factors, as the trial records name them.
    levels : dict, optional
        Factor -> the design's levels [actual units] (``analyze.design_levels``); None: not
        checked.

    Returns
    -------
    table : DataFrame
        One row per trial, the columns of ``trials.columns``, sorted by trial.
    trials : dict
        trial -> {``file`` (str), ``setpoint`` [m], ``arrays`` (``read_trial``'s)}.
    problems : list of (path, reason)
        The recordings left out and why.

    Raises
    ------
    TrialsError
        The same trial number in two files, naming both.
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


def model_step(trajectories, setpoints) -> tuple[float, str]:
    """The step the model's limits are computed for.

    Parameters
    ----------
    trajectories : dict
        trial -> {``t`` [s], ``x`` [m]} arrays.
    setpoints : dict
        trial -> setpoint [m] ({} when none was recorded).

    Returns
    -------
    size : float
        The median |setpoint - initial position| [m] of the recorded trials, or the default
        step ``DEFAULT_SETPOINT`` when none was recorded.
    source : str
        Where the size comes from, in words.
    """
    steps = [abs(setpoints[t] - float(trajectories[t]['x'][0])) for t in setpoints
             if t in trajectories]
    if steps:
        return float(np.median(steps)), 'the recorded setpoints and initial positions'
    return DEFAULT_SETPOINT, f'the default step 0 -> {DEFAULT_SETPOINT:g} m (none was recorded)'


def modelled_factors(table: pd.DataFrame, factors) -> tuple[list, dict]:
    """The factors the models can estimate: those the trials vary.

    Parameters
    ----------
    table : DataFrame
        The usable trials, one column per factor [actual units].
    factors : sequence of Factor
        The design's factors.

    Returns
    -------
    modelled : list of Factor
        The factors with at least two levels in ``table``, in order.
    dropped : dict
        factor name -> why it drops out of the models (one level only).
    """
    modelled, dropped = [], {}
    for factor in factors:
        values = table[factor.name].unique()
        if len(values) < 2:
            dropped[factor.name] = (f'factor {factor.name!r} has a single level '
                                    f'({values[0]:g} {factor.unit}): its effect cannot be '
                                    'estimated, so it drops out of the ANOVA and RSM')
        else:
            modelled.append(factor)
    return modelled, dropped


def _fit_models(result: dict, table: pd.DataFrame, factors, skip) -> None:
    """ANOVA and RSM of every response that varies, into ``result``; ``skip(key, reason)`` for
    each model that cannot be fitted."""
    names = [f.name for f in factors]
    for response in [r for r in RESPONSES if r in table.columns]:
        if table[response].nunique() < 2:
            skip(response, f'{response} is the same in every trial: no ANOVA or RSM for it')
            continue
        if not factors:
            skip(response, f'no factor has two levels: no ANOVA or RSM for {response}')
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


def analyse(table: pd.DataFrame, factors, excluded, paper_table=None, goals=None, plant=None,
            step=(DEFAULT_SETPOINT, 'the default step'), confirmation_record=None) -> dict:
    """Everything ``analysis.json`` holds, plus the fitted models for the figures.

    Parameters
    ----------
    table : DataFrame
        The usable trials (``trials.read_trials``).
    factors : sequence of Factor
        The design's factors.
    excluded : list of dict
        {trial, file, reason, ...} of the trials left out.
    paper_table : DataFrame, optional
        The paper's Table 4 to compare with (None: no comparison).
    goals : dict, optional
        Desirability goals (``analyze.read_goals``; None: the defaults).
    plant : PlantParams, optional
        A plant parameter set, for the model's part of the comparison.
    step : (float, str)
        The step size [m] the model's limits are computed for, and its source.
    confirmation_record : dict, optional
        A confirmation run (``confirmation.read_confirmation``).

    Returns
    -------
    dict
        ``n_trials``; ``excluded_trials`` (``excluded``); ``factors`` ([{name, unit,
        levels}]); ``units`` (response -> unit); ``anova_main_effects`` and ``rsm`` (response
        -> ``stats.anova_main_effects`` / ``stats.response_surface``); ``optimum``
        (``desirability.desirability_optimum`` or None); ``comparison`` (``explain.explain`` or
        None); ``confirmation`` (``confirmation.compare`` or None); ``skipped`` (response or
        factor -> why its models were not fitted); and ``_modelled`` (the factors in the
        models, for the figures; JSON leaves it out).

    Raises
    ------
    desirability.GoalsError
        Goals for a response without a surface, or goals the data make ill posed.
    """
    result = {'n_trials': int(len(table)),
              'excluded_trials': list(excluded),
              'factors': [{'name': f.name, 'unit': f.unit, 'levels': [f.low, f.centre, f.high]}
                          for f in factors],
              'units': {r: UNITS[r] for r in RESPONSES},
              'anova_main_effects': {}, 'rsm': {}, 'optimum': None, 'comparison': None,
              'confirmation': None, 'skipped': {}}

    def skip(key, reason):
        result['skipped'][key] = reason
        warnings.warn(reason, stacklevel=3)

    modelled, dropped = modelled_factors(table, factors)
    for name, reason in dropped.items():
        skip(name, reason)
    result['_modelled'] = modelled
    _fit_models(result, table, modelled, skip)
    if result['rsm']:
        if goals is not None and set(goals) - set(result['rsm']):
            raise desirability.GoalsError(f'desirability goals for '
                                   f'{sorted(set(goals) - set(result["rsm"]))}: no response '
                                   'surface was fitted for them')
        result['optimum'] = desirability.desirability_optimum(result['rsm'], table, modelled, goals)
        for warning in result['optimum']['warnings']:
            warnings.warn(warning, stacklevel=2)
    if paper_table is not None:
        names = [f.name for f in factors]
        paper = {r: stats.anova_main_effects(paper_table, names, r)
                 for r in RESPONSES if r in paper_table.columns}
        comparison = stats.compare_with_paper(result['anova_main_effects'], paper)
        comparison['model_step'] = {'size': step[0], 'source': step[1]}
        result['comparison'] = explain.explain(comparison, table, paper_table, factors, plant,
                                               step[0])
    if confirmation_record is not None:
        result['confirmation'] = confirmation.compare(confirmation_record, result['rsm'],
                                                      modelled)
        for warning in result['confirmation']['warnings']:
            warnings.warn(f'confirmation: {warning}', stacklevel=2)
    return result
