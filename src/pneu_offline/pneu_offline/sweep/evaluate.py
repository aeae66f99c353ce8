"""One sample of a sweep: the whole design through the batch closed loop, then the analysis'
own functions (``stats.anova_main_effects``, ``stats.compare_with_paper``, ``explain.fmax_rows``)
on the settled trials, as ``analyze`` analyses a trials table."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from pneu_analysis import explain, stats
from pneu_analysis.design import Design, config_path, load_design
from pneu_analysis.metrics import RESPONSES
from pneu_analysis.trials import read_trials
from pneu_fuzzy_controller.fis import Fis
from pneu_fuzzy_controller.fuzzy_pd import FuzzyPD
from pneu_offline.batch import run_design
from pneu_offline.sweep.spec import GAIN_SPECS, Spec
from pneu_plant.model import PlantParams

CONCLUSIONS = tuple(number for number, *_ in stats.PAPER_CONCLUSIONS)


@dataclass(frozen=True)
class Context:
    """What every sample of one spec shares, loaded once by the client and sent to the workers
    (so they read no file): the design, base plant, FIS and Table 4 with its ANOVA."""

    spec: Spec
    design: Design
    base: PlantParams
    fis: Fis
    gains: dict
    paper_table: pd.DataFrame
    paper_anova: dict

    @property
    def factor_names(self) -> list[str]:
        return [f.name for f in self.design.factors]


def context(spec: Spec) -> Context:
    """Load what every sample of ``spec`` shares, so that a file that cannot be used refuses
    the sweep before anything starts.

    Parameters
    ----------
    spec : Spec
        The checked spec.

    Returns
    -------
    Context
        The design, base plant, FIS and gains [1/m, s/m], Table 4 and its ANOVA.

    Raises
    ------
    ValueError, OSError
        A design, plant parameters or FIS file that cannot be used, or a setpoint [m] off the
        stroke of some run.
    """
    design = load_design(spec.design)
    base = PlantParams.from_yaml(spec.plant_params) if spec.plant_params else \
        PlantParams.default()
    controller = FuzzyPD.from_fis(spec.fis) if spec.fis else FuzzyPD.default()
    names = [f.name for f in design.factors]
    paper_table = read_trials(config_path('paper_table4.csv'), names)[0]
    paper_anova = {r: stats.anova_main_effects(paper_table, names, r) for r in RESPONSES}
    for index in range(len(design.runs)):  # a setpoint off the stroke of some run, found now
        if not 0.0 <= spec.setpoint <= design.plant_params(base, index).stroke:
            raise ValueError(f'setpoint = {spec.setpoint!r} m must be within the stroke')
    gains = {'error_gain': controller.error_gain, 'derivative_gain': controller.derivative_gain}
    return Context(spec, design, base, controller.fis, gains, paper_table, paper_anova)


def columns(spec: Spec, factor_names) -> dict:
    """{column: pandas dtype} of the dataset, in order.

    Parameters
    ----------
    spec : Spec
        The sweep's spec (its uncertain parameters).
    factor_names : sequence of str
        The design's factors.

    Returns
    -------
    dict
        {column: pandas dtype}: ``sample``; each uncertain parameter [SI] (``object`` for a
        choice of names); ``C_<response>_<factor>`` [%] (the %C of the main-effects ANOVA);
        ``holds_<conclusion>`` (boolean); ``settled`` (trials); ``Ts_mean`` and ``Ts_max``
        [s], ``OS_max`` [%] (over the settled trials: how fast and how calm the rig is, what
        ``bench/tune_gains.py`` chooses the gains by); ``fmax_median_dev`` and
        ``fmax_max_dev`` (|rig / Table 4 - 1| over Table 4's consistent rows, [1]); ``error``
        (why the sample's plant is invalid, empty otherwise).
    """
    found = {'sample': 'int64'}
    for parameter in spec.parameters:
        found[parameter.name] = ('object' if parameter.args and isinstance(parameter.args[0], str)
                                 and parameter.distribution == 'choice' else 'float64')
    for response in RESPONSES:
        found.update({f'C_{response}_{f}': 'float64' for f in factor_names})
    found.update({f'holds_{c}': 'boolean' for c in CONCLUSIONS})
    found.update({'settled': 'int64', 'Ts_mean': 'float64', 'Ts_max': 'float64',
                  'OS_max': 'float64', 'fmax_median_dev': 'float64', 'fmax_max_dev': 'float64',
                  'error': 'object'})
    return found


def evaluate(ctx: Context, sample: int, values: dict) -> dict:
    """One sample: run the design with ``values`` set, analyse it.

    Parameters
    ----------
    ctx : Context
        The spec's shared inputs (``context``).
    sample : int
        The sample's index in the sweep.
    values : dict
        {parameter: value [SI]} drawn for it (plant parameters and controller gains).

    Returns
    -------
    dict
        One dataset row (keys as ``columns``). A draw that makes an invalid plant or controller
        has its reason in ``error`` and no results.
    """
    names = ctx.factor_names
    row = {'sample': int(sample), **values, 'settled': 0, 'Ts_mean': math.nan,
           'Ts_max': math.nan, 'OS_max': math.nan, 'fmax_median_dev': math.nan,
           'fmax_max_dev': math.nan, 'error': ''}
    row.update({f'C_{r}_{f}': math.nan for r in RESPONSES for f in names})
    row.update({f'holds_{c}': None for c in CONCLUSIONS})
    gains = {**ctx.gains, **{k: v for k, v in values.items() if k in GAIN_SPECS}}
    plant = {k: v for k, v in values.items() if k not in GAIN_SPECS}
    try:
        controller = FuzzyPD(ctx.fis, gains['error_gain'], gains['derivative_gain'])
        params = dataclasses.replace(ctx.base, **plant)
        table, _ = run_design(ctx.design, params, controller, ctx.spec.duration,
                              ctx.spec.setpoint)
    except ValueError as error:
        row['error'] = str(error)
        return row
    settled = table[table['status'] == 'ok'].reset_index(drop=True)
    row['settled'] = len(settled)
    anova = {}
    for response in RESPONSES:
        if settled[response].nunique() < 2:  # as analyze skips it: nothing to apportion
            continue
        try:
            anova[response] = stats.anova_main_effects(settled, names, response)
        except ValueError:  # too few settled trials for the model
            continue
        row.update({f'C_{response}_{f}': _finite(c)
                    for f, c in stats.contributions(anova[response]).items()})
    comparison = stats.compare_with_paper(anova, ctx.paper_anova)
    for verdict in comparison['conclusions']:
        row[f'holds_{verdict["conclusion"]}'] = verdict['holds_on_rig']
    if len(settled):
        row.update(Ts_mean=float(settled['Ts'].mean()), Ts_max=float(settled['Ts'].max()),
                   OS_max=float(settled['OS'].max()))
        _, agreement = explain.fmax_rows(settled, ctx.paper_table, ctx.design.factors)
        row['fmax_median_dev'] = _finite(agreement.get('median_abs_relative_difference'))
        row['fmax_max_dev'] = _finite(agreement.get('max_abs_relative_difference'))
    return row


def _finite(value) -> float:
    return math.nan if value is None else float(value)


def frame(rows, spec: Spec, factor_names) -> pd.DataFrame:
    """The rows as a DataFrame of the dataset's columns and types (every part alike).

    Parameters
    ----------
    rows : list of dict
        Dataset rows (``evaluate``).
    spec : Spec
        The sweep's spec.
    factor_names : sequence of str
        The design's factors.

    Returns
    -------
    pandas.DataFrame
        The rows, with the columns and dtypes of ``columns`` (units as there).
    """
    types = columns(spec, factor_names)
    return pd.DataFrame(rows, columns=list(types)).astype(types)


def evaluate_chunk(ctx: Context, samples, unit_rows, numba_threads=None) -> pd.DataFrame:
    """One task: the rows of a chunk of samples.

    Parameters
    ----------
    ctx : Context
        The spec's shared inputs.
    samples : sequence of int
        The samples' indices.
    unit_rows : array, shape (len(samples), k)
        Their unit-cube points (``Spec.unit_draws``).
    numba_threads : dict, optional
        {worker address: threads} for the compiled closed loop's ``prange`` (on a Dask
        worker); None keeps numba's default.

    Returns
    -------
    pandas.DataFrame
        The chunk's rows (``frame``).
    """
    if numba_threads:
        import numba
        from distributed import get_worker

        numba.set_num_threads(numba_threads.get(get_worker().address, 1))
    rows = [evaluate(ctx, int(s), ctx.spec.values(u))
            for s, u in zip(samples, np.asarray(unit_rows), strict=True)]
    return frame(rows, ctx.spec, ctx.factor_names)
