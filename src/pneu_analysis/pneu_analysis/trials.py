"""The trials table: one CSV row per trial, written as each trial completes (so completed trials
survive a crash) and read back, validated, by the analysis.

Columns: ``trial``, the factors in their actual units (``m`` [kg], ``Ps`` [MPa gauge], ``d`` [m]
for the paper's design), the responses ``Ts`` [s], ``OS`` [%], ``ITAE`` [m s^2], ``Fmax`` [N],
``ess`` [m] (final error), the loop quality of a trial on the node graph (``LOOP_QUALITY``, empty
where nobody measured it, e.g. the batch path) and ``status`` (``ok``, ``not_settled`` or
``failed: <why>``).

Bad tables: a table that is malformed (unreadable, a column missing, a cell that is not a finite
number, a trial number twice, a factor level the design does not have, a response that cannot
happen) is an error naming the file, the row and the column. A trial the rig itself marked (status
not ``ok``) is not an error: it is excluded from the analysis and reported.
"""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path

import numpy as np
import pandas as pd

from pneu_analysis.metrics import RESPONSES, UNITS, impossible

# The loop quality of one trial (issue #13): fraction of states answered by a command [1], loop
# latency median and 99th percentile [s], state rate [Hz], longest interval between consecutive
# states [s], intervals longer than 1.5 nominal periods, samples missing from the state stream,
# watchdog trips. Recorded for the report; the analysis does not model them.
LOOP_QUALITY = ('answered', 'latency_p50', 'latency_p99', 'state_rate', 'max_gap', 'gaps',
                'skipped_ticks', 'watchdog_trips')
EXTRA_COLUMNS = ('ess', *LOOP_QUALITY, 'status')
# Allowed values of the optional numeric columns: (low, high, whole number).
OPTIONAL_RANGES = {'ess': (0.0, math.inf, False), 'answered': (0.0, 1.0, False),
                   'latency_p50': (0.0, math.inf, False), 'latency_p99': (0.0, math.inf, False),
                   'state_rate': (0.0, math.inf, False), 'max_gap': (0.0, math.inf, False),
                   'gaps': (0, math.inf, True), 'skipped_ticks': (0, math.inf, True),
                   'watchdog_trips': (0, math.inf, True)}
# Statuses of a finished trial; any other (``failed: ...``) is run again on resume.
FINISHED = ('ok', 'not_settled')
# Factor values match a design level to this relative tolerance: the CSV round trip of a float
# (repr) is exact, and 1e-6 still admits a level typed to 7 digits while staying far below the
# spacing of any two levels of a design.
LEVEL_TOLERANCE = 1e-6


def columns(factor_names) -> list[str]:
    """The table's columns for a design with these factors.

    Parameters
    ----------
    factor_names : sequence of str
        The design's factors.

    Returns
    -------
    list of str
        ``trial``, the factors, ``RESPONSES``, then ``EXTRA_COLUMNS``.
    """
    return ['trial', *factor_names, *RESPONSES, *EXTRA_COLUMNS]


def trial_status(metrics: dict) -> str:
    """A finished trial's status from its metrics.

    Parameters
    ----------
    metrics : dict
        ``metrics.step_metrics``'s result.

    Returns
    -------
    str
        ``ok`` when the trial settled (Ts is a number), else ``not_settled``.
    """
    return 'not_settled' if math.isnan(metrics['Ts']) else 'ok'


class TrialsError(ValueError):
    """A trials table that cannot be analysed; the message names the file, row and column."""


class TrialsWriter:
    """Appends rows to a trials CSV, flushed and fsync'ed per row.

    An existing file is kept: a table written before the loop-quality columns existed gets them
    (empty) in one atomic rewrite, and an unfinished last line (a crash while writing it) is
    dropped, so the next row starts on a line of its own. A file with other columns (another
    design) is refused.

    Parameters
    ----------
    path : path-like
        The trials CSV (created with its header if missing).
    factor_names : sequence of str
        The design's factors (the columns are ``columns(factor_names)``).
    """

    def __init__(self, path, factor_names):
        self.path = Path(path)
        self.columns = columns(factor_names)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._stream = None
        if self.path.exists() and self.path.stat().st_size > 0:
            header, rows, complete = self._read()
            if header != self.columns or not complete:
                self._rewrite(rows)
        else:
            self._rewrite([])
        self._open()

    def _read(self) -> tuple[list[str], list[dict], bool]:
        """(header, rows, whether the file ends with a whole line)."""
        try:
            with self.path.open(newline='') as stream:  # read_text takes newline= from 3.13
                text = stream.read()
        except UnicodeDecodeError as error:
            raise TrialsError(f'{self.path}: not a text CSV file ({error.reason} at byte '
                              f'{error.start})') from None
        complete = text.endswith('\n')
        if not complete:  # the last row was being written when the run stopped
            text = text[:text.rfind('\n') + 1]
        lines = list(csv.reader(text.splitlines()))
        if not lines:
            return [], [], complete
        header = lines[0]
        unknown = [c for c in header if c not in self.columns]
        absent = [c for c in self.columns if c not in header and c not in LOOP_QUALITY]
        if unknown or absent:
            raise TrialsError(f'{self.path}: columns {header} are not those of this design '
                              f'({self.columns}): it belongs to another experiment; give '
                              'another results folder')
        rows = [dict(zip(header, line, strict=False)) for line in lines[1:] if line]
        return header, rows, complete

    def _rewrite(self, rows) -> None:
        """Replace the file atomically by the header and ``rows`` (tmp, fsync, os.replace)."""
        if self._stream is not None:
            self._stream.close()
            self._stream = None
        partial = self.path.with_name(f'.{self.path.name}.tmp')
        try:
            with partial.open('w', newline='') as stream:
                writer = csv.DictWriter(stream, fieldnames=self.columns, restval='')
                writer.writeheader()
                writer.writerows(rows)
                stream.flush()
                os.fsync(stream.fileno())
            os.replace(partial, self.path)
        finally:
            partial.unlink(missing_ok=True)
        directory = os.open(self.path.parent, os.O_RDONLY)
        try:  # the rename itself must reach the disk too
            os.fsync(directory)
        finally:
            os.close(directory)

    def _open(self) -> None:
        self._stream = self.path.open('a', newline='')
        self._writer = csv.DictWriter(self._stream, fieldnames=self.columns)

    def done_trials(self) -> set[int]:
        """The trials finished: a resumed experiment skips them and runs a failed one again.

        Returns
        -------
        set of int
            The trial numbers whose status is ``ok`` or ``not_settled``.
        """
        _, rows, _ = self._read()
        return {_trial_number(self.path, row, index)
                for index, row in enumerate(rows) if row.get('status', '').strip() in FINISHED}

    def drop_failed(self) -> list[int]:
        """Remove the rows of unfinished trials in one atomic rewrite, before a resumed run
        appends their new rows.

        Returns
        -------
        list of int
            The trial numbers removed (status not ``ok``/``not_settled``).
        """
        _, rows, _ = self._read()
        kept = [row for row in rows if row.get('status', '').strip() in FINISHED]
        dropped = [_trial_number(self.path, row, index) for index, row in enumerate(rows)
                   if row.get('status', '').strip() not in FINISHED]
        if dropped:
            self._rewrite(kept)
            self._open()
        return dropped

    def append(self, row: dict) -> None:
        """Write one trial's row now (flushed and fsync'ed).

        Parameters
        ----------
        row : dict
            Column -> value; a missing column is empty, a NaN float is written empty.
        """
        self._writer.writerow({k: _format(row.get(k, '')) for k in self.columns})
        self._sync()

    def _sync(self):
        self._stream.flush()
        os.fsync(self._stream.fileno())

    def close(self) -> None:
        """Close the file (every row is already on disk)."""
        self._stream.close()


def _trial_number(path, row: dict, index: int) -> int:
    value = row.get('trial')
    text = '' if value is None or pd.isna(value) else str(value).strip()
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value == int(value)):
        raise TrialsError(f'{path}: column \'trial\', row {index + 2}: {text!r} is not a whole '
                          'number')
    return int(value)


def _format(value):
    if isinstance(value, (float, np.floating)):
        return '' if math.isnan(value) else repr(float(value))
    return value


def read_trials(path, factor_names, responses=RESPONSES, levels=None):
    """Read and validate a trials CSV; return (usable trials, excluded trials).

    Parameters
    ----------
    path : path-like
        The CSV file.
    factor_names : sequence of str
        The factor columns (actual units).
    responses : sequence of str
        The response columns that must be present.
    levels : dict, optional
        Factor name -> the values the design gives it; a usable trial with another value is an
        error. None: not checked.

    Returns
    -------
    (DataFrame, DataFrame)
        The usable trials (status ``ok`` or no status column), numbers as floats and ``trial``
        as int; and the excluded ones (status not ``ok``) as read.

    Raises
    ------
    TrialsError
        A malformed table (see the module docstring). Row numbers count the header as row 1, as
        a spreadsheet shows them.
    """
    path = Path(path)
    table = _read_csv(path)
    expected = ['trial', *factor_names, *responses]
    missing = [c for c in expected if c not in table.columns]
    if missing:
        raise TrialsError(f'{path}: missing column(s) {missing}; found {list(table.columns)} '
                          f'(expected at least {expected})')
    table = table.assign(trial=[_trial_number(path, {'trial': value}, index)
                                for index, value in table['trial'].items()])
    _check_unique(path, table)
    status = (table['status'].fillna('ok').str.strip() if 'status' in table.columns
              else pd.Series('ok', index=table.index))
    excluded = table[status != 'ok']
    table = table[status == 'ok']
    if table.empty:
        raise TrialsError(f'{path}: no trial with status ok to analyse'
                          + (f' ({len(excluded)} excluded)' if len(excluded) else ''))
    table = _required_numbers(path, table, expected[1:], responses)
    for column in [c for c in OPTIONAL_RANGES if c in table.columns]:
        table = table.assign(**{column: _optional(path, table, column)})
    if levels is not None:
        _check_levels(path, table, levels)
    return table.reset_index(drop=True), excluded.reset_index(drop=True)


def _read_csv(path: Path) -> pd.DataFrame:
    """The CSV's cells as text, blank lines dropped (the index keeps the file's line numbers)."""
    try:
        table = pd.read_csv(path, dtype=str, skip_blank_lines=False, skipinitialspace=True)
    except UnicodeDecodeError as error:
        raise TrialsError(f'{path}: not a text CSV file ({error.reason} at byte '
                          f'{error.start})') from None
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError) as error:
        raise TrialsError(f'{path}: cannot read: {error}') from None
    return table.dropna(how='all')


def _required_numbers(path: Path, table: pd.DataFrame, required, responses) -> pd.DataFrame:
    """``table`` with the ``required`` columns as floats: each cell a finite number, each
    response one that can happen."""
    for column in required:
        values = _numbers(path, table, column)
        empty = values.index[values.isna()]
        if len(empty):
            raise TrialsError(f'{path}: column {column!r}, row {empty[0] + 2}: empty or NaN in a '
                              "trial whose status is ok (mark it failed to exclude it)")
        table = table.assign(**{column: values})
    for response in responses:
        for index, value in table[response].items():
            reason = impossible(response, value)
            if reason:
                raise TrialsError(f'{path}: column {response!r}, row {index + 2}: {reason}')
    return table


def _numbers(path, table, column) -> pd.Series:
    """The column as floats; a cell that is not a finite number is an error (empty is NaN)."""
    values = pd.to_numeric(table[column], errors='coerce')
    bad = values.index[values.isna() & table[column].notna()]
    if len(bad):
        raise TrialsError(f'{path}: column {column!r}, row {bad[0] + 2}: '
                          f'{table[column].loc[bad[0]]!r} is not a number')
    infinite = values.index[np.isinf(values)]
    if len(infinite):
        raise TrialsError(f'{path}: column {column!r}, row {infinite[0] + 2}: '
                          f'{table[column].loc[infinite[0]]!r} is not a finite number')
    return values


def _optional(path, table, column) -> pd.Series:
    """An optional column (may be empty) within its range."""
    values = _numbers(path, table, column)
    low, high, whole = OPTIONAL_RANGES[column]
    unit = UNITS.get(column, '')
    for index, value in values.dropna().items():
        if not low <= value <= high or (whole and value != int(value)):
            allowed = (f'a whole number >= {low:g}' if whole else
                       f'in [{low:g}, {high:g}]' if math.isfinite(high) else f'>= {low:g}')
            raise TrialsError(f'{path}: column {column!r}, row {index + 2}: {value:g}'
                              f'{"" if unit == "1" else " " + unit} must be {allowed}')
    return values


def _check_unique(path, table) -> None:
    """Each trial once: a trial twice is an error, worded by whether the rows agree."""
    repeated = table[table['trial'].duplicated(keep=False)]
    if repeated.empty:
        return
    trial = int(repeated['trial'].iloc[0])
    rows = repeated[repeated['trial'] == trial]
    numbers = [int(i) + 2 for i in rows.index]
    first, second = rows.iloc[0], rows.iloc[1]
    differ = [c for c in table.columns if c != 'trial' and not _same(first[c], second[c])]
    if not differ:
        raise TrialsError(f'{path}: trial {trial} appears in rows {numbers} (identical rows): a '
                          'table holds each trial once')
    column = differ[0]
    raise TrialsError(f'{path}: trial {trial} appears in rows {numbers} with conflicting values: '
                      f'column {column!r} is {first[column]!r} in row {numbers[0]} and '
                      f'{second[column]!r} in row {numbers[1]}')


def _same(a, b) -> bool:
    if pd.isna(a) and pd.isna(b):
        return True
    try:
        return float(a) == float(b)
    except (TypeError, ValueError):
        return str(a).strip() == str(b).strip()


def level_problem(factor: str, value: float, allowed) -> str | None:
    """Why a factor value is not one of the design's levels.

    Parameters
    ----------
    factor : str
        The factor, for the message.
    value : float
        Its value [actual units].
    allowed : sequence of float
        The design's levels of it [actual units].

    Returns
    -------
    str or None
        The reason, naming the levels; None when ``value`` is one of them within
        ``LEVEL_TOLERANCE``.
    """
    allowed = np.sort(np.unique(np.asarray(allowed, dtype=float)))
    if np.any(np.isclose(value, allowed, rtol=LEVEL_TOLERANCE, atol=0.0)):
        return None
    return (f'{value:g} is not one of the design\'s levels of {factor} '
            f'({", ".join(f"{v:g}" for v in allowed)}; actual units)')


def _check_levels(path, table, levels) -> None:
    for factor, allowed in levels.items():
        for index, value in table[factor].items():
            problem = level_problem(factor, value, allowed)
            if problem:
                raise TrialsError(f'{path}: column {factor!r}, row {index + 2}: {problem}')
