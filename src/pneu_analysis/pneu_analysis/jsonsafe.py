"""The one way the rig writes Python values as JSON: strict JSON (no NaN or Infinity), so any
reader takes the files the rig writes."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np


def json_safe(value):
    """``value`` with every part JSON can hold as it is.

    Parameters
    ----------
    value : object
        Nested dicts, lists and tuples of numbers (Python or numpy), strings, paths, bools and
        None.

    Returns
    -------
    object
        The same structure with non-finite floats as None, numpy scalars as Python ones, tuples
        as lists, paths as strings, dict keys as strings; keys starting with ``_`` (private
        working values) are left out.
    """
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items() if not str(k).startswith('_')}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(float(value)) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, Path):
        return str(value)
    return value
