"""Experimental designs (pyDOE3) and the factors they vary, ROS-free.

A design is a table of runs in *actual* units (the factors file gives each factor's unit, its
low/centre/high levels and the plant parameter it sets). Coded levels map -1/0/+1 to
low/centre/high (the paper's A/B/C columns), piecewise linearly, extrapolated beyond +-1 with
the outer segment's slope (a rotatable CCD's axial points). A design is a CSV file with columns
``trial`` and one per factor, so a user can write one by hand and give it to the experiment.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyDOE3
import yaml

from pneu_runtime.resources import config_file

KINDS = ('full_factorial', 'box_behnken', 'ccd_face_centred', 'ccd_rotatable')
DEFAULT_DURATION = 8.0  # [s] per trial: the slowest default trial settles well inside it
DEFAULT_SETPOINT = 0.1  # [m], the paper's step 0 -> 0.1 m


@dataclass(frozen=True)
class Factor:
    """One factor: its column ``name``, ``unit``, levels and the plant parameter it sets.

    ``to_si`` converts the factor's unit to the plant parameter's SI unit (1e6 for MPa -> Pa).
    """

    name: str
    parameter: str
    unit: str
    low: float
    centre: float
    high: float
    to_si: float = 1.0

    def __post_init__(self):
        if not self.low < self.centre < self.high:
            raise ValueError(f'factor {self.name}: levels must satisfy low < centre < high, got '
                             f'{self.low}, {self.centre}, {self.high}')

    def actual(self, coded):
        """Actual level(s) of coded level(s).

        Parameters
        ----------
        coded : float or array_like
            Coded levels (-1/0/+1 = low/centre/high; beyond +-1 the outer slope).

        Returns
        -------
        ndarray
            The levels in the factor's ``unit``.
        """
        coded = np.asarray(coded, dtype=float)
        return np.where(coded < 0.0, self.centre + coded * (self.centre - self.low),
                        self.centre + coded * (self.high - self.centre))

    def coded(self, actual):
        """Coded level(s) of actual level(s) (inverse of ``actual``).

        Parameters
        ----------
        actual : float or array_like
            Levels in the factor's ``unit``.

        Returns
        -------
        ndarray
            The coded levels.
        """
        actual = np.asarray(actual, dtype=float)
        return np.where(actual < self.centre, (actual - self.centre) / (self.centre - self.low),
                        (actual - self.centre) / (self.high - self.centre))


def read_factors(path) -> tuple[Factor, ...]:
    """Factors from a YAML file.

    Parameters
    ----------
    path : path-like
        ``factors: [{name, parameter, unit, levels: [low, centre, high], to_si}]``
        (``to_si`` optional, default 1).

    Returns
    -------
    tuple of Factor
        In the file's order.

    Raises
    ------
    ValueError
        Naming the file: not YAML, an entry incomplete, levels out of order, names repeated.
    """
    path = Path(path)
    try:
        document = yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as error:
        raise ValueError(f'{path}: not a YAML factors file: {error}') from None
    try:
        entries = document['factors']
        factors = tuple(Factor(name=e['name'], parameter=e['parameter'], unit=e['unit'],
                               low=float(e['levels'][0]), centre=float(e['levels'][1]),
                               high=float(e['levels'][2]), to_si=float(e.get('to_si', 1.0)))
                        for e in entries)
    except (KeyError, IndexError, TypeError) as error:
        raise ValueError(f'{path}: each factor needs name, parameter, unit and levels '
                         f'[low, centre, high] ({error!r})') from None
    except ValueError as error:  # a level that is not a number, or levels out of order
        raise ValueError(f'{path}: {error}') from None
    if len({f.name for f in factors}) != len(factors):
        raise ValueError(f'{path}: factor names must be unique')
    return factors


def paper_factors() -> tuple[Factor, ...]:
    """The paper's Table 3 factors.

    Returns
    -------
    tuple of Factor
        Load ``m`` [kg], supply pressure ``Ps`` [MPa gauge], bore ``d`` [m].
    """
    return read_factors(config_path('factors.yaml'))


@dataclass(frozen=True)
class Design:
    """Runs in actual units: a DataFrame with ``trial`` and one column per factor."""

    factors: tuple[Factor, ...]
    runs: pd.DataFrame

    @classmethod
    def from_coded(cls, factors, coded: np.ndarray) -> Design:
        """A design from a coded matrix.

        Parameters
        ----------
        factors : sequence of Factor
            The factors, in the matrix's column order.
        coded : array_like
            One row per run, one column per factor, coded levels.

        Returns
        -------
        Design
            Trials numbered from 1 in row order.
        """
        coded = np.asarray(coded, dtype=float)
        columns = {f.name: f.actual(coded[:, i]) for i, f in enumerate(factors)}
        runs = pd.DataFrame({'trial': np.arange(1, coded.shape[0] + 1), **columns})
        return cls(tuple(factors), runs)

    @classmethod
    def generate(cls, kind: str, factors=None, center_points: int = 3) -> Design:
        """A standard design by name, from pyDOE3.

        ``full_factorial`` is the 3^k in the paper's Table 4 order: the first factor varies
        slowest, the last fastest.

        Parameters
        ----------
        kind : str
            One of ``KINDS``.
        factors : sequence of Factor, optional
            Default: the paper's.
        center_points : int, optional
            Centre runs of the response-surface designs.

        Returns
        -------
        Design

        Raises
        ------
        ValueError
            For an unknown kind, naming the kinds.
        """
        factors = tuple(factors or paper_factors())
        k = len(factors)
        if kind == 'full_factorial':
            # fullfact varies its first column fastest; reversed, the first factor is slowest.
            coded = pyDOE3.fullfact([3] * k)[:, ::-1] - 1.0
        elif kind == 'box_behnken':
            coded = pyDOE3.bbdesign(k, center=center_points)
        elif kind == 'ccd_face_centred':
            coded = pyDOE3.ccdesign(k, center=(0, center_points), face='ccf')
        elif kind == 'ccd_rotatable':
            coded = pyDOE3.ccdesign(k, center=(0, center_points), alpha='rotatable', face='ccc')
        else:
            raise ValueError(f'unknown design kind {kind!r}; choose one of {list(KINDS)}')
        return cls.from_coded(factors, coded)

    @classmethod
    def paper_full_factorial(cls) -> Design:
        """The paper's design.

        Returns
        -------
        Design
            The 27 runs of Table 4, in its order.
        """
        return cls.generate('full_factorial', paper_factors())

    @classmethod
    def from_csv(cls, path, factors=None) -> Design:
        """A user's design from a CSV file.

        Parameters
        ----------
        path : path-like
            Columns ``trial`` (optional; whole numbers >= 1, each once) and one per factor in
            *actual units* (``m`` [kg], ``Ps`` [MPa], ``d`` [m] for the paper's factors), not
            level codes.
        factors : sequence of Factor, optional
            Default: the paper's.

        Returns
        -------
        Design

        Raises
        ------
        ValueError
            Naming the file, row and column.
        """
        path = Path(path)
        factors = tuple(factors or paper_factors())
        units = ', '.join(f'{f.name} [{f.unit}]' for f in factors)
        try:
            table = pd.read_csv(path, dtype=str)
        except UnicodeDecodeError as error:
            raise ValueError(f'{path}: not a text CSV design ({error.reason} at byte '
                             f'{error.start})') from None
        except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError) as error:
            raise ValueError(f'{path}: cannot read the design: {error}') from None
        missing = [f.name for f in factors if f.name not in table.columns]
        if missing:
            raise ValueError(f'{path}: missing factor column(s) {missing}; found '
                             f'{list(table.columns)} (a design gives each factor in actual units: '
                             f'{units})')
        if table.empty:
            raise ValueError(f'{path}: the design has no runs')
        runs = pd.DataFrame({'trial': _trial_numbers(path, table['trial'])
                             if 'trial' in table.columns else np.arange(1, len(table) + 1)})
        for f in factors:
            values = pd.to_numeric(table[f.name], errors='coerce')
            bad = values.index[~np.isfinite(values)].tolist()
            if bad:
                raise ValueError(f'{path}: column {f.name!r}: rows {[b + 2 for b in bad]} are not '
                                 f'finite numbers (row 1 is the header; actual units: {f.unit})')
            runs[f.name] = values.to_numpy(dtype=float)
        coded_looking = all(set(runs[f.name]) <= {-1.0, 0.0, 1.0} for f in factors)
        if coded_looking and not all(f.low <= v <= f.high for f in factors for v in runs[f.name]):
            raise ValueError(f'{path}: every factor value is -1, 0 or 1, which looks like level '
                             f'codes; a design file gives actual units ({units})')
        return cls(factors, runs)

    def to_csv(self, path) -> None:
        """Write the design as CSV (``trial`` and the factors in actual units).

        Parameters
        ----------
        path : path-like
            The file written.
        """
        self.runs.to_csv(path, index=False)

    def coded(self) -> pd.DataFrame:
        """The runs in coded units.

        Returns
        -------
        DataFrame
            One column per factor (piecewise linear: -1/0/+1 = low/centre/high).
        """
        return pd.DataFrame({f.name: f.coded(self.runs[f.name]) for f in self.factors})

    def levels(self) -> dict:
        """The levels of each factor.

        Returns
        -------
        dict of str to list of float
            Factor name -> the distinct values the runs give it [actual units], ascending.
        """
        return {f.name: sorted(set(self.runs[f.name].tolist())) for f in self.factors}

    def factor_values(self, index: int) -> dict:
        """One run's factors.

        Parameters
        ----------
        index : int
            The run's row (0-based), not its trial number.

        Returns
        -------
        dict of str to float
            Factor name -> value [actual units].
        """
        row = self.runs.iloc[index]
        return {f.name: float(row[f.name]) for f in self.factors}

    def plant_params(self, base, index: int):
        """A plant parameter set with one run's factors set. Only the emulator needs this: a
        physical rig gets its factors from the operator.

        Parameters
        ----------
        base : PlantParams
            The ``pneu_plant`` parameter set the run changes.
        index : int
            The run's row (0-based).

        Returns
        -------
        PlantParams
            ``base`` with each factor's parameter set to its value converted to SI (``to_si``).

        Raises
        ------
        ValueError
            A factor that is not a plant parameter, or a value the plant refuses (naming the
            run).
        """
        row = self.runs.iloc[index]
        changes = {f.parameter: float(row[f.name]) * f.to_si for f in self.factors}
        unknown = sorted(set(changes) - {f.name for f in dataclasses.fields(base)})
        if unknown:
            raise ValueError(f'factors set {unknown}, which are not plant parameters')
        try:
            return dataclasses.replace(base, **changes)
        except ValueError as error:
            raise ValueError(f'design run {int(row["trial"])}: {error}') from None

    def all_plant_params(self, base) -> list:
        """``plant_params`` for every run, so a bad run is found before the first trial.

        Parameters
        ----------
        base : PlantParams
            The parameter set the runs change.

        Returns
        -------
        list of PlantParams
            In run order.
        """
        return [self.plant_params(base, index) for index in range(len(self.runs))]


def _trial_numbers(path, column: pd.Series) -> np.ndarray:
    """The design's trial numbers: whole numbers >= 1, each once (a trial 1.5 is an error, not
    trial 1)."""
    values = pd.to_numeric(column, errors='coerce')
    for index, value in values.items():
        if not (np.isfinite(value) and value == int(value) and value >= 1):
            raise ValueError(f"{path}: column 'trial', row {index + 2}: {column[index]!r} is not "
                             'a whole number >= 1')
    duplicated = values[values.duplicated(keep=False)]
    if len(duplicated):
        rows = [i + 2 for i in duplicated.index[duplicated == duplicated.iloc[0]]]
        raise ValueError(f'{path}: trial {int(duplicated.iloc[0])} appears in rows {rows}: trial '
                         'numbers must be unique')
    return values.to_numpy(dtype=int)


def load_design(spec: str, factors=None) -> Design:
    """A design from a kind name or a CSV file.

    Parameters
    ----------
    spec : str
        One of ``KINDS``, else the path of a CSV design (``Design.from_csv``).
    factors : sequence of Factor, optional
        Default: the paper's.

    Returns
    -------
    Design
    """
    if spec in KINDS:
        return Design.generate(spec, factors)
    return Design.from_csv(spec, factors)


def config_path(name: str) -> Path:
    """A file of this package's ``config/``.

    Parameters
    ----------
    name : str
        The file's name (``paper_table4.csv``, ``factors.yaml``, ``goals.yaml``).

    Returns
    -------
    Path
        Where the installed package (or the source tree) holds it.
    """
    return config_file('pneu_analysis', __file__, name)
