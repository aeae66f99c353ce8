"""The sweep spec: what is uncertain, how it is drawn, and on which design (docs/sweep.md).

A spec is a YAML mapping; every number is in the SI unit of the parameter's ``ParameterSpec``::

    design: full_factorial        # a design kind or a CSV of runs (relative to the spec file)
    setpoint: 0.1                 # [m]
    duration: 8.0                 # [s] per trial
    samples: 2000                 # random: rows; sobol: the base N (a power of 2); grid: none
    seed: 2026
    method: random                # or sobol (Saltelli's sample, Sobol indices), or grid
    plant_params: base.yaml       # optional, the base plant (default: the rig default)
    fis: controller.fis           # optional, the controller's FIS (default: the rig's)
    parameters:
      coulomb_friction: {distribution: log_uniform, low: 2.0, high: 12.0}
      sonic_conductance: {distribution: normal, mean: 1.46e-8, std: 0.3e-8}
      initial_state: {distribution: choice, choices: [vented, retracted]}
      error_gain: {distribution: uniform, low: 40.0, high: 100.0}

Every draw is a point u of the unit cube mapped through each parameter's inverse CDF: with
``random`` u comes from a generator seeded with (seed, sample index) alone, with ``sobol`` it is
row index of SALib's Saltelli sample of that seed, with ``grid`` (every parameter a choice) it
is the centre of the index-th combination's cell, the first parameter varying slowest. A
sample's values therefore never depend on the chunking or the number of workers.
"""

from __future__ import annotations

import dataclasses
import difflib
import itertools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from scipy.stats import truncnorm

from pneu_analysis.design import DEFAULT_DURATION, DEFAULT_SETPOINT, KINDS
from pneu_plant.params import PARAMETER_SPECS, ParameterSpec

# The controller's scaling gains (pneu_fuzzy_controller.fuzzy_pd.check_gain's range).
GAIN_SPECS = {
    'error_gain': ParameterSpec('Ke: FIS input e = Ke (setpoint - x)', '1/m', 0.0, 1.0e6),
    'derivative_gain': ParameterSpec('Kde: FIS input De = Kde d(setpoint - x)/dt', 's/m',
                                     0.0, 1.0e6),
}
SPECS = {**PARAMETER_SPECS, **GAIN_SPECS}
# Set per trial by the paper's design: a sweep cannot make them uncertain.
DESIGN_PARAMETERS = ('load_mass', 'supply_pressure', 'bore')
DISTRIBUTIONS = {'uniform': ('low', 'high'), 'log_uniform': ('low', 'high'),
                 'normal': ('mean', 'std'), 'choice': ('choices',)}
METHODS = ('random', 'sobol', 'grid')
TOP_KEYS = ('design', 'setpoint', 'duration', 'samples', 'seed', 'method', 'plant_params',
            'fis', 'parameters')


class SpecError(ValueError):
    """A spec that cannot be run; the message is one line naming the key."""


@dataclass(frozen=True)
class Uncertain:
    """One uncertain parameter: its ``distribution`` and that distribution's ``args``
    (low, high), (mean, std) or the choices; normal draws are truncated to [low, high] of the
    parameter's range."""

    name: str
    distribution: str
    args: tuple
    low: float
    high: float

    def value(self, u: float):
        """The parameter value at the unit-cube coordinate ``u`` (the inverse CDF).

        Parameters
        ----------
        u : float
            The coordinate, in [0, 1) [1].

        Returns
        -------
        float or object
            The value [the parameter's SI unit], or one of the choices.
        """
        if self.distribution == 'choice':
            return self.args[min(int(u * len(self.args)), len(self.args) - 1)]
        if self.distribution == 'uniform':
            low, high = self.args
            return float(low + u * (high - low))
        if self.distribution == 'log_uniform':
            low, high = self.args
            return float(math.exp(math.log(low) + u * (math.log(high) - math.log(low))))
        mean, std = self.args
        return float(truncnorm.ppf(u, (self.low - mean) / std, (self.high - mean) / std,
                                   loc=mean, scale=std))


@dataclass(frozen=True)
class Spec:
    """A checked sweep spec (see the module docstring); paths are absolute."""

    design: str
    setpoint: float
    duration: float
    samples: int  # random: rows; sobol: the base N; grid: the combinations
    seed: int
    method: str
    plant_params: str | None
    fis: str | None
    parameters: tuple[Uncertain, ...]

    @property
    def rows(self) -> int:
        """Samples in the dataset: ``samples``, or N (k + 2) for a Saltelli sample of k."""
        return self.samples * (len(self.parameters) + 2) if self.method == 'sobol' \
            else self.samples

    def canonical(self) -> dict:
        """The spec as plain data (what ``spec.json`` of a sweep folder holds).

        Returns
        -------
        dict
            The fields (``setpoint`` [m], ``duration`` [s], ...) with ``parameters`` as a tuple
            of dicts (``name``, ``distribution``, ``args``, ``low``, ``high`` [SI]).
        """
        return dataclasses.asdict(self)

    def salib_problem(self) -> dict:
        """SALib's problem on the unit cube, one variable per uncertain parameter.

        Returns
        -------
        dict
            ``num_vars``, ``names`` (an array of the parameters' names) and ``bounds`` ([0, 1]
            [1] for each).
        """
        # names as an array: SALib 1.5 hands them to pd.unique, which pandas 3 refuses a list.
        return {'num_vars': len(self.parameters),
                'names': np.array([p.name for p in self.parameters]),
                'bounds': [[0.0, 1.0]] * len(self.parameters)}

    def unit_draws(self) -> np.ndarray:
        """The unit-cube points of every sample.

        Returns
        -------
        ndarray
            Shape (rows, k), k the uncertain parameters, each coordinate in [0, 1) [1]:
            Saltelli's sample for ``sobol``, every combination of the choices for ``grid``,
            else one seeded generator per sample.
        """
        k = len(self.parameters)
        if self.method == 'grid':
            return np.array([[(j + 0.5) / len(p.args) for j, p in zip(combination,
                                                                      self.parameters,
                                                                      strict=True)]
                             for combination in itertools.product(
                                 *(range(len(p.args)) for p in self.parameters))])
        if self.method == 'sobol':
            from SALib.sample import sobol  # late: only a Sobol study needs SALib's sampler

            return sobol.sample(self.salib_problem(), self.samples, calc_second_order=False,
                                seed=self.seed)
        return np.array([np.random.default_rng([self.seed, i]).random(k)
                         for i in range(self.samples)]).reshape(self.samples, k)

    def values(self, unit_row) -> dict:
        """The values of one sample's unit-cube point.

        Parameters
        ----------
        unit_row : sequence of float
            One coordinate in [0, 1) [1] per uncertain parameter.

        Returns
        -------
        dict
            {parameter: value [SI]} (``Uncertain.value``).
        """
        return {p.name: p.value(float(u)) for p, u in zip(self.parameters, unit_row,
                                                           strict=True)}


def _fail(key: str, message: str):
    raise SpecError(f'{key}: {message}')


def _suggest(word: str, options) -> str:
    close = difflib.get_close_matches(word, list(options), n=1)
    return f'; did you mean {close[0]}?' if close else ''


def _number(key, value, low=-math.inf, high=math.inf, integer=False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        _fail(key, f'{value!r} is not a finite number')
    if integer and value != int(value):
        _fail(key, f'{value!r} is not a whole number')
    if not low <= value <= high:
        _fail(key, f'{value!r} is outside [{low:g}, {high:g}]')
    return int(value) if integer else float(value)


def _uncertain(name: str, entry) -> Uncertain:
    key = f'parameters.{name}'
    if name in DESIGN_PARAMETERS:
        _fail(key, 'is set by the design\'s factors in every trial; it cannot be swept')
    if name not in SPECS:
        _fail(key, 'is not a plant parameter or controller gain' + _suggest(name, SPECS))
    spec = SPECS[name]
    if not isinstance(entry, dict) or 'distribution' not in entry:
        _fail(key, f'needs a mapping with distribution (one of {list(DISTRIBUTIONS)})')
    kind = entry['distribution']
    if kind not in DISTRIBUTIONS:
        _fail(f'{key}.distribution', f'{kind!r} is not one of {list(DISTRIBUTIONS)}'
              + _suggest(str(kind), DISTRIBUTIONS))
    extra = sorted(set(entry) - {'distribution', *DISTRIBUTIONS[kind]})
    missing = [k for k in DISTRIBUTIONS[kind] if k not in entry]
    if extra or missing:
        _fail(key, f'a {kind} distribution takes {list(DISTRIBUTIONS[kind])}'
              + (f'; unknown {extra}' if extra else '') + (f'; missing {missing}' if missing
                                                          else ''))
    if kind == 'choice':
        return Uncertain(name, kind, _choices(key, entry['choices'], spec), spec.low, spec.high)
    if spec.choices or spec.integer:
        _fail(f'{key}.distribution', f'{name} takes {"one of " if spec.choices else "whole "}'
              f'{list(spec.choices) if spec.choices else "numbers"}: use a choice')
    first, second = (_number(f'{key}.{k}', entry[k], spec.low, spec.high)
                     if k != 'std' else _number(f'{key}.std', entry[k], 0.0)
                     for k in DISTRIBUTIONS[kind])
    if kind == 'normal' and second <= 0.0:
        _fail(f'{key}.std', f'{second!r} must be > 0 {spec.unit}')
    if kind != 'normal' and not first < second:
        _fail(f'{key}.high', f'{second!r} must be above low = {first!r} {spec.unit}')
    if kind == 'log_uniform' and first <= 0.0:
        _fail(f'{key}.low', f'{first!r} must be > 0 {spec.unit} for a log-uniform draw')
    return Uncertain(name, kind, (first, second), spec.low, spec.high)


def _choices(key, choices, spec: ParameterSpec) -> tuple:
    if not isinstance(choices, list) or not choices:
        _fail(f'{key}.choices', f'{choices!r} is not a non-empty list')
    if spec.choices:
        bad = [c for c in choices if c not in spec.choices]
        if bad:
            _fail(f'{key}.choices', f'{bad[0]!r} is not one of {list(spec.choices)}')
        return tuple(choices)
    return tuple(_number(f'{key}.choices', c, spec.low, spec.high, spec.integer)
                 for c in choices)


def _path(key, value, folder: Path) -> str | None:
    if value is None:
        return None
    path = folder / str(value)
    if not path.is_file():
        _fail(key, f'{path} is not a file')
    return str(path.resolve())


def parse(document, folder: Path) -> Spec:
    """Check a loaded spec document.

    Parameters
    ----------
    document : object
        The YAML document (see the module docstring).
    folder : pathlib.Path
        Where relative paths (``design`` CSV, ``plant_params``, ``fis``) are taken from.

    Returns
    -------
    Spec
        The checked spec, paths absolute.

    Raises
    ------
    SpecError
        One line naming the key, the value and what is allowed (a suggestion for a misspelt
        name).
    """
    if not isinstance(document, dict):
        _fail('spec', 'is not a YAML mapping')
    for key in document:
        if key not in TOP_KEYS:
            _fail(str(key), f'is not a spec key (one of {list(TOP_KEYS)})'
                  + _suggest(str(key), TOP_KEYS))
    parameters = document.get('parameters')
    if not isinstance(parameters, dict) or not parameters:
        _fail('parameters', 'needs at least one uncertain parameter')
    parameters = tuple(_uncertain(str(n), e) for n, e in parameters.items())
    method = document.get('method', 'random')
    if method not in METHODS:
        _fail('method', f'{method!r} is not one of {list(METHODS)}' + _suggest(str(method),
                                                                                METHODS))
    samples = _samples(document.get('samples'), method, parameters)
    design = str(document.get('design', 'full_factorial'))
    if design not in KINDS:
        design = _path('design', design, folder)
    return Spec(design=design,
                setpoint=_number('setpoint', document.get('setpoint', DEFAULT_SETPOINT), 0.0),
                duration=_number('duration', document.get('duration', DEFAULT_DURATION),
                                 0.002, 3600.0),
                samples=samples,
                seed=_number('seed', document.get('seed', 0), 0, 2 ** 32 - 1, integer=True),
                method=method,
                plant_params=_path('plant_params', document.get('plant_params'), folder),
                fis=_path('fis', document.get('fis'), folder),
                parameters=parameters)


def _samples(value, method: str, parameters) -> int:
    if method != 'grid':
        samples = _number('samples', value, 1, 1.0e8, integer=True)
        if method == 'sobol' and samples & (samples - 1):
            _fail('samples', f'{samples} is not a power of 2, as a Sobol sequence needs')
        return samples
    for parameter in parameters:
        if parameter.distribution != 'choice':
            _fail(f'parameters.{parameter.name}.distribution',
                  f'{parameter.distribution!r}: a grid takes choices only')
    combinations = math.prod(len(p.args) for p in parameters)
    if value is not None:
        _fail('samples', f'{value!r}: a grid runs every combination ({combinations}); '
              'leave samples out')
    return combinations


def load(path) -> Spec:
    """The checked spec of a YAML file (``parse``).

    Parameters
    ----------
    path : path-like
        The spec's YAML file; relative paths in it are taken from its folder.

    Returns
    -------
    Spec
        The checked spec, paths absolute.

    Raises
    ------
    SpecError
        A file that cannot be read or a spec that cannot be run, naming the file and key.
    """
    path = Path(path)
    try:
        document = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as error:
        raise SpecError(f'{path}: cannot read the spec: {str(error).splitlines()[0]}') from None
    try:
        return parse(document, path.parent)
    except SpecError as error:
        raise SpecError(f'{path}: {error}') from None
