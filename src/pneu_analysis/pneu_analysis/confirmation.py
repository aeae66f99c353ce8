"""The confirmation run (ROS-free): the desirability optimum run as one extra trial, its measured
responses against what the fitted surfaces predict there.

The experiment reads the optimum's factors with ``optimum_factors(analysis.json)``, runs them as
one trial (not appended to ``trials.csv``: its factors are not levels of the design) and writes a
JSON file::

    {"trial": 28, "factors": {"m": 10.0, "Ps": 0.576, "d": 0.05}, "status": "ok",
     "measured": {"Ts": 1.7, "OS": 4.1, "ITAE": 0.0021, "Fmax": 1120.0}}

(a response the trial did not give, e.g. Ts of a trial that did not settle, is ``null``).
``analyze --confirmation FILE`` then reports ``compare``'s result.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from pneu_analysis import stats
from pneu_analysis.metrics import RESPONSES, impossible


def optimum_factors(analysis_path) -> dict[str, float]:
    """The desirability optimum's factor values, from an analysis.

    Parameters
    ----------
    analysis_path : path-like
        An ``analysis.json``.

    Returns
    -------
    dict of str to float
        Factor name -> value [actual units].

    Raises
    ------
    ValueError
        Naming the file when it has no optimum (e.g. no surface was fitted) or is not JSON.
    """
    path = Path(analysis_path)
    analysis = _json(path)
    optimum = analysis.get('optimum') if isinstance(analysis, dict) else None
    if not optimum or not isinstance(optimum.get('actual'), dict):
        raise ValueError(f'{path}: no desirability optimum (no response surface was fitted: see '
                         'its "skipped")')
    return {name: float(value) for name, value in optimum['actual'].items()}


def read_confirmation(path, factor_names) -> dict:
    """A confirmation record (see the module docstring), validated.

    Parameters
    ----------
    path : path-like
        The record's JSON file.
    factor_names : sequence of str
        The factors it must give, exactly.

    Returns
    -------
    dict
        ``trial`` (int), ``factors`` (name -> value [actual units]), ``status`` (str),
        ``measured`` (response -> value in its unit, or None) and ``file`` (str, ``path``).

    Raises
    ------
    ValueError
        Naming the file and the entry that is wrong.
    """
    path = Path(path)
    record = _json(path)
    keys = {'trial', 'factors', 'status', 'measured'}
    if not isinstance(record, dict) or set(record) != keys:
        got = sorted(record) if isinstance(record, dict) else record
        raise ValueError(f'{path}: expected an object with exactly {sorted(keys)}; got {got!r}')
    trial = record['trial']
    if isinstance(trial, bool) or not isinstance(trial, int):
        raise ValueError(f'{path}: trial = {trial!r} must be a whole number')
    factors = record['factors']
    if not isinstance(factors, dict) or set(factors) != set(factor_names):
        raise ValueError(f'{path}: factors must give exactly {list(factor_names)}, got '
                         f'{factors!r}')
    for name, value in factors.items():
        if not _is_finite_number(value):
            raise ValueError(f'{path}: factors.{name} = {value!r} must be a finite number')
    if not isinstance(record['status'], str):
        raise ValueError(f'{path}: status = {record["status"]!r} must be a string')
    measured = record['measured']
    if not isinstance(measured, dict) or not set(measured) <= set(RESPONSES):
        raise ValueError(f'{path}: measured must map responses ({list(RESPONSES)}) to numbers, '
                         f'got {measured!r}')
    for response, value in measured.items():
        if value is not None and not _is_finite_number(value):
            raise ValueError(f'{path}: measured.{response} = {value!r} must be a finite number '
                             'or null')
        if value is not None and impossible(response, value):
            raise ValueError(f'{path}: measured.{response}: {impossible(response, value)}')
    return {**record, 'file': str(path)}


def compare(record: dict, surfaces: dict, factors) -> dict:
    """The confirmation run's measured responses against the surfaces' predictions.

    Parameters
    ----------
    record : dict
        ``read_confirmation``'s record.
    surfaces : dict
        Response -> ``stats.response_surface`` result.
    factors : sequence of Factor
        The factors the surfaces were fitted in (the record's other factors are not used).

    Returns
    -------
    dict
        ``file``, ``trial``, ``status`` and ``factors`` (the record's); ``responses``: per
        response with a surface, ``predicted`` (the surface at exactly the record's factors, as
        the optimum's prediction is computed), ``prediction_interval_95`` ([low, high]),
        ``measured`` and ``inside_interval`` (bool, None where nothing was measured); and
        ``warnings`` (list of str: an impossible prediction, a measured response without a
        surface, factors outside the design's range, a status not ``ok``).
    """
    point = stats.coded_point(factors, record['factors'])
    outside = [f.name for f, coded in zip(factors, point.values(), strict=True)
               if abs(coded) > 1.0 + 1e-9]  # coded_point keeps the factors' order
    responses, warnings = {}, []
    for response in [r for r in RESPONSES if r in surfaces]:
        prediction = stats.predict(surfaces[response], point)
        measured = record['measured'].get(response)
        low, high = prediction['prediction_interval_95']
        responses[response] = {**prediction, 'measured': measured,
                               'inside_interval': (None if measured is None
                                                   else bool(low <= measured <= high))}
        reason = impossible(response, prediction['predicted'])
        if reason:
            warnings.append(f'the surface predicts {reason} at the confirmation factors')
    missing = [r for r, v in record['measured'].items() if v is not None and r not in surfaces]
    if missing:
        warnings.append(f'no response surface for {missing}: measured but not predicted')
    if outside:
        warnings.append(f'factors {outside} lie outside the design\'s range: the prediction '
                        'extrapolates')
    if record['status'] != 'ok':
        warnings.append(f'the confirmation trial\'s status is {record["status"]!r}')
    return {'file': record['file'], 'trial': record['trial'], 'status': record['status'],
            'factors': dict(record['factors']), 'responses': responses, 'warnings': warnings}


def _is_finite_number(value) -> bool:
    """A JSON number (not a bool) that is finite."""
    return (not isinstance(value, bool) and isinstance(value, (int, float))
            and math.isfinite(value))


def _json(path: Path):
    try:
        return json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ValueError(f'{path}: not a JSON file ({error})') from None
