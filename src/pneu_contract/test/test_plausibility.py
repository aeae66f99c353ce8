"""Plausibility of a driver's streams (``pneu_contract.plausibility``), ROS-free: each rule on
readings in the contract's units (passes) and on the units a lab gets wrong (fails with its one
line naming the likely cause)."""

import numpy as np
import pytest

from pneu_contract import plausibility
from pneu_contract.plausibility import ATMOSPHERE, Limits

LIMITS = Limits(stroke=0.2, supply_pressure=0.6e6)  # 701.3 kPa absolute
MS = 1_000_000  # [ns]


def step_response(samples=3000):
    """A smooth 0 -> 0.1 m move in about 0.3 s: (stamps [ns], x [m], v [m/s])."""
    t = np.arange(samples) * 1e-3
    x = 0.1 * (1.0 - np.exp(-t / 0.1))
    return np.arange(samples, dtype=np.int64) * MS, x, 0.1 / 0.1 * np.exp(-t / 0.1)


@pytest.mark.parametrize('positions, expected', [
    pytest.param([0.0, 0.1, 0.2], None, id='the-stroke'),
    pytest.param([-0.009, 0.209], None, id='within-the-margin'),
    pytest.param([0.0, 1.94], 'x = 1.94 m is beyond the 0.2 m stroke: is the position in mm?',
                 id='mm'),
    pytest.param([0.0, 0.25], 'x = 0.25 m is beyond the 0.2 m stroke: is the position in mm, '
                 "or the stroke not the cylinder's?", id='just-beyond'),
    pytest.param([-0.05, 0.1], "x = -0.05 m is before the start of the 0.2 m stroke: is the "
                 "position's zero at the chamber-1 end?", id='offset-zero'),
    pytest.param([np.nan, 0.1], None, id='nan-ignored'),
])
def test_position(positions, expected):
    assert plausibility.position_problem(LIMITS, positions) == expected


@pytest.mark.parametrize('noise, scale, expected', [
    pytest.param(20e-6, 1.0, None, id='the-double-at-rest'),
    pytest.param(20e-6, 1000.0, 'x changes by a median 10.5 mm from one sample to the next (at '
                 'most 1 mm): is the position in mm?', id='mm-at-rest'),
    pytest.param(0.0, 1000.0, None, id='mm-without-noise-is-for-the-bounds'),
])
def test_position_scatter(noise, scale, expected):
    # At x = 0 with noise, read by an ADC that clips at 0 (the double's).
    rest = np.abs(np.random.default_rng(1).normal(0.0, noise, 2000))
    assert plausibility.scatter_problem(LIMITS, scale * rest) == expected


def test_a_moving_piston_does_not_scatter():
    _, x, _ = step_response()
    assert plausibility.scatter_problem(LIMITS, x) is None


@pytest.mark.parametrize('pressures, expected', [
    pytest.param([ATMOSPHERE, 701.3e3], None, id='atmosphere-to-supply'),
    pytest.param([0.75 * ATMOSPHERE, 1.09 * 701.3e3], None, id='within-the-margins'),
    pytest.param([55e3, 300e3], 'chamber 2 reads 55 kPa absolute, below atmospheric (101 kPa): '
                 'are the pressures gauge, or not in Pa?', id='gauge'),
    pytest.param([1.0, 7.0], 'chamber 2 reads 0 kPa absolute, below atmospheric (101 kPa): '
                 'are the pressures gauge, or not in Pa?', id='bar'),
    pytest.param([ATMOSPHERE, 800e3], 'chamber 2 reads 800 kPa absolute, above the supply '
                 '(701 kPa absolute + 10%): is the supply the one set, and the pressure in Pa?',
                 id='above-supply'),
])
def test_pressure(pressures, expected):
    assert plausibility.pressure_problem(LIMITS, 2, pressures) == expected


def test_an_unknown_supply_is_bounded_by_the_highest():
    assert plausibility.pressure_problem(Limits(0.2), 1, [1.8e6]) is None
    assert 'above the supply (1701 kPa' in plausibility.pressure_problem(Limits(0.2), 1, [1.9e6])


@pytest.mark.parametrize('p1, p2, bad', [
    pytest.param(ATMOSPHERE, ATMOSPHERE + 5e3, [], id='vented'),
    pytest.param(np.nan, np.nan, [], id='no-pressures'),
    pytest.param(ATMOSPHERE, 0.0, [2], id='gauge-chamber-2'),
    pytest.param(300e3, ATMOSPHERE, [1], id='not-vented'),
])
def test_rest(p1, p2, bad):
    problems = plausibility.rest_problems(LIMITS, p1, p2)
    assert [int(p.split()[1]) for p in problems] == bad
    if p2 == 0.0:
        assert problems == ['chamber 2 reads 0 kPa absolute at rest (valve centred, vented), not '
                            'atmospheric (101 kPa +- 20 kPa): are the pressures gauge?']


@pytest.mark.parametrize('scale, cause', [
    pytest.param(1.0, None, id='consistent'),
    pytest.param(1.1, None, id='within-25-percent'),
    pytest.param(1000.0, 'is it in mm/s?', id='mm-per-s'),
    pytest.param(-1.0, "is its sign the position's", id='sign'),
    pytest.param(0.5, 'is it in m/s', id='half'),
])
def test_velocity(scale, cause):
    stamps, x, v = step_response()
    problem = plausibility.velocity_problem(stamps, x, scale * v)
    if cause is None:
        assert problem is None
    else:
        assert problem.startswith(f'velocity is {scale:.3g} times') and cause in problem, problem


def test_velocity_is_not_judged_at_rest_or_when_absent():
    stamps, x, v = step_response()
    rest = np.full(stamps.size, 0.05) + np.random.default_rng(1).normal(0.0, 20e-6, stamps.size)
    assert plausibility.velocity_problem(stamps, rest, 1000.0 * v) is None  # no motion to judge
    assert plausibility.velocity_problem(stamps, x, np.full(stamps.size, np.nan)) is None
    # A noisy transducer at rest (0.3 mm RMS: about 20 mm/s over 20 ms chunks) and a true zero
    # velocity: no travel to judge it by, so it is no "velocity is 0 times ..." (100 ms probe).
    probe = slice(0, 100)
    noisy = 0.05 + np.random.default_rng(2).normal(0.0, 0.3e-3, stamps.size)
    assert plausibility.velocity_problem(stamps[probe], noisy[probe],
                                         np.zeros(100)) is None


def test_stream_problems_gathers_one_line_per_problem():
    stamps, x, v = step_response()
    assert plausibility.stream_problems(LIMITS, stamps, x, v, (np.full(x.size, ATMOSPHERE),
                                                               None)) == []
    problems = plausibility.stream_problems(LIMITS, stamps, 1000.0 * x, 1000.0 * v,
                                            (x * 0 + 1e3, x * 0 + ATMOSPHERE))
    assert len(problems) == 2  # the position in mm (its velocity is not judged again), P1
    assert 'in mm?' in problems[0] and problems[1].startswith('chamber 1 reads 1 kPa')


MARGIN = plausibility.POSITION_MARGIN * LIMITS.stroke
FLOOR = plausibility.PRESSURE_FLOOR * ATMOSPHERE
CEILING = (1.0 + plausibility.SUPPLY_MARGIN) * LIMITS.supply_absolute


@pytest.mark.parametrize('position', [
    pytest.param(0.1, id='x-mid'), pytest.param(0.0, id='x-zero'),
    pytest.param(-MARGIN, id='x-margin-low'), pytest.param(-MARGIN - 1e-12, id='x-below-margin'),
    pytest.param(LIMITS.stroke + MARGIN, id='x-margin-high'),
    pytest.param(LIMITS.stroke + MARGIN + 1e-12, id='x-beyond-margin'),
    pytest.param(1.5 * LIMITS.stroke, id='x-1.5-strokes'), pytest.param(194.0, id='x-mm'),
    pytest.param(-0.05, id='x-offset'), pytest.param(np.nan, id='x-nan'),
    pytest.param(np.inf, id='x-inf'), pytest.param(-np.inf, id='x-minus-inf'),
])
@pytest.mark.parametrize('pressures', [
    pytest.param((ATMOSPHERE, 701.3e3), id='p-atmosphere-supply'),
    pytest.param((None, None), id='p-unpublished'), pytest.param((np.nan, None), id='p-nan'),
    pytest.param((0.0, 300e3), id='p-gauge-rest'), pytest.param((55e3, 1.0), id='p-gauge-bar'),
    pytest.param((FLOOR, CEILING), id='p-at-the-limits'),
    pytest.param((np.nextafter(FLOOR, 0.0), np.nextafter(CEILING, np.inf)), id='p-just-beyond'),
    pytest.param((ATMOSPHERE, 800e3), id='p-above-supply'), pytest.param((np.inf, -np.inf),
                                                                          id='p-inf'),
])
@pytest.mark.parametrize('limits', [LIMITS, Limits(0.2)], ids=['supply-known', 'supply-unknown'])
def test_one_reading_is_judged_as_a_stream_of_one(limits, position, pressures):
    """The scalar path says exactly what the array path says of one sample (same lines)."""
    expected = plausibility.stream_problems(
        limits, [0], [position], pressures=[None if p is None else [p] for p in pressures])
    assert plausibility.reading_problems(limits, position, pressures) == expected
