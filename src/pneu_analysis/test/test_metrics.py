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
