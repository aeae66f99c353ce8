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

from pneu_plant.model import PlantParams
from pneu_plant.resources import config_file

KINDS = ('full_factorial', 'box_behnken', 'ccd_face_centred', 'ccd_rotatable')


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
        if self.parameter not in {f.name for f in dataclasses.fields(PlantParams)}:
            raise ValueError(f'factor {self.name}: {self.parameter!r} is not a plant parameter')

    def actual(self, coded):
        """Actual level(s) [unit] for coded level(s)."""
        coded = np.asarray(coded, dtype=float)
        return np.where(coded < 0.0, self.centre + coded * (self.centre - self.low),
                        self.centre + coded * (self.high - self.centre))

    def coded(self, actual):
        """Coded level(s) for actual level(s) [unit] (inverse of ``actual``)."""
        actual = np.asarray(actual, dtype=float)
        return np.where(actual < self.centre, (actual - self.centre) / (self.centre - self.low),
                        (actual - self.centre) / (self.high - self.centre))


def read_factors(path) -> tuple[Factor, ...]:
    """Factors from a YAML file: ``factors: [{name, parameter, unit, levels: [lo, c, hi],
    to_si}]``."""
    path = Path(path)
    with path.open() as stream:
        document = yaml.safe_load(stream)
    try:
        entries = document['factors']
        factors = tuple(Factor(name=e['name'], parameter=e['parameter'], unit=e['unit'],
                               low=float(e['levels'][0]), centre=float(e['levels'][1]),
                               high=float(e['levels'][2]), to_si=float(e.get('to_si', 1.0)))
                        for e in entries)
    except (KeyError, IndexError, TypeError) as error:
        raise ValueError(f'{path}: each factor needs name, parameter, unit and levels '
                         f'[low, centre, high] ({error!r})') from None
    if len({f.name for f in factors}) != len(factors):
        raise ValueError(f'{path}: factor names must be unique')
    return factors


def paper_factors() -> tuple[Factor, ...]:
    """The paper's Table 3: load m [kg], supply pressure Ps [MPa gauge], bore d [m]."""
    return read_factors(config_path('factors.yaml'))


@dataclass(frozen=True)
class Design:
    """Runs in actual units: a DataFrame with ``trial`` and one column per factor."""

    factors: tuple[Factor, ...]
    runs: pd.DataFrame

    @classmethod
    def from_coded(cls, factors, coded: np.ndarray) -> Design:
        """A design from a coded matrix (one column per factor, in ``factors`` order)."""
        coded = np.asarray(coded, dtype=float)
        columns = {f.name: f.actual(coded[:, i]) for i, f in enumerate(factors)}
        runs = pd.DataFrame({'trial': np.arange(1, coded.shape[0] + 1), **columns})
        return cls(tuple(factors), runs)

    @classmethod
    def generate(cls, kind: str, factors=None, center_points: int = 3) -> Design:
        """A standard design by name (``KINDS``), from pyDOE3.

        ``full_factorial`` is the 3^k in the paper's Table 4 order: the first factor varies
        slowest, the last fastest. The response-surface designs get ``center_points`` centre runs.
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
        """The paper's 27-run design (Table 4)."""
        return cls.generate('full_factorial', paper_factors())

    @classmethod
    def from_csv(cls, path, factors=None) -> Design:
        """A user's design: CSV with ``trial`` (optional) and a column per factor, actual units."""
        path = Path(path)
        factors = tuple(factors or paper_factors())
        try:
            table = pd.read_csv(path)
        except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError) as error:
            raise ValueError(f'{path}: cannot read the design: {error}') from None
        missing = [f.name for f in factors if f.name not in table.columns]
        if missing:
            raise ValueError(f'{path}: missing factor column(s) {missing}; found '
                             f'{list(table.columns)}')
        runs = pd.DataFrame({'trial': table['trial'] if 'trial' in table.columns
                             else np.arange(1, len(table) + 1)})
        for f in factors:
            values = pd.to_numeric(table[f.name], errors='coerce')
            bad = values.index[values.isna()].tolist()
            if bad:
                raise ValueError(f'{path}: column {f.name!r}: rows {[b + 2 for b in bad]} are not '
                                 'numbers (row 1 is the header)')
            runs[f.name] = values.to_numpy(dtype=float)
        if runs['trial'].duplicated().any():
            raise ValueError(f'{path}: trial numbers must be unique')
        design = cls(factors, runs)
        for index in range(len(runs)):
            design.plant_params(PlantParams(), index)  # each run must be a valid plant
        return design

    def to_csv(self, path) -> None:
        """Write the design (actual units) as CSV."""
        self.runs.to_csv(path, index=False)

    def coded(self) -> pd.DataFrame:
        """The runs in coded units (piecewise linear: -1/0/+1 = low/centre/high)."""
        return pd.DataFrame({f.name: f.coded(self.runs[f.name]) for f in self.factors})

    def plant_params(self, base: PlantParams, index: int) -> PlantParams:
        """``base`` with this run's factors set (converted to SI). Invalid values raise."""
        row = self.runs.iloc[index]
        changes = {f.parameter: float(row[f.name]) * f.to_si for f in self.factors}
        try:
            return dataclasses.replace(base, **changes)
        except ValueError as error:
            raise ValueError(f'design run {int(row["trial"])}: {error}') from None


def config_path(name: str) -> Path:
    """A file of this package's ``config/``."""
    return config_file('pneu_experiment', __file__, name)
