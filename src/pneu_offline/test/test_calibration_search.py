"""The global stage's pieces and the identifiability report (issue 18), on synthetic inputs."""

import math

import numpy as np
import pytest

from pneu_offline.calibration.fit import UNDETERMINED, _covariance, identifiability
from pneu_offline.calibration.search import latin_hypercube, soft_l1_cost


@pytest.mark.parametrize('seed', [0, 1, 2], ids=['seed-0', 'seed-1', 'seed-2'])
def test_the_latin_hypercube_puts_one_point_in_each_stratum(seed):
    points = latin_hypercube(24, 3, np.random.default_rng(seed))
    assert points.shape == (24, 3) and np.all((points >= 0.0) & (points < 1.0))
    for column in points.T:
        assert sorted(np.floor(column * 24).astype(int)) == list(range(24))


def test_the_soft_l1_cost_is_scipys():
    # Quadratic (0.5 r^2) far inside f_scale, linear (f_scale |r|) far beyond; exact to 1e-12.
    assert soft_l1_cost(np.array([1e-4]), 3.0) == pytest.approx(0.5e-8, rel=1e-6)
    assert soft_l1_cost(np.array([3e4]), 3.0) == pytest.approx(9.0 * (1e4 - 1.0), rel=1e-6)


def test_two_parameters_that_trade_off_are_named_as_undetermined():
    # Columns: f1 and Fk with the same effect (only their sum is seen), C on its own.
    rng = np.random.default_rng(3)
    shared, own = rng.normal(size=1000), rng.normal(size=1000)
    jacobian = np.column_stack([shared, shared * (1.0 + 1e-7), own]) * 100.0
    report = identifiability(jacobian, 1.0, ['viscous_friction', 'coulomb_friction',
                                             'sonic_conductance'])
    assert not report['identified']
    assert len(report['undetermined']) == 1, report['undetermined']
    sentence = report['undetermined'][0]
    assert sentence.startswith('viscous_friction and coulomb_friction trade off'), sentence
    assert 'sonic_conductance' not in sentence
    assert report['direction_errors'][-1] > UNDETERMINED
    assert report['singular_values'] == sorted(report['singular_values'], reverse=True)


def test_well_separated_parameters_are_identified():
    jacobian = np.random.default_rng(4).normal(size=(1000, 3)) * 100.0
    report = identifiability(jacobian, 1.0, ['a', 'b', 'c'])
    assert report['identified'] and report['undetermined'] == []
    assert max(report['direction_errors']) < UNDETERMINED


def test_a_parameter_without_effect_voids_only_its_own_error():
    # The middle column is zero (a parameter the trials cannot inform): its error is inf, while
    # the other two keep the errors of the problem without it (exact to 1e-9).
    rng = np.random.default_rng(5)
    jacobian = np.column_stack([rng.normal(size=500), np.zeros(500), rng.normal(size=500)]) * 10.0
    scale = np.array([2.0, 1.0, 3.0])
    errors, covariance, identifiable = _covariance(jacobian, 1.0, scale, np.ones(3, dtype=bool))
    kept = [0, 2]
    reduced = np.linalg.inv(jacobian[:, kept].T @ jacobian[:, kept])
    np.testing.assert_allclose(errors[kept], np.sqrt(np.diag(reduced)) * scale[kept], rtol=1e-9)
    assert errors[1] == math.inf and not identifiable
    assert np.isnan(covariance[1]).all() and np.isnan(covariance[:, 1]).all()
