"""Why the rig and the paper agree or part on each of the paper's conclusions, computed from the
data at hand (ROS-free; it never imports the plant package: the plant model's quantities are
computed only from a parameter set the caller passes in).

* ``fmax_rows``: Fmax row by row against Table 4, each as a ratio to the bound A Ps.
* ``bores``: per bore, the measured Fmax/(A Ps) and settling times and, with plant parameters,
  the model's time constants and speed limits at each design level of load and pressure, and the
  regime (viscous-, flow- or inertia-limited) they imply (``limits``).
* ``explain``: adds to a ``stats.compare_with_paper`` result an ``explanation`` (text) and a
  one-line ``reason`` per conclusion, and ``fmax_rows``, ``fmax_agreement``, ``itae`` and
  ``bores``.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pandas as pd

from pneu_analysis.metrics import UNITS

# A(P1 - P2) <= A Ps: chamber 1 is at most at supply and chamber 2 at least at atmosphere. A
# row above this bound (by more than the table's rounding) cannot be a measured force.
FORCE_BOUND_TOLERANCE = 0.01
ROLES = {'load': 'load_mass', 'pressure': 'supply_pressure', 'bore': 'bore'}


def _roles(factors) -> dict:
    """role -> the factor that sets that plant parameter (only the roles the design has)."""
    by_parameter = {f.parameter: f for f in factors}
    return {role: by_parameter[p] for role, p in ROLES.items() if p in by_parameter}


def force_bound(table: pd.DataFrame, roles: dict) -> np.ndarray:
    """The largest force the supply can give, A Ps, per row.

    Parameters
    ----------
    table : DataFrame
        Rows with the bore and supply-pressure factor columns [their factor units].
    roles : dict
        ``load``/``pressure``/``bore`` -> the Factor that sets that plant parameter.

    Returns
    -------
    ndarray
        A Ps [N]: piston area from the bore, supply pressure gauge.
    """
    bore = table[roles['bore'].name].to_numpy(dtype=float) * roles['bore'].to_si
    pressure = table[roles['pressure'].name].to_numpy(dtype=float) * roles['pressure'].to_si
    return math.pi * bore ** 2 / 4.0 * pressure


def fmax_rows(rig: pd.DataFrame, paper: pd.DataFrame, factors) -> tuple[list, dict]:
    """Fmax of each rig trial whose factors are a row of Table 4, against that row.

    Parameters
    ----------
    rig, paper : DataFrame
        The rig's trials and Table 4 (factor columns and ``Fmax`` [N]).
    factors : sequence of Factor
        The design's factors.

    Returns
    -------
    rows : list of dict
        ``trial``, ``paper_trial``, the factors [actual units], ``rig`` and ``paper`` (Fmax
        [N]), ``A_Ps`` [N], ``rig_ratio`` and ``paper_ratio`` (Fmax / (A Ps)) and
        ``paper_inconsistent`` (Table 4's force exceeds A Ps, which no chamber pressure between
        atmosphere and supply can give).
    agreement : dict
        ``rows`` (consistent rows compared), ``median_abs_relative_difference`` and
        ``max_abs_relative_difference`` (of |rig/paper - 1| over them; None without any) and
        ``paper_inconsistent_trials``; or ``rows`` 0 and ``why_none`` when the design has no
        bore or pressure factor or no Fmax.
    """
    roles = _roles(factors)
    if 'bore' not in roles or 'pressure' not in roles or 'Fmax' not in rig or 'Fmax' not in paper:
        return [], {'rows': 0, 'why_none': 'the design has no bore or no supply pressure factor, '
                                           'or Fmax was not measured'}
    names = [f.name for f in factors]
    paper_bound = force_bound(paper, roles)
    rows = []
    for index, row in rig.sort_values('trial').iterrows():
        same = np.all([np.isclose(paper[n].to_numpy(dtype=float), row[n], rtol=1e-6, atol=0.0)
                       for n in names], axis=0)
        if not same.any():
            continue
        match = int(np.flatnonzero(same)[0])
        bound = float(force_bound(rig.loc[[index]], roles)[0])
        paper_fmax = float(paper['Fmax'].iloc[match])
        rows.append({'trial': int(row['trial']), 'paper_trial': int(paper['trial'].iloc[match]),
                     **{n: float(row[n]) for n in names},
                     'rig': float(row['Fmax']), 'paper': paper_fmax, 'A_Ps': bound,
                     'rig_ratio': float(row['Fmax']) / bound,
                     'paper_ratio': paper_fmax / float(paper_bound[match]),
                     'paper_inconsistent': bool(paper_fmax > (1.0 + FORCE_BOUND_TOLERANCE)
                                                * float(paper_bound[match]))})
    consistent = [r for r in rows if not r['paper_inconsistent']]
    differences = np.array([abs(r['rig'] / r['paper'] - 1.0) for r in consistent])
    agreement = {'rows': len(consistent),
                 'median_abs_relative_difference': (float(np.median(differences))
                                                    if len(differences) else None),
                 'max_abs_relative_difference': (float(np.max(differences))
                                                 if len(differences) else None),
                 'paper_inconsistent_trials': sorted({r['paper_trial'] for r in rows
                                                      if r['paper_inconsistent']})}
    return rows, agreement


def limits(params, step: float) -> dict:
    """The model's time constants and speed limits for one parameter set and a step.

    Each of the three times is a lower bound on the time to cover the step set by one
    effect alone; the largest binds, and names the regime:

    * viscous: the terminal velocity A Ps / f1 at which viscous friction f1 eats the largest
      drive force A Ps; ``viscous_time`` = step / that velocity. ``mechanical_time_constant``
      (M+m)/f1 is how fast the velocity approaches it.
    * flow: a chamber of pressure P whose volume grows at A v keeps its pressure only if the
      valve feeds it dm/dt = P A v / (R T) (from P V = m R T, or the adiabatic chamber equation
      dP/dt = kappa (R T dm/dt - P A v) / V at dP/dt = 0, where kappa cancels). The valve's
      largest flow is the choked one at full opening, dm/dt = rho0 C Ps_abs (ISO 6358, upstream
      at supply and the reference temperature). Holding the driving chamber at supply pressure,
      P = Ps_abs, allows v = rho0 C Ps_abs R T / (P A) = rho0 C R T / A: faster, the chamber
      pressure and with it the force fall. ``flow_time`` = step / that velocity (an
      order-of-magnitude limit). ``fill_time``: the same flow filling the chamber at the end of
      the step, A (l0 + step), from atmosphere to supply.
    * inertia: under the full force A Ps alone, the step takes sqrt(2 step (M+m) / (A Ps)).

    Parameters
    ----------
    params : PlantParams
        A ``pneu_plant`` parameter set (SI; the bore-scaled ``*_at_bore`` friction and valve).
    step : float
        The step [m].

    Returns
    -------
    dict
        ``moving_mass`` [kg], ``piston_area`` [m^2], ``viscous_friction`` [N s/m],
        ``sonic_conductance`` [m^3/(s Pa)], ``A_Ps`` [N], ``mechanical_time_constant`` [s],
        ``viscous_velocity`` [m/s], ``viscous_time`` [s], ``flow_velocity`` [m/s],
        ``flow_time`` [s], ``fill_time`` [s], ``inertial_time`` [s] and ``regime``
        (``viscous-limited``, ``flow-limited`` or ``inertia-limited``).
    """
    area, mass = params.piston_area, params.moving_mass
    friction = params.viscous_friction_at_bore
    drive = area * params.supply_pressure
    choked_flow = (params.reference_density * params.sonic_conductance_at_bore
                   * params.supply_pressure_absolute)
    rt = params.gas_constant * params.temperature
    viscous_velocity = drive / friction if friction > 0 else math.inf
    flow_velocity = choked_flow * rt / (params.supply_pressure_absolute * area)
    times = {'viscous-limited': step / viscous_velocity, 'flow-limited': step / flow_velocity,
             'inertia-limited': math.sqrt(2.0 * step * mass / drive)}
    filled_mass = ((params.supply_pressure_absolute - params.atmospheric_pressure)
                   * area * (params.dead_length + step) / rt)
    return {'moving_mass': mass, 'piston_area': area, 'viscous_friction': friction,
            'sonic_conductance': params.sonic_conductance_at_bore, 'A_Ps': drive,
            'mechanical_time_constant': mass / friction if friction > 0 else math.inf,
            'viscous_velocity': viscous_velocity, 'viscous_time': times['viscous-limited'],
            'flow_velocity': flow_velocity, 'flow_time': times['flow-limited'],
            'fill_time': filled_mass / choked_flow,
            'inertial_time': times['inertia-limited'],
            'regime': max(times, key=times.get)}


def bores(rig: pd.DataFrame, paper, factors, plant=None, step: float = 0.1) -> list:
    """Per bore level of the rig's trials, what the measurements and the model say.

    Parameters
    ----------
    rig : DataFrame
        The rig's trials.
    paper : DataFrame or None
        Table 4.
    factors : sequence of Factor
        The design's factors.
    plant : PlantParams, optional
        The base parameter set, for the model's limits.
    step : float, optional
        The step [m] the limits are computed for.

    Returns
    -------
    list of dict
        Per bore (ascending): ``bore`` and ``unit``, ``piston_area`` [m^2], ``trials``;
        ``rig`` and ``paper``: {``fmax_over_A_Ps``: [min, max], ``Ts``: [min, max] [s]}; with
        ``plant``, ``model``: {``at``, ``step`` [m], ``conditions`` (``limits`` at each design
        level of load and supply pressure), ``regimes`` (regime -> count), ``regime`` (the
        commonest)}. Empty when the design has no bore or pressure factor.
    """
    roles = _roles(factors)
    if 'bore' not in roles or 'pressure' not in roles:
        return []
    bore_factor = roles['bore']
    result = []
    for bore in sorted(rig[bore_factor.name].unique()):
        entry = {'bore': float(bore), 'unit': bore_factor.unit,
                 'piston_area': math.pi * (bore * bore_factor.to_si) ** 2 / 4.0,
                 'trials': int((rig[bore_factor.name] == bore).sum())}
        for source, table in (('rig', rig), ('paper', paper)):
            if table is None:
                continue
            rows = table[np.isclose(table[bore_factor.name], bore, rtol=1e-6, atol=0.0)]
            if rows.empty:
                continue
            measured = {}
            if 'Fmax' in rows:
                ratio = rows['Fmax'].to_numpy(dtype=float) / force_bound(rows, roles)
                measured['fmax_over_A_Ps'] = [float(ratio.min()), float(ratio.max())]
            if 'Ts' in rows:
                measured['Ts'] = [float(rows['Ts'].min()), float(rows['Ts'].max())]
            entry[source] = measured
        if plant is not None:
            entry['model'] = _model(plant, factors, roles, bore, step)
        result.append(entry)
    return result


def _model(plant, factors, roles, bore, step) -> dict:
    fields = {f.name for f in dataclasses.fields(plant)}
    others = [roles[r] for r in ('load', 'pressure') if r in roles]
    conditions = []
    for values in itertools.product(*[(f.low, f.centre, f.high) for f in others]):
        changes = {roles['bore'].parameter: bore * roles['bore'].to_si}
        changes.update({f.parameter: v * f.to_si for f, v in zip(others, values, strict=True)})
        if set(changes) - fields:
            return {'why_none': f'the plant parameters have no {sorted(set(changes) - fields)}'}
        params = dataclasses.replace(plant, **changes)
        conditions.append({**{f.name: v for f, v in zip(others, values, strict=True)},
                           **limits(params, step)})
    counts = pd.Series([c['regime'] for c in conditions]).value_counts()
    return {'at': 'each design level of ' + ' and '.join(f.name for f in others),
            'step': step, 'conditions': conditions,
            'regimes': {k: int(v) for k, v in counts.items()},
            'regime': str(counts.index[0])}


def level_means(table: pd.DataFrame, factor: str, response: str) -> pd.Series:
    """The level means of a response.

    Parameters
    ----------
    table : DataFrame
        Trials.
    factor, response : str
        Column names.

    Returns
    -------
    Series
        Mean of ``response`` [its unit] at each level of ``factor``, levels ascending.
    """
    return table.groupby(factor)[response].mean().sort_index()


def _span(means: pd.Series, unit: str) -> str:
    return f'{means.min():.3g}-{means.max():.3g} {unit}'.strip()


def _means_text(table, factors, response, paper=False) -> str:
    unit = '"ms" (as printed)' if paper and response == 'ITAE' else UNITS.get(response, '')
    parts = []
    for f in factors:
        means = level_means(table, f.name, response)
        parts.append(f'{f.name} {_span(means, unit)}')
    return ', '.join(parts)


def _trend(table, factor, response) -> tuple[str, str]:
    """('rises with'|'falls with'|'is not monotone in', 'levels: means unit') of the level
    means of ``response`` over ``factor``."""
    means = level_means(table, factor.name, response)
    steps = np.diff(means.to_numpy())
    word = ('rises with' if np.all(steps > 0) else 'falls with' if np.all(steps < 0)
            else 'is not monotone in')
    levels = '/'.join(f'{v:g}' for v in means.index)
    values = '/'.join(f'{v:.3g}' for v in means.to_numpy())
    return word, f'{levels} {factor.unit}: {values} {UNITS.get(response, "")}'.strip()


def _shares(shares: dict) -> str:
    ordered = sorted(shares.items(), key=lambda kv: -(kv[1] or 0.0))
    return ', '.join(f'{k} {v:.1f} %' for k, v in ordered if v is not None)


def _holds(value) -> str:
    return 'not tested' if value is None else ('holds' if value else 'does not hold')


def itae_note(rig, paper) -> dict:
    """Why Table 4's ITAE cannot be compared with the rig's, with the numbers.

    Parameters
    ----------
    rig : DataFrame or None
        The rig's trials (its ITAE and Ts spans are added when it has both).
    paper : DataFrame
        Table 4, with ``ITAE`` and ``Ts``.

    Returns
    -------
    dict
        ``comparable`` (False), ``reason`` (the text) and ``paper``: {``ITAE``: [min, max] (as
        printed), ``Ts``: [min, max] [s]}.
    """
    def ratio(series):
        low, high = float(series.min()), float(series.max())
        return low, high, (high / low if low > 0 else math.inf)

    p_lo, p_hi, p_ratio = ratio(paper['ITAE'])
    t_lo, t_hi, t_ratio = ratio(paper['Ts'])
    text = ('The paper\'s ITAE cannot be compared with the rig\'s. Table 4 prints it in "ms", '
            'which cannot be a unit of the integral of t |e| dt it defines (m s^2 in SI), and its '
            f'values span only {p_lo:.3g}-{p_hi:.3g} ({p_ratio:.2f}x) while its Ts spans '
            f'{t_lo:.3g}-{t_hi:.3g} s ({t_ratio:.1f}x). That integral grows like Ts^2 (a straight '
            'ramp onto the setpoint in Ts gives step x Ts^2 / 6), so a '
            f'{t_ratio:.1f}x span of Ts means about {t_ratio ** 2:.0f}x in ITAE.')
    if rig is not None and {'ITAE', 'Ts'} <= set(rig.columns):
        r_lo, r_hi, r_ratio = ratio(rig['ITAE'])
        s_lo, s_hi, s_ratio = ratio(rig['Ts'])
        text += (f' The rig\'s ITAE spans {r_lo:.3g}-{r_hi:.3g} m s^2 ({r_ratio:.0f}x) while its '
                 f'Ts spans {s_lo:.3g}-{s_hi:.3g} s ({s_ratio:.1f}x).')
    return {'comparable': False, 'reason': text,
            'paper': {'ITAE': [p_lo, p_hi], 'Ts': [t_lo, t_hi]}}


def explain(comparison: dict, rig: pd.DataFrame, paper: pd.DataFrame, factors, plant=None,
            step: float = 0.1) -> dict:
    """The comparison with the paper, explained from the data at hand.

    Parameters
    ----------
    comparison : dict
        A ``stats.compare_with_paper`` result; completed in place.
    rig, paper : DataFrame
        The rig's trials and Table 4.
    factors : sequence of Factor
        The design's factors.
    plant : PlantParams, optional
        For the model's limits per bore.
    step : float, optional
        The step [m] those limits are computed for.

    Returns
    -------
    dict
        ``comparison`` with ``fmax_rows`` and ``fmax_agreement`` (``fmax_rows``), ``itae``
        (``itae_note``, or None without ITAE and Ts in Table 4), ``bores`` (``bores``) and, in
        each conclusion, ``explanation`` (text) and ``reason`` (one line).
    """
    roles = _roles(factors)
    rows, agreement = fmax_rows(rig, paper, factors)
    comparison['fmax_rows'] = rows
    comparison['fmax_agreement'] = agreement
    comparison['itae'] = (itae_note(rig, paper) if {'ITAE', 'Ts'} <= set(paper.columns)
                          else None)
    comparison['bores'] = bores(rig, paper, factors, plant, step)
    shares = {r: e['contribution_pct'] for r, e in comparison['responses'].items()}
    for conclusion in comparison['conclusions']:
        parts, reasons = [], []
        for response in conclusion['responses']:
            if response not in rig.columns:
                continue
            rig_share = shares.get(response, {}).get('rig')
            paper_share = shares.get(response, {}).get('paper')
            parts.append(f'{response}: on the rig {_shares(rig_share) if rig_share else "no ANOVA"}'
                         f'; in Table 4 {_shares(paper_share) if paper_share else "no ANOVA"}. '
                         f'Level means on the rig: {_means_text(rig, factors, response)}; in '
                         f'Table 4: {_means_text(paper, factors, response, paper=True)}.')
            if rig_share and paper_share:
                top_rig = max(rig_share, key=rig_share.get)
                top_paper = max(paper_share, key=paper_share.get)
                reasons.append(f'{response}: {top_rig} dominates on the rig '
                               f'({rig_share[top_rig]:.0f} %), {top_paper} in Table 4 '
                               f'({paper_share[top_paper]:.0f} %)')
        physics, reason = PHYSICS[conclusion['conclusion']](rig, paper, factors, roles,
                                                             comparison)
        verdict = (f'Rig: {_holds(conclusion["holds_on_rig"])}. Table 4: '
                   f'{_holds(conclusion["holds_in_paper_table4"])}.')
        conclusion['explanation'] = ' '.join([verdict, *parts, physics]).strip()
        conclusion['reason'] = '; '.join([*reasons, reason]) if reason else '; '.join(reasons)
    return comparison


def _span_ratio(factor) -> tuple[float, float, float]:
    """(low, high, high/low) of a factor's design levels in SI."""
    low, high = factor.low * factor.to_si, factor.high * factor.to_si
    return low, high, high / low if low > 0 else math.inf


def _mass_text(roles, comparison) -> tuple[str, float]:
    load = roles['load']
    model = next((b['model'] for b in comparison['bores'] if 'conditions' in b.get('model', {})),
                 None)
    if model:
        masses = [c['moving_mass'] for c in model['conditions']]
        return (f'M+m {max(masses) / min(masses):.1f}x ({min(masses):.3g}-{max(masses):.3g} kg)',
                max(masses) / min(masses))
    low, high, ratio = _span_ratio(load)
    return (f'the load m {ratio:.1f}x ({low:g}-{high:g} kg; M+m spans less: the piston mass M '
            'is known only with --plant-params)', ratio)


def _regimes_text(comparison) -> str:
    parts = []
    for bore in comparison['bores']:
        model = bore.get('model', {})
        if 'regimes' in model:
            counts = ', '.join(f'{k} {v}/{len(model["conditions"])}'
                               for k, v in model['regimes'].items())
            constants = [c['mechanical_time_constant'] for c in model['conditions']]
            binding = [max(c['viscous_time'], c['flow_time'], c['inertial_time'])
                       for c in model['conditions']]
            parts.append(f'{bore["bore"]:g} {bore["unit"]}: {counts}, binding time '
                         f'{min(binding):.3g}-{max(binding):.3g} s, (M+m)/f1 = '
                         f'{min(constants):.3g}-{max(constants):.3g} s')
    if not parts:
        return ''
    return (' The model\'s regimes per bore (at each design level of load and pressure): '
            + '; '.join(parts) + '.')


def _physics_i(rig, paper, factors, roles, comparison) -> tuple[str, str]:
    if not {'load', 'bore'} <= set(roles):
        return '', ''
    d_lo, d_hi, _ = _span_ratio(roles['bore'])
    area_ratio = (d_hi / d_lo) ** 2
    mass, mass_ratio = _mass_text(roles, comparison)
    text = (f'Why: in Eqs. 1-6 the load enters only through the moving mass M+m, and what a '
            f'pressure difference does to that mass goes with (M+m)/A. Across this design A '
            f'spans {area_ratio:.0f}x ({d_lo * 1e3:g}-{d_hi * 1e3:g} mm bore) and {mass}, so '
            'where inertia shapes the motion the bore outweighs the load, and where the motion '
            'is viscous- or flow-limited the load does nothing while the bore still sets the '
            'speed (A Ps / f1, or the valve\'s flow over A).' + _regimes_text(comparison))
    return text, f'(M+m)/A: A spans {area_ratio:.0f}x, mass {mass_ratio:.1f}x'


def _physics_ii(rig, paper, factors, roles, comparison) -> tuple[str, str]:
    text, reason = [], []
    if 'load' in roles and 'OS' in rig and 'OS' in paper:
        rig_word, rig_values = _trend(rig, roles['load'], 'OS')
        paper_word, paper_values = _trend(paper, roles['load'], 'OS')
        text.append(f'On the rig OS {rig_word} the load ({rig_values}); in Table 4 it '
                    f'{paper_word} the load ({paper_values}). In Eqs. 1-6 a heavier load carries '
                    'more momentum into the setpoint for the same drive force, which the '
                    'controller must take out before it gets there.')
        reason.append(f'OS {rig_word.split()[0]} with load on the rig, '
                      f'{paper_word.split()[0]} in Table 4')
    if comparison.get('itae'):
        text.append(comparison['itae']['reason'])
        reason.append("the paper's ITAE cannot be compared")
    return ' '.join(text), '; '.join(reason)


def _physics_iii(rig, paper, factors, roles, comparison) -> tuple[str, str]:
    if not {'pressure', 'bore'} <= set(roles):
        return '', ''
    d_lo, d_hi, _ = _span_ratio(roles['bore'])
    p_lo, p_hi, p_ratio = _span_ratio(roles['pressure'])
    area_ratio = (d_hi / d_lo) ** 2
    per_bore = []
    for bore in comparison['bores']:
        ranges = [f'{source} {bore[source]["fmax_over_A_Ps"][0]:.2f}-'
                  f'{bore[source]["fmax_over_A_Ps"][1]:.2f}'
                  for source in ('rig', 'paper') if 'fmax_over_A_Ps' in bore.get(source, {})]
        per_bore.append(f'{bore["bore"]:g} {bore["unit"]}: ' + ', '.join(ranges))
    text = (f'Why: the pneumatic force A (P1 - P2) cannot exceed A Ps (chamber 1 at most at '
            f'supply, chamber 2 at least at atmosphere), and across this design A spans '
            f'{area_ratio:.0f}x while Ps spans {p_ratio:.0f}x, so the bore sets Fmax. '
            'Fmax / (A Ps) per bore: ' + '; '.join(per_bore) + '.')
    agreement = comparison['fmax_agreement']
    bad = agreement.get('paper_inconsistent_trials', [])
    rows = comparison['fmax_rows']
    if bad:
        ratios = [r['paper_ratio'] for r in rows if r['paper_inconsistent']]
        text += (f' Table 4 rows {", ".join(map(str, bad))} print {min(ratios):.1f}-'
                 f'{max(ratios):.1f}x A Ps, which no chamber pressure between atmosphere and '
                 'supply can give; they are left out of the row-by-row comparison.')
    reason = f'A Ps bounds Fmax and A spans {area_ratio:.0f}x'
    if agreement.get('rows'):
        text += (f' Against Table 4\'s {agreement["rows"]} consistent rows the rig\'s Fmax '
                 f'differs by a median '
                 f'{100 * agreement["median_abs_relative_difference"]:.1f} % (max '
                 f'{100 * agreement["max_abs_relative_difference"]:.1f} %).')
        reason += (f'; rig vs Table 4 median '
                   f'{100 * agreement["median_abs_relative_difference"]:.1f} %, max '
                   f'{100 * agreement["max_abs_relative_difference"]:.1f} % over '
                   f'{agreement["rows"]} rows')
    return text, reason


PHYSICS = {'i': _physics_i, 'ii': _physics_ii, 'iii': _physics_iii}
