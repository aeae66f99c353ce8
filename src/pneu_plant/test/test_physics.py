"""Physics of the plant model (Eqs. 1-6): limits a rig engineer can check by hand."""

import dataclasses
import math

import numpy as np
import pytest

from pneu_plant import kernel
from pneu_plant.model import Plant, PlantParams

BORES = [pytest.param(d, id=f'd{d * 1e3:g}mm') for d in (0.006, 0.025, 0.05)]


def plant_for(**changes):
    return Plant(dataclasses.replace(PlantParams.default(), **changes))


@pytest.mark.parametrize('bore', BORES)
def test_blocked_piston_reaches_supply_and_atmosphere(bore):
    plant = plant_for(bore=bore, supply_pressure=0.6e6)
    params = plant.params
    # 0 V drives the slide into the x = 0 stop: chamber 2 fills, chamber 1 exhausts.
    states = plant.simulate(plant.initial_state(), np.zeros(3000))
    y = states[-1]
    assert y[0] == 0.0 and y[1] == 0.0
    assert y[3] == pytest.approx(params.supply_pressure_absolute, rel=1e-4)
    assert y[2] == pytest.approx(params.atmospheric_pressure, rel=1e-4)
    force = plant.pneumatic_force(y)
    assert force == pytest.approx(params.piston_area * (y[2] - y[3]), rel=1e-12)
    assert force == pytest.approx(-params.piston_area * params.supply_pressure, rel=1e-3)
    # The stop takes what friction does not hold: force beyond breakaway.
    _, breakaway = kernel.friction_levels(params.kernel_array(), y[2], y[3])
    assert plant.stop_force(y) == pytest.approx(-(force + breakaway), rel=1e-9)


@pytest.mark.parametrize('bore', BORES)
def test_centred_valve_holds_position_and_pressures(bore):
    plant = plant_for(bore=bore)
    y0 = np.array([0.1, 0.0, 3.0e5, 3.0e5, 0.0])
    states = plant.simulate(y0, np.full(2000, 2.5))
    assert np.all(states[:, 0] == 0.1)
    np.testing.assert_allclose(states[:, 2:4], 3.0e5, rtol=0, atol=1e-6)


def test_choked_flow_is_rho0_c_p_upstream():
    params = PlantParams.default()
    for upstream in (2e5, 5e5, 7e5):
        flow, _, _ = kernel.mass_flow(upstream, 0.2 * upstream,
                                      params.reference_density * params.sonic_conductance,
                                      params.critical_pressure_ratio,
                                      params.laminar_pressure_ratio)
        assert flow == pytest.approx(
            params.reference_density * params.sonic_conductance * upstream, rel=1e-12)


@pytest.mark.parametrize('ratio', [0.3, 0.6, 0.9, 0.99, 0.9995, 1.0])
def test_flow_function_is_continuous_and_reverses(ratio):
    b, r_lam = 0.28, 0.999
    psi, _ = kernel.flow_function(ratio, b, r_lam)
    assert 0.0 <= psi <= 1.0
    left, _ = kernel.flow_function(ratio - 1e-9, b, r_lam)
    assert psi == pytest.approx(left, abs=1e-5)
    forward = kernel.mass_flow(5e5, 5e5 * ratio, 1e-8, b, r_lam)[0]
    backward = kernel.mass_flow(5e5 * ratio, 5e5, 1e-8, b, r_lam)[0]
    assert backward == pytest.approx(-forward, rel=1e-12)


@pytest.mark.parametrize('bore', BORES)
@pytest.mark.parametrize('offset', [pytest.param(o, id=f'{o:+g}V') for o in (0.3, 1.0, 2.5)])
def test_mirrored_command_gives_mirrored_motion(bore, offset):
    plant = plant_for(bore=bore)
    y0 = np.array([0.1, 0.0, 2.0e5, 2.0e5, 0.0])
    up = plant.simulate(y0, np.full(300, 2.5 + offset))
    down = plant.simulate(y0, np.full(300, 2.5 - offset))
    np.testing.assert_allclose(up[:, 0] - 0.1, -(down[:, 0] - 0.1), rtol=0, atol=1e-9)
    np.testing.assert_allclose(up[:, 2], down[:, 3], rtol=1e-9)
    assert up[-1, 0] > 0.1


@pytest.mark.parametrize('bore', BORES)
@pytest.mark.parametrize('fraction', [0.5, 0.95])
def test_stuck_piston_stays_stuck_below_breakaway(fraction, bore):
    plant = plant_for(bore=bore)
    params = plant.params
    # With the valve centred, a pressure difference whose force is below this bore's breakaway
    # (A dP <= Fpr + kp dP).
    difference = fraction * params.breakaway_force_at_bore / (
        params.piston_area - params.seal_friction_coefficient_at_bore)
    y0 = np.array([0.1, 0.0, 2.0e5 + difference, 2.0e5, 0.0])
    states = plant.simulate(y0, np.full(1000, 2.5))
    assert np.all(states[:, 0] == 0.1)
    assert np.all(states[:, 1] == 0.0)


@pytest.mark.parametrize('bore', BORES)
def test_piston_breaks_away_above_breakaway(bore):
    plant = plant_for(bore=bore)
    params = plant.params
    difference = 3.0 * params.breakaway_force_at_bore / params.piston_area
    states = plant.simulate(np.array([0.1, 0.0, 2.0e5 + difference, 2.0e5, 0.0]),
                            np.full(100, 2.5))
    assert states[-1, 0] > 0.1


@pytest.mark.parametrize('bore', BORES)
def test_stops_hold_and_nothing_diverges(bore):
    """Full-scale bang-bang for 4 s: x stays in [0, l], no NaN, speeds stay physical."""
    plant = plant_for(bore=bore, supply_pressure=0.6e6, load_mass=3.0)
    voltages = np.where((np.arange(4000) // 500) % 2 == 0, 5.0, 0.0)
    states = plant.simulate(plant.initial_state(), voltages)
    assert np.all(np.isfinite(states))
    assert states[:, 0].min() >= 0.0 and states[:, 0].max() <= plant.params.stroke
    assert np.all(states[:, 2:4] > 0.0)
    assert np.all(states[:, 2:4] <= plant.params.supply_pressure_absolute * 1.5)


def test_energy_is_not_gained_at_an_impact():
    plant = plant_for(bore=0.05, supply_pressure=0.6e6, load_mass=3.0)
    states = plant.simulate(plant.initial_state(), np.full(1500, 5.0))
    hit = int(np.argmax(states[:, 0] >= plant.params.stroke))
    assert hit > 0
    assert np.all(states[hit:, 1] == 0.0)  # perfectly inelastic, then held by the pressure


def test_invalid_inputs_raise():
    plant = Plant(PlantParams.default())
    y = plant.initial_state()
    for bad in (math.nan, math.inf):
        with pytest.raises(ValueError, match='finite'):
            plant.step(y, bad)
    with pytest.raises(ValueError, match='state'):
        plant.step(np.array([0.0, math.nan, 1e5, 1e5]), 2.5)


BAD_STATES = [
    pytest.param([0.0, 0.0, 1e5, 1e5, math.nan], id='nan-spool'),
    pytest.param([math.inf, 0.0, 1e5, 1e5, 0.0], id='inf-position'),
    pytest.param([0.0, -math.inf, 1e5, 1e5, 0.0], id='minus-inf-velocity'),
    pytest.param([0.0, 0.0, math.inf, -math.inf, 0.0], id='infinities-that-cancel'),
]


@pytest.mark.parametrize('values', BAD_STATES)
def test_a_state_with_a_non_finite_entry_is_refused_on_the_fast_path_too(values):
    """Plant.step's fast path (a float 5-vector, checked with one sum) refuses what the full
    check refuses, with the same error, as the list form of the same state does."""
    plant = Plant(PlantParams.default())
    for state in (np.array(values), values):
        with pytest.raises(ValueError, match='state must be finite'):
            plant.step(state, 2.5)


@pytest.mark.parametrize('values', [
    pytest.param([0.0, 0.0, 2e5, 1e5, 0.0], id='ordinary'),
    pytest.param([0.05, 0.1, 1.7e308, 1.7e308, 0.3], id='sum-overflows'),
])
def test_the_fast_path_steps_as_the_full_check_does(values):
    """A finite float 5-vector gives the same next state (bit for bit) as its list form (the
    full check), and a sum that overflows is not mistaken for a non-finite state."""
    plant = Plant(PlantParams.default())
    with np.errstate(all='ignore'):  # the overflowing state's physics is not the point
        fast, full = plant.step(np.array(values), 3.0), plant.step(values, 3.0)
    np.testing.assert_array_equal(fast, full)


@pytest.mark.parametrize('end', ['near', 'far'])
def test_rhs_does_not_carry_the_slide_through_a_stop(end):
    """rhs at a stop with the force pushing in: a residual velocity into the stop decays."""
    plant = plant_for(bore=0.025)
    params = plant.params
    into = -1.0 if end == 'near' else 1.0
    x = 0.0 if end == 'near' else params.stroke
    high, low = 5.0e5, 1.5e5
    pressure_1, pressure_2 = (low, high) if end == 'near' else (high, low)
    residual = into * 0.5 * params.stick_velocity
    dydt = plant.rhs(0.0, np.array([x, residual, pressure_1, pressure_2, 0.0]), 2.5)
    assert dydt[1] == pytest.approx(-residual / params.stick_time_constant, rel=1e-12)
    at_rest = plant.rhs(0.0, np.array([x, 0.0, pressure_1, pressure_2, 0.0]), 2.5)
    assert at_rest[0] == 0.0 and at_rest[1] == 0.0
    # Pulled away from the stop, the slide leaves it.
    away = plant.rhs(0.0, np.array([x, 0.0, pressure_2, pressure_1, 0.0]), 2.5)
    assert away[1] * into < 0.0


@pytest.mark.parametrize('angle', [pytest.param(a, id=f'{a:g}deg') for a in (30.0, -30.0, 90.0)])
def test_gravity_on_an_inclined_rig(angle):
    """Eq. 1 with gravity on the whole moving mass M + m: from rest with equal pressures the slide
    starts at g sin(theta) less breakaway per mass, then the closed chamber it compresses holds
    it, A |P1 - P2| balancing (M + m) g sin(theta) to within the breakaway force."""
    theta = math.radians(angle)
    plant = plant_for(bore=0.025, inclination=theta, load_mass=10.0)
    params = plant.params
    y0 = np.array([0.1, 0.0, 2.0e5, 2.0e5, 0.0])
    weight = params.moving_mass * params.gravity * math.sin(theta)
    start = plant.rhs(0.0, y0, 2.5)[1]
    assert start == pytest.approx((weight - math.copysign(params.breakaway_force_at_bore, weight))
                                  / params.moving_mass, rel=1e-12)
    states = plant.simulate(y0, np.full(5000, 2.5))  # valve centred: both chambers closed
    y = states[-1]
    assert (y[0] - 0.1) * weight > 0.0  # it moved downhill
    assert abs(y[1]) < 1e-6  # and came to rest
    _, breakaway = kernel.friction_levels(params.kernel_array(), y[2], y[3])
    assert abs(plant.pneumatic_force(y) + weight) <= breakaway * (1 + 1e-9)


def test_a_level_rig_feels_no_gravity():
    plant = plant_for(bore=0.025, inclination=0.0, load_mass=10.0)
    states = plant.simulate(np.array([0.1, 0.0, 2.0e5, 2.0e5, 0.0]), np.full(1000, 2.5))
    assert np.all(states[:, 0] == 0.1)
