"""The trials table: one CSV row per trial, written as each trial completes (so completed trials
survive a crash) and read back, validated, by the analysis.

Columns: ``trial``, the factors in their actual units (``m`` [kg], ``Ps`` [MPa gauge], ``d`` [m]
for the paper's design), the responses ``Ts`` [s], ``OS`` [%], ``ITAE`` [m s^2], ``Fmax`` [N],
then ``ess`` [m] (final error) and ``status`` (``ok``, ``not_settled`` or ``failed: <why>``).
"""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path

import numpy as np
import pandas as pd

from pneu_experiment.metrics import RESPONSES

EXTRA_COLUMNS = ('ess', 'status')


def columns(factor_names) -> list[str]:
    """The table's columns for a design with these factors."""
    return ['trial', *factor_names, *RESPONSES, *EXTRA_COLUMNS]


def trial_status(metrics: dict) -> str:
    """``ok`` when the trial settled, else ``not_settled``."""
    return 'not_settled' if math.isnan(metrics['Ts']) else 'ok'


class TrialsWriter:
    """Appends rows to a trials CSV, flushed and fsync'ed per row."""

    def __init__(self, path, factor_names):
        self.path = Path(path)
        self.columns = columns(factor_names)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        new = not self.path.exists() or self.path.stat().st_size == 0
        self._stream = self.path.open('a', newline='')
        self._writer = csv.DictWriter(self._stream, fieldnames=self.columns)
        if new:
            self._writer.writeheader()
            self._sync()

    def done_trials(self) -> set[int]:
        """Trial numbers already in the file (a resumed experiment skips them)."""
        table = pd.read_csv(self.path)
        return set(int(t) for t in table['trial']) if 'trial' in table else set()

    def append(self, row: dict) -> None:
        """Write one trial's row now."""
        self._writer.writerow({k: _format(row.get(k, '')) for k in self.columns})
        self._sync()

    def _sync(self):
        self._stream.flush()
        os.fsync(self._stream.fileno())

    def close(self) -> None:
        self._stream.close()


def _format(value):
    if isinstance(value, (float, np.floating)):
        return '' if math.isnan(value) else repr(float(value))
    return value


class TrialsError(ValueError):
    """A trials table that cannot be analysed; the message names the file, row and column."""


def read_trials(path, factor_names, responses=RESPONSES):
    """Read and validate a trials CSV; return (usable trials, excluded trials).

    Rows whose ``status`` is present and not ``ok`` are excluded (returned separately). Row
    numbers in messages count the header as row 1, as a spreadsheet shows them.
    """
    path = Path(path)
    try:
        table = pd.read_csv(path)
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError) as error:
        raise TrialsError(f'{path}: cannot read: {error}') from None
    expected = ['trial', *factor_names, *responses]
    missing = [c for c in expected if c not in table.columns]
    if missing:
        raise TrialsError(f'{path}: missing column(s) {missing}; found {list(table.columns)} '
                          f'(expected at least {expected})')
    if 'status' in table.columns:
        status = table['status'].fillna('ok').astype(str).str.strip()
        excluded = table[status != 'ok']
        table = table[status == 'ok']
    else:
        excluded = table.iloc[0:0]
    for column in expected:
        values = pd.to_numeric(table[column], errors='coerce')
        bad = table.index[values.isna() & table[column].notna()].tolist()
        if bad:
            raise TrialsError(f'{path}: column {column!r}, row {bad[0] + 2}: '
                              f'{table[column].loc[bad[0]]!r} is not a number')
        empty = table.index[values.isna()].tolist()
        if empty:
            raise TrialsError(f'{path}: column {column!r}, row {empty[0] + 2}: empty or NaN in a '
                              "trial whose status is ok (mark it failed to exclude it)")
        table = table.assign(**{column: values})
    for factor in factor_names:
        if table[factor].nunique() < 2:
            raise TrialsError(f'{path}: factor {factor!r} has a single level '
                              f'({table[factor].iloc[0] if len(table) else "no rows"}): its '
                              'effect cannot be estimated')
    return table.reset_index(drop=True), excluded
