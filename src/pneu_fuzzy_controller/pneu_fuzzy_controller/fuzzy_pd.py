"""The paper's fuzzy PD position controller (Sect. 2.3, Table 1), ROS-free.

Inference is a zero-order Sugeno system evaluated as MATLAB's Fuzzy Logic Toolbox does:
firing strength w_r = AND (min) of the rule's input memberships, output = sum(w_r z_r) / sum(w_r)
(``wtaver``; IEC 61131-7 COGS, the "centroid" of singletons). Inputs are saturated to their
ranges first, so the outer (shoulder) terms always cover them and some rule always fires.

PD structure (all units SI outside the FIS):

* e = ``error_gain`` [1/m] * (setpoint - position) [m], the FIS's input 1 on [-5, 5];
* De = ``derivative_gain`` [s/m] * d(setpoint - position)/dt [m/s], the FIS's input 2 on [-1, 1].
  The paper's per-sample change De(k) = e(k) - e(k-1) is the same thing with
  derivative_gain = T * error_gain at the sample period T; dividing by the measured dt keeps the
  gain meaningful when samples are late or early.

The ``.fis`` file is the single source of truth for the fuzzy system (terms, constants, rules);
the two gains are the controller's own parameters.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from numba import njit

from pneu_fuzzy_controller.fis import Fis, MembershipFunction, Rule, Variable
from pneu_runtime.resources import config_file

DEFAULT_FIS = 'fuzzy_pd.fis'
# Chosen by bench/tune_gains.py on the default plant (bore-scaled friction and valve): every one
# of the 27 trials settles within 8 s, the largest overshoot is <= 10 %, and among those pairs the
# mean settling time is smallest (0.68 s; largest Ts 2.0 s, largest OS 7.9 %).
DEFAULT_ERROR_GAIN = 70.0  # [1/m]: e saturates at 71 mm of error; ZE spans +-36 mm
DEFAULT_DERIVATIVE_GAIN = 2.0  # [s/m]: De saturates at 0.5 m/s


@njit(cache=True)
def _trapezoid(x, a, b, c, d):
    """Trapezoid membership (a <= b <= c <= d) with MATLAB trapmf's edge rules (a == b: 1 at b)."""
    if x < a or x > d:
        return 0.0
    if x < b:
        return (x - a) / (b - a)
    if x <= c:
        return 1.0
    return (d - x) / (d - c) if d > c else 1.0


@njit(cache=True)
def infer_compiled(inputs, ranges, corners, term_offsets, antecedents, consequents, weights,
                   connectives, constants, use_product, memberships):
    """One evaluation of the Sugeno system, for loops compiled with numba elsewhere (the batch
    closed loop); the arrays are ``FuzzyPD.kernel_arrays()``, see ``FuzzyPD.infer`` for the
    meaning. ``memberships`` is scratch space, one entry per input term (no allocation in the
    loop).
    """
    n_inputs = inputs.shape[0]
    for i in range(n_inputs):
        x = min(max(inputs[i], ranges[i, 0]), ranges[i, 1])
        for t in range(term_offsets[i], term_offsets[i + 1]):
            memberships[t] = _trapezoid(x, corners[t, 0], corners[t, 1], corners[t, 2],
                                        corners[t, 3])
    numerator = 0.0
    denominator = 0.0
    for r in range(antecedents.shape[0]):
        is_and = connectives[r] == 1
        strength = 1.0 if is_and else 0.0
        for i in range(n_inputs):
            term = antecedents[r, i]
            if term == 0:
                continue
            mu = memberships[term_offsets[i] + term - 1]
            if not is_and:
                strength = max(strength, mu)
            elif use_product:
                strength *= mu
            else:
                strength = min(strength, mu)
        strength *= weights[r]
        numerator += strength * constants[consequents[r] - 1]
        denominator += strength
    if denominator <= 0.0:
        return math.nan
    return numerator / denominator


@njit(cache=True)
def _infer_many(points, ranges, corners, term_offsets, antecedents, consequents, weights,
                connectives, constants, use_product, out):
    memberships = np.empty(corners.shape[0])
    for k in range(points.shape[0]):
        out[k] = infer_compiled(points[k], ranges, corners, term_offsets, antecedents,
                                consequents, weights, connectives, constants, use_product,
                                memberships)


class FuzzyPD:
    """Fuzzy PD position controller: a two-input zero-order Sugeno FIS and two scaling gains.

    Parameters
    ----------
    fis : Fis
        The fuzzy system: inputs (e, De), one output (valve voltage [V]).
    error_gain : float
        Ke [1/m]: FIS input e = Ke * (setpoint - position).
    derivative_gain : float
        Kde [s/m]: FIS input De = Kde * d(setpoint - position)/dt.
    """

    def __init__(self, fis: Fis, error_gain: float = DEFAULT_ERROR_GAIN,
                 derivative_gain: float = DEFAULT_DERIVATIVE_GAIN):
        check_gain('error_gain', error_gain, '1/m')
        check_gain('derivative_gain', derivative_gain, 's/m')
        if len(fis.inputs) != 2:
            raise ValueError(f'the fuzzy PD needs a FIS with 2 inputs (e, De), got '
                             f'{len(fis.inputs)}')
        self.fis = fis
        self.error_gain = float(error_gain)
        self.derivative_gain = float(derivative_gain)
        self._ranges = np.array([v.range for v in fis.inputs], dtype=float)
        terms = [t for v in fis.inputs for t in v.terms]
        self._corners = np.array([t.trapezoid() for t in terms], dtype=float)
        self._offsets = np.cumsum([0] + [len(v.terms) for v in fis.inputs]).astype(np.int64)
        self._antecedents = np.array([r.antecedent for r in fis.rules], dtype=np.int64)
        self._consequents = np.array([r.consequent for r in fis.rules], dtype=np.int64)
        self._weights = np.array([r.weight for r in fis.rules], dtype=float)
        self._connectives = np.array([r.connective for r in fis.rules], dtype=np.int64)
        self._constants = np.array([t.params[0] for t in fis.output.terms], dtype=float)
        self._product = fis.and_method == 'prod'
        self._point = np.zeros(2)
        self._memberships = np.empty(len(terms))
        self.reset()

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def default(cls) -> FuzzyPD:
        """The rig's controller: ``config/fuzzy_pd.fis`` with the default gains."""
        return cls.from_fis(config_path(DEFAULT_FIS))

    @classmethod
    def from_fis(cls, path, error_gain: float = DEFAULT_ERROR_GAIN,
                 derivative_gain: float = DEFAULT_DERIVATIVE_GAIN) -> FuzzyPD:
        """Build the controller from a MATLAB ``.fis`` file."""
        return cls(Fis.read(path), error_gain, derivative_gain)

    def to_fis(self, path) -> None:
        """Write the fuzzy system to a MATLAB ``.fis`` file (``from_fis`` reads it back)."""
        self.fis.write(path)

    # -- inference ----------------------------------------------------------------------------
    def infer(self, e, de):
        """Valve voltage [V] for FIS inputs e and De (arrays broadcast together; scalars too).

        Inputs outside their ranges are saturated to the range first.
        """
        e_array, de_array = np.broadcast_arrays(np.asarray(e, dtype=float),
                                                np.asarray(de, dtype=float))
        if not (np.all(np.isfinite(e_array)) and np.all(np.isfinite(de_array))):
            raise ValueError('fuzzy inputs e and De must be finite')
        points = np.column_stack([e_array.ravel(), de_array.ravel()])
        out = np.empty(points.shape[0])
        _infer_many(points, self._ranges, self._corners, self._offsets, self._antecedents,
                    self._consequents, self._weights, self._connectives, self._constants,
                    self._product, out)
        if e_array.ndim == 0:
            return float(out[0])
        return out.reshape(e_array.shape)

    def infer_scalar(self, e: float, de: float) -> float:
        """``infer`` for one pair of floats, without array overhead (the control loop's path)."""
        self._point[0] = e
        self._point[1] = de
        return infer_compiled(self._point, self._ranges, self._corners, self._offsets,
                              self._antecedents, self._consequents, self._weights,
                              self._connectives, self._constants, self._product,
                              self._memberships)

    def kernel_arrays(self) -> tuple:
        """The arrays the compiled inference takes (for closed loops compiled elsewhere)."""
        return (self._ranges, self._corners, self._offsets, self._antecedents, self._consequents,
                self._weights, self._connectives, self._constants, self._product)

    # -- the PD loop --------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the previous error: the next step has no derivative term."""
        self._previous_error = None

    def step(self, position: float, setpoint: float, dt: float) -> float:
        """Valve voltage [V] for a measured position [m] and setpoint [m], dt [s] after the last.

        The first step after ``reset`` (or a dt <= 0, e.g. a stamp that went backwards) has no
        derivative term. Non-finite position or setpoint raise ``ValueError``.
        """
        if not (math.isfinite(position) and math.isfinite(setpoint)):
            raise ValueError(f'position {position!r} m and setpoint {setpoint!r} m must be '
                             'finite')
        error = setpoint - position
        if self._previous_error is None or not (math.isfinite(dt) and dt > 0.0):
            rate = 0.0
        else:
            rate = (error - self._previous_error) / dt
        self._previous_error = error
        return self.infer_scalar(self.error_gain * error, self.derivative_gain * rate)


def check_gain(name: str, value: float, unit: str) -> None:
    """Reject a scaling gain that is not a finite positive number."""
    if not (isinstance(value, (int, float)) and math.isfinite(value) and 0.0 < value <= 1.0e6):
        raise ValueError(f'{name} = {value!r} {unit} must be in (0, 1e6] {unit}')


def paper_fis(constants=(0.0, 1.0, 2.0, 2.5, 3.0, 4.0, 5.0)) -> Fis:
    """The paper's controller with this rig's choice of the Fig. 3 shapes and constants.

    Fig. 3 is not in the paper's text, so the shapes are a choice: uniform partitions of unity
    (triangles, shoulders at the ends) on e in [-5, 5] and De in [-1, 1], and seven output
    constants symmetric about Z = 2.5 V, the valve centre. Table 1 gives the rules.
    """
    e_terms = (
        MembershipFunction('NB', 'trapmf', (-10.0, -10.0, -5.0, -2.5)),
        MembershipFunction('NS', 'trimf', (-5.0, -2.5, 0.0)),
        MembershipFunction('ZE', 'trimf', (-2.5, 0.0, 2.5)),
        MembershipFunction('PS', 'trimf', (0.0, 2.5, 5.0)),
        MembershipFunction('PB', 'trapmf', (2.5, 5.0, 10.0, 10.0)),
    )
    de_terms = (
        MembershipFunction('NE', 'trapmf', (-2.0, -2.0, -1.0, 0.0)),
        MembershipFunction('ZE', 'trimf', (-1.0, 0.0, 1.0)),
        MembershipFunction('PE', 'trapmf', (0.0, 1.0, 2.0, 2.0)),
    )
    names = ('NB', 'NS', 'NVS', 'Z', 'PVS', 'PS', 'PB')
    u_terms = tuple(MembershipFunction(n, 'constant', (float(c),))
                    for n, c in zip(names, constants, strict=True))
    e = Variable('e', (-5.0, 5.0), e_terms)
    de = Variable('de', (-1.0, 1.0), de_terms)
    u = Variable('u', (0.0, 5.0), u_terms)
    table1 = {  # rows e(k); columns De(k) = NE, ZE, PE
        'NB': ('NB', 'NS', 'NS'),
        'NS': ('NS', 'NVS', 'NVS'),
        'ZE': ('NS', 'Z', 'PS'),
        'PS': ('PVS', 'PVS', 'PS'),
        'PB': ('PS', 'PS', 'PB'),
    }
    rules = tuple(
        Rule((e.term_index(e_name) + 1, de.term_index(de_name) + 1), u.term_index(out) + 1)
        for e_name, row in table1.items()
        for de_name, out in zip(('NE', 'ZE', 'PE'), row, strict=True))
    return Fis('fuzzy_pd', (e, de), u, rules)


def config_path(name: str) -> Path:
    """A file of this package's ``config/``."""
    return config_file('pneu_fuzzy_controller', __file__, name)
