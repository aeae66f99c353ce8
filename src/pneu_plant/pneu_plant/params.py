"""Plant parameters: one frozen dataclass, SI units inside, validated as a whole.

The paper (Saravanakumar et al., Measurement 54 (2014) 40-50) prints its constants in Table 2.
``config/paper_table2.yaml`` holds them exactly as printed; ``config/default.yaml`` is the
physically consistent set this rig uses, each change with its reason (see ``PARAMETER_SPECS``
and the YAML comments). Supply pressure is gauge (as the paper gives it); every chamber
pressure is absolute.

Bore scaling (Table 2 prints one friction set and one valve for bores from 6 to 50 mm):

* Seal friction. ``viscous_friction`` f1, ``coulomb_friction`` Fk, ``breakaway_force`` Fpr and
  ``seal_friction_coefficient`` kp are the values of a cylinder of bore
  ``friction_reference_bore`` d_ref. A cylinder of bore d has each of them times
  (d / d_ref) ** ``friction_bore_exponent``: 1 = proportional to the seal perimeter pi d (a seal
  of the same section and material, so the same friction per metre of seal), 0 = the same for
  every bore (Table 2 as printed).
* Valve. ``sonic_conductance`` C is the conductance of each valve path at full opening for a
  cylinder of bore ``valve_reference_bore``; a cylinder of bore d is fed by a valve of
  C (d / d_ref) ** ``valve_bore_exponent``: 2 = a valve sized to the cylinder (C proportional to
  the piston area A, so every bore fills in the same time), 0 = one valve for every bore.

The scaled values are the ``*_at_bore`` properties; ``pneu_plant.kernel.pack`` packs them, so the
compiled kernel sees one bore's numbers only.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from pneu_runtime.resources import config_file

INITIAL_STATES = ('vented', 'retracted')


@dataclass(frozen=True)
class ParameterSpec:
    """What one plant parameter is, its unit and the values it may take.

    A number lies in [``low``, ``high``] (inclusive), a whole number if ``integer``; a parameter
    with ``choices`` is a string and must be one of them (``low``/``high`` are then unused).
    """

    description: str
    unit: str
    low: float
    high: float
    integer: bool = False
    choices: tuple[str, ...] = ()


# The ranges are physical validity bounds (positive masses, ratios in (0, 1), ...) wide enough to
# admit the paper's Table 2 as printed, so the printed set can be loaded and shown to fail.
PARAMETER_SPECS: dict[str, ParameterSpec] = {
    'load_mass': ParameterSpec('External load m moved with the slide (Eq. 1)', 'kg', 0.0, 1000.0),
    'supply_pressure': ParameterSpec('Supply pressure Ps, gauge (Eqs. 4-5)', 'Pa', 1.0e4, 1.6e6),
    'bore': ParameterSpec('Internal diameter d of the cylinder (A = pi d^2 / 4)', 'm', 1.0e-3, 0.5),
    'piston_mass': ParameterSpec('Internal mass M of piston and slide (Eq. 1)', 'kg',
                                 1.0e-3, 100.0),
    'stroke': ParameterSpec('Stroke l of the cylinder (Eqs. 2-3)', 'm', 1.0e-3, 5.0),
    'dead_length': ParameterSpec('Dead length l0 at each end (Eqs. 2-3)', 'm', 1.0e-4, 1.0),
    'heat_capacity_ratio': ParameterSpec('Adiabatic exponent kappa (Eqs. 2-3)', '1', 1.0, 1.67),
    'gas_constant': ParameterSpec('Specific gas constant R of air', 'J/(kg K)', 200.0, 400.0),
    'temperature': ParameterSpec('Air temperature T (isothermal supply)', 'K', 200.0, 400.0),
    'reference_density': ParameterSpec('ISO 6358 reference density rho0 (Eqs. 4-5)', 'kg/m^3',
                                       0.5, 2.0),
    'sonic_conductance': ParameterSpec('ISO 6358 sonic conductance C of each valve path at full '
                                       'opening (Eqs. 4-5), for the valve of a cylinder of bore '
                                       'valve_reference_bore', 'm^3/(s Pa)', 1.0e-12, 1.0e-5),
    'valve_reference_bore': ParameterSpec('Bore whose valve has sonic_conductance', 'm',
                                          1.0e-3, 0.5),
    'valve_bore_exponent': ParameterSpec('Valve sizing n: the valve of bore d has C (d / '
                                         'valve_reference_bore)^n; 2 = sized to the cylinder '
                                         '(C proportional to A), 0 = one valve for every bore',
                                         '1', 0.0, 2.0),
    'critical_pressure_ratio': ParameterSpec('ISO 6358 critical pressure ratio b (Eqs. 4-5)', '1',
                                             0.01, 0.99),
    'laminar_pressure_ratio': ParameterSpec('Pressure ratio above which the flow is taken as '
                                            'laminar (linear in dp), as in Simscape', '1',
                                            0.9, 0.99999),
    'viscous_friction': ParameterSpec('Viscous friction coefficient f1 (Eq. 6) at the friction '
                                      'reference bore', 'N s/m', 0.0, 1.0e5),
    'coulomb_friction': ParameterSpec('Kinetic (Coulomb) friction Fk (Eq. 6) at the friction '
                                      'reference bore', 'N', 0.0, 1.0e4),
    'stribeck_velocity': ParameterSpec('Stribeck velocity vs (Eq. 6)', 'm/s', 1.0e-4, 10.0),
    'breakaway_force': ParameterSpec('Breakaway (static) friction Fpr, >= Fk (Eq. 6), at the '
                                     'friction reference bore', 'N', 0.0, 1.0e4),
    'seal_friction_coefficient': ParameterSpec('Seal friction per pressure difference kp (Eq. 6) '
                                               'at the friction reference bore', 'N/Pa',
                                               0.0, 10.0),
    'friction_reference_bore': ParameterSpec('Bore at which f1, Fk, Fpr and kp apply', 'm',
                                             1.0e-3, 0.5),
    'friction_bore_exponent': ParameterSpec('Friction scaling n: f1, Fk, Fpr and kp of bore d are '
                                            'their values times (d / friction_reference_bore)^n; '
                                            '1 = per unit seal perimeter, 0 = the same for every '
                                            'bore', '1', 0.0, 2.0),
    'stick_velocity': ParameterSpec('Half width of the Karnopp stick band', 'm/s', 1.0e-7, 1.0e-2),
    'stick_time_constant': ParameterSpec('Time constant with which a stuck piston is brought '
                                         'to rest inside the stick band', 's', 1.0e-5, 1.0e-1),
    'atmospheric_pressure': ParameterSpec('Ambient (exhaust) pressure, absolute', 'Pa',
                                          5.0e4, 1.2e5),
    'inclination': ParameterSpec('Inclination theta of the +x axis below the horizontal: gravity '
                                 'pushes towards +x when positive (Eq. 1)', 'rad',
                                 -math.pi / 2, math.pi / 2),
    'gravity': ParameterSpec('Gravitational acceleration g', 'm/s^2', 0.0, 20.0),
    'valve_dead_zone': ParameterSpec('Half width of the valve dead zone around the 2.5 V centre',
                                     'V', 0.0, 2.0),
    'valve_time_constant': ParameterSpec('First-order spool lag; 0 = spool follows the voltage',
                                         's', 0.0, 0.1),
    'substeps': ParameterSpec('Integrator substeps per 1 ms tick', '1', 1, 1000, integer=True),
    'initial_state': ParameterSpec('Chamber pressures at the step (and at reset), piston at rest '
                                   'at x = 0: vented = both at atmosphere, retracted = chamber 2 '
                                   'at supply as a retract stroke leaves it', '', math.nan,
                                   math.nan, choices=INITIAL_STATES),
}


@dataclass(frozen=True)
class PlantParams:
    """Parameters of the servo-pneumatic rig, SI units (see ``PARAMETER_SPECS`` for each).

    The defaults are ``config/default.yaml``'s values (a test keeps the two equal).

    Attributes
    ----------
    load_mass : float
        External load m [kg].
    supply_pressure : float
        Supply pressure Ps [Pa gauge].
    bore : float
        Cylinder internal diameter d [m].
    sonic_conductance : float
        Sonic conductance C [m^3/(s Pa)] of each valve path at full opening, for the valve of a
        cylinder of bore ``valve_reference_bore`` [m]; bore d gets
        C (d / valve_reference_bore) ** ``valve_bore_exponent`` (``sonic_conductance_at_bore``).
    viscous_friction, coulomb_friction, breakaway_force, seal_friction_coefficient : float
        f1 [N s/m], Fk [N], Fpr [N] and kp [N/Pa] of Eq. 6 for a cylinder of bore
        ``friction_reference_bore`` [m]; bore d gets each times
        (d / friction_reference_bore) ** ``friction_bore_exponent`` (the ``*_at_bore``
        properties). Exponent 1 is friction per unit seal perimeter, 0 the same for every bore.
    initial_state : str
        Chamber pressures at the instant of the step, piston at rest at x = 0:
        ``'vented'`` (both chambers at atmosphere) or ``'retracted'`` (chamber 1 at atmosphere,
        chamber 2 at supply, as left by a retract stroke). The paper does not say.
    """

    load_mass: float = 5.0
    supply_pressure: float = 0.4e6
    bore: float = 0.025
    piston_mass: float = 0.5
    stroke: float = 0.2
    dead_length: float = 0.02
    heat_capacity_ratio: float = 1.4
    gas_constant: float = 288.0
    temperature: float = 298.0
    reference_density: float = 1.225
    sonic_conductance: float = 1.462e-8
    valve_reference_bore: float = 0.025
    valve_bore_exponent: float = 2.0
    critical_pressure_ratio: float = 0.28
    laminar_pressure_ratio: float = 0.999
    viscous_friction: float = 250.0
    coulomb_friction: float = 4.0
    stribeck_velocity: float = 0.1
    breakaway_force: float = 6.0
    seal_friction_coefficient: float = 4.0e-6
    friction_reference_bore: float = 0.025
    friction_bore_exponent: float = 1.0
    stick_velocity: float = 1.0e-4
    stick_time_constant: float = 1.0e-3
    atmospheric_pressure: float = 101325.0
    inclination: float = 0.0
    gravity: float = 9.80665
    valve_dead_zone: float = 0.0
    valve_time_constant: float = 0.0
    substeps: int = 20
    initial_state: str = 'vented'

    def __post_init__(self):
        problems = validate(dataclasses.asdict(self))
        if problems:
            raise ValueError('invalid plant parameters: ' + '; '.join(problems))

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def default(cls) -> PlantParams:
        """The rig's physically consistent default set (``config/default.yaml``)."""
        return cls.from_yaml(config_path('default.yaml'))

    @classmethod
    def paper_table2(cls) -> PlantParams:
        """The paper's Table 2 exactly as printed (``config/paper_table2.yaml``)."""
        return cls.from_yaml(config_path('paper_table2.yaml'))

    @classmethod
    def from_yaml(cls, path) -> PlantParams:
        """Read a ROS 2 parameters file (``<node or /**>: ros__parameters: {...}``).

        Only the plant's own parameter names are taken; a name this class does not know is an
        error (a misspelt parameter must not silently fall back to its default).
        """
        path = Path(path)
        with path.open() as stream:
            document = yaml.safe_load(stream)
        values = ros_parameters_section(document, path)
        unknown = sorted(set(values) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            raise ValueError(f'{path}: unknown plant parameter(s) {unknown}')
        # YAML reads ``1`` as an int; a real-valued parameter must stay a float (a ROS parameter
        # declared from an int would refuse every later float).
        for name, value in values.items():
            spec = PARAMETER_SPECS[name]
            if not (spec.integer or spec.choices) and type(value) is int:
                values[name] = float(value)
        return cls(**values)

    def to_ros_parameters(self) -> dict:
        """The parameters as a flat dict of ROS-compatible values (float, int, str)."""
        return dataclasses.asdict(self)

    # -- derived quantities -------------------------------------------------------------------
    @functools.cached_property  # (the plant's force reads it every 1 kHz tick)
    def piston_area(self) -> float:
        """Piston area A = pi d^2 / 4 [m^2] (the paper's 0.785 d^2)."""
        return math.pi * self.bore ** 2 / 4.0

    @property
    def supply_pressure_absolute(self) -> float:
        """Supply pressure [Pa absolute]."""
        return self.supply_pressure + self.atmospheric_pressure

    @property
    def moving_mass(self) -> float:
        """Piston, slide and load, M + m [kg]."""
        return self.piston_mass + self.load_mass

    @property
    def friction_scale(self) -> float:
        """(d / d_ref) ** n of the seal friction: its values at this bore over those given [1]."""
        return (self.bore / self.friction_reference_bore) ** self.friction_bore_exponent

    @property
    def viscous_friction_at_bore(self) -> float:
        """Viscous friction coefficient f1 of this bore's seals [N s/m]."""
        return self.viscous_friction * self.friction_scale

    @property
    def coulomb_friction_at_bore(self) -> float:
        """Coulomb friction Fk of this bore's seals [N]."""
        return self.coulomb_friction * self.friction_scale

    @property
    def breakaway_force_at_bore(self) -> float:
        """Breakaway force Fpr of this bore's seals [N]."""
        return self.breakaway_force * self.friction_scale

    @property
    def seal_friction_coefficient_at_bore(self) -> float:
        """Pressure-dependent seal friction kp of this bore's seals [N/Pa]."""
        return self.seal_friction_coefficient * self.friction_scale

    @property
    def sonic_conductance_at_bore(self) -> float:
        """Sonic conductance of each path of this bore's valve at full opening [m^3/(s Pa)]."""
        return (self.sonic_conductance
                * (self.bore / self.valve_reference_bore) ** self.valve_bore_exponent)

    def initial_pressures(self) -> tuple[float, float]:
        """Chamber pressures (P1, P2) [Pa absolute] at the instant of the step."""
        if self.initial_state == 'retracted':
            return self.atmospheric_pressure, self.supply_pressure_absolute
        return self.atmospheric_pressure, self.atmospheric_pressure

    def kernel_array(self) -> np.ndarray:
        """The parameters packed for the compiled kernel (see ``pneu_plant.kernel``)."""
        from pneu_plant import kernel  # late: keeps the dataclass importable without numba

        return kernel.pack(self)


def validate(values: dict) -> list[str]:
    """Check a full set of plant parameter values; return the problems (empty when valid).

    Each problem names the parameter, the value and the allowed range, so one message tells a
    user what to change. Cross-parameter rules are checked here too, so the dataclass and the
    node's on-set callback share one rule set.
    """
    problems = []
    for name, spec in PARAMETER_SPECS.items():
        if name not in values:
            continue
        value = values[name]
        if spec.choices:
            if value not in spec.choices:
                problems.append(f'{name} = {value!r} must be one of {list(spec.choices)}')
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            problems.append(f'{name} = {value!r} must be a number [{spec.unit}]')
            continue
        if spec.integer and int(value) != value:
            problems.append(f'{name} = {value!r} must be a whole number')
            continue
        if not math.isfinite(value) or not spec.low <= value <= spec.high:
            unit = '' if spec.unit == '1' else f' {spec.unit}'  # '1': dimensionless
            problems.append(f'{name} = {value!r}{unit} is outside the allowed range '
                            f'[{spec.low:g}, {spec.high:g}]{unit}')
    if problems:
        return problems
    fk, fpr = values.get('coulomb_friction'), values.get('breakaway_force')
    if fk is not None and fpr is not None and fpr < fk:
        problems.append(f'breakaway_force = {fpr!r} N must be >= coulomb_friction = {fk!r} N '
                        '(static friction is never below kinetic friction)')
    b, r_lam = values.get('critical_pressure_ratio'), values.get('laminar_pressure_ratio')
    if b is not None and r_lam is not None and r_lam <= b:
        problems.append(f'laminar_pressure_ratio = {r_lam!r} must be above '
                        f'critical_pressure_ratio = {b!r}')
    return problems


def ros_parameters_section(document, path) -> dict:
    """The ``ros__parameters`` mapping of a ROS 2 parameters file with one node section."""
    if not isinstance(document, dict) or len(document) != 1:
        raise ValueError(f'{path}: expected one node section with ros__parameters')
    (section,) = document.values()
    if not isinstance(section, dict) or 'ros__parameters' not in section:
        raise ValueError(f'{path}: the node section has no ros__parameters')
    return dict(section['ros__parameters'])


def config_path(name: str) -> Path:
    """A file of this package's ``config/``."""
    return config_file('pneu_plant', __file__, name)
