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
    """The desirability optimum's factor values in actual units, {name: value}, from an
    ``analysis.json``; ValueError naming the file when it has none (e.g. no surface was fitted)."""
    path = Path(analysis_path)
    analysis = _json(path)
    optimum = analysis.get('optimum') if isinstance(analysis, dict) else None
    if not optimum or not isinstance(optimum.get('actual'), dict):
        raise ValueError(f'{path}: no desirability optimum (no response surface was fitted: see '
                         'its "skipped")')
    return {name: float(value) for name, value in optimum['actual'].items()}


def read_confirmation(path, factor_names) -> dict:
    """A confirmation record (see the module docstring), validated; ValueError naming the file
    and the entry that is wrong."""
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
        if not _finite(value):
            raise ValueError(f'{path}: factors.{name} = {value!r} must be a finite number')
    if not isinstance(record['status'], str):
        raise ValueError(f'{path}: status = {record["status"]!r} must be a string')
    measured = record['measured']
    if not isinstance(measured, dict) or not set(measured) <= set(RESPONSES):
        raise ValueError(f'{path}: measured must map responses ({list(RESPONSES)}) to numbers, '
                         f'got {measured!r}')
    for response, value in measured.items():
        if value is not None and not _finite(value):
            raise ValueError(f'{path}: measured.{response} = {value!r} must be a finite number '
                             'or null')
        if value is not None and impossible(response, value):
            raise ValueError(f'{path}: measured.{response}: {impossible(response, value)}')
    return {**record, 'file': str(path)}


def compare(record: dict, surfaces: dict, factors) -> dict:
    """Predicted (the fitted surface at exactly the record's factors, as the optimum's
    prediction is computed), its 95 % prediction interval and the measured value per response
    with a surface; ``inside_interval`` is None where nothing was measured."""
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


def _finite(value) -> bool:
    return (not isinstance(value, bool) and isinstance(value, (int, float))
            and math.isfinite(value))


def _json(path: Path):
    try:
        return json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ValueError(f'{path}: not a JSON file ({error})') from None
