"""Metrics on signals whose values are known in closed form."""

import math

import numpy as np
import pytest

from pneu_analysis.metrics import itae, overshoot, settling_time, step_metrics

DT = 1e-4
TIME = np.arange(0, 5, DT)
TAU = 0.3


def first_order():
    return 0.1 * (1 - np.exp(-TIME / TAU))


def test_first_order_settling_time_is_tau_ln50():
    assert settling_time(TIME, first_order(), 0.1, 0.0) == pytest.approx(TAU * math.log(50),
                                                                         abs=DT)


def test_first_order_itae_closed_form():
    # int_0^T t * 0.1 e^{-t/tau} dt -> 0.1 tau^2 for T >> tau; trapezoid error O(dt^2).
    assert itae(TIME, first_order(), 0.1) == pytest.approx(0.1 * TAU ** 2, rel=1e-5)


def test_underdamped_overshoot():
    zeta, omega = 0.3, 10.0
    wd = omega * math.sqrt(1 - zeta ** 2)
    x = 0.1 * (1 - np.exp(-zeta * omega * TIME) * (np.cos(wd * TIME) + zeta * omega / wd
                                                   * np.sin(wd * TIME)))
    expected = 100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2))
    assert overshoot(TIME, x, 0.1, 0.0) == pytest.approx(expected, rel=1e-4)


def test_never_settling_gives_nan_and_no_overshoot():
    assert math.isnan(settling_time(TIME, 0.05 * np.ones_like(TIME), 0.1, 0.0))
    assert overshoot(TIME, 0.05 * np.ones_like(TIME), 0.1, 0.0) == 0.0


def test_step_metrics_force_direction():
    force = np.sin(TIME) * 100
    metrics = step_metrics(TIME, first_order(), force, 0.1, 0.0)
    assert metrics['Fmax'] == pytest.approx(100, rel=1e-6)


@pytest.mark.parametrize('time', [np.array([0.0, 0.0, 1.0]), np.array([0.0, math.nan, 1.0])])
def test_bad_time_axes_raise(time):
    with pytest.raises(ValueError):
        settling_time(time, np.zeros(3), 0.1, 0.0)


# Steps that do not start at 0 (issue 17 item 7): a physical rig homes to within home_tolerance
# of 0, and a design may step between two positions. Each metric is defined on the step made.
STEPS = [
    pytest.param(0.0008, 0.1, id='from-0.8mm-to-0.1m'),
    pytest.param(0.05, 0.1, id='from-0.05m-to-0.1m'),
    pytest.param(0.1, 0.05, id='from-0.1m-down-to-0.05m'),
]


def first_order_from(initial, setpoint):
    return initial + (setpoint - initial) * (1 - np.exp(-TIME / TAU))


@pytest.mark.parametrize('initial, setpoint', STEPS)
def test_settling_time_of_a_step_from_elsewhere_is_that_of_the_step_made(initial, setpoint):
    # The band is 2 % of |setpoint - initial|, so a first order settles at tau ln 50 whatever
    # the start; a band of 2 % of the setpoint alone would give tau ln(50 step / setpoint).
    assert settling_time(TIME, first_order_from(initial, setpoint), setpoint, initial) == \
        pytest.approx(TAU * math.log(50), abs=DT)


@pytest.mark.parametrize('initial, setpoint', STEPS)
def test_the_band_is_two_percent_of_the_step_made_not_of_the_setpoint(initial, setpoint):
    # 1.5 % of the step short of the setpoint settles; 2.5 % does not.
    step = setpoint - initial
    assert settling_time(TIME, np.full_like(TIME, setpoint - 0.015 * step), setpoint,
                         initial) == 0.0
    assert math.isnan(settling_time(TIME, np.full_like(TIME, setpoint - 0.025 * step), setpoint,
                                    initial))


@pytest.mark.parametrize('initial, setpoint', STEPS)
def test_overshoot_of_a_step_from_elsewhere_is_in_percent_of_the_step_made(initial, setpoint):
    zeta, omega = 0.3, 10.0
    wd = omega * math.sqrt(1 - zeta ** 2)
    unit = 1 - np.exp(-zeta * omega * TIME) * (np.cos(wd * TIME) + zeta * omega / wd
                                               * np.sin(wd * TIME))
    x = initial + (setpoint - initial) * unit
    expected = 100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2))
    assert overshoot(TIME, x, setpoint, initial) == pytest.approx(expected, rel=1e-4)


@pytest.mark.parametrize('initial, setpoint', STEPS)
def test_itae_of_a_step_from_elsewhere_integrates_the_error_to_the_setpoint(initial, setpoint):
    # e(t) = |step| e^{-t/tau}: int_0^T t e dt -> |step| tau^2 for T >> tau (trapezoid O(dt^2)).
    expected = abs(setpoint - initial) * TAU ** 2
    assert itae(TIME, first_order_from(initial, setpoint), setpoint) == \
        pytest.approx(expected, rel=1e-5)


@pytest.mark.parametrize('initial, setpoint', STEPS)
def test_step_metrics_take_the_recorded_start(initial, setpoint):
    # As analyze's replay calls it: initial = the first recorded position.
    x = first_order_from(initial, setpoint)
    force = np.full_like(TIME, 50.0) * math.copysign(1.0, setpoint - initial)
    metrics = step_metrics(TIME, x, force, setpoint, x[0])
    assert metrics['Ts'] == pytest.approx(TAU * math.log(50), abs=DT)
    assert metrics['OS'] == 0.0
    assert metrics['ITAE'] == pytest.approx(abs(setpoint - initial) * TAU ** 2, rel=1e-5)
    assert metrics['Fmax'] == pytest.approx(50.0, rel=1e-12)
