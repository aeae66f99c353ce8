"""The statistics against the paper's own numbers and against direct statsmodels fits."""

import itertools
import json
import math

import numpy as np
import pandas as pd
import pytest
import statsmodels.formula.api as smf
from statsmodels.stats.anova import anova_lm

from pneu_analysis import analyze, desirability, stats
from pneu_analysis.design import Design, paper_factors

PAPER = pd.read_csv(analyze.config_path('paper_table4.csv'))
NAMES = ['m', 'Ps', 'd']
# ../shared/paper/README.md: SS per source (m, Ps, d, error, total) and R-sq, recomputed.
EXPECTED = {
    'Ts': ((12.1086, 11.7774, 0.4053, 0.6682, 24.9595), 0.9732),
    'OS': ((28.2483, 76.9777, 4.7622, 4.0121, 114.0003), 0.9648),
    'ITAE': ((0.005638, 0.007763, 0.000625, 0.008191, 0.022217), 0.6313),
    'Fmax': ((345.34, 1139516, 2486934, 607608, 4234404), 0.8565),
}


# The README prints the sums to 4-6 significant digits (0.000625 for 0.00062489): agreement to
# 4 significant digits is a relative difference below 5e-4.
FOUR_DIGITS = 5e-4


@pytest.mark.parametrize('response', list(EXPECTED))
def test_paper_anova_reproduces_the_recomputed_tables(response):
    result = stats.anova_main_effects(PAPER, NAMES, response)
    sums, r_squared = EXPECTED[response]
    got = [row['ss'] for row in result['rows']]
    for value, expected in zip(got, sums, strict=True):
        assert value == pytest.approx(expected, rel=FOUR_DIGITS)
    assert [row['source'] for row in result['rows']] == ['m', 'Ps', 'd', 'error', 'total']
    assert [row['df'] for row in result['rows']] == [2, 2, 2, 20, 26]
    assert round(result['r_squared'], 4) == r_squared
    total = sum(row['contribution_pct'] for row in result['rows'][:4])
    assert total == pytest.approx(100.0, abs=1e-9)


def test_contributions_do_not_depend_on_the_factor_order_when_trials_are_missing():
    """A full factorial with failed trials excluded is no longer orthogonal: sequential SS
    would give d 40.9 % in the order (m, Ps, d) and 37.9 % in (d, Ps, m). Type II does not."""
    unbalanced = PAPER.drop(index=[2, 13, 24])
    forward = stats.contributions(stats.anova_main_effects(unbalanced, NAMES, 'Fmax'))
    backward = stats.contributions(stats.anova_main_effects(unbalanced, NAMES[::-1], 'Fmax'))
    for factor in NAMES:
        assert forward[factor] == pytest.approx(backward[factor], rel=1e-12), factor


def test_table5_f_and_p_as_printed():
    rows = {r['source']: r for r in stats.anova_main_effects(PAPER, NAMES, 'Ts')['rows']}
    assert round(rows['m']['f'], 2) == 181.20
    assert round(rows['Ps']['f'], 2) == 176.24
    assert round(rows['d']['f'], 2) == 6.06
    assert round(rows['d']['p'], 3) == 0.009


def test_rsm_matches_a_direct_quadratic_fit_in_actual_units():
    surface = stats.response_surface(PAPER, paper_factors(), 'Ts')
    direct = smf.ols('Ts ~ m + Ps + d + I(m**2) + I(Ps**2) + I(d**2) + m:Ps + m:d + Ps:d',
                     data=PAPER).fit()
    assert surface['summary']['r_squared'] == pytest.approx(direct.rsquared, rel=1e-10)
    assert surface['summary']['S'] == pytest.approx(np.sqrt(direct.mse_resid), rel=1e-10)
    influence = direct.get_influence().hat_matrix_diag
    press = np.sum((direct.resid / (1 - influence)) ** 2)
    assert surface['summary']['press'] == pytest.approx(press, rel=1e-9)
    groups = {row['source']: row for row in surface['anova']}
    assert groups['Model']['ss'] + groups['Error']['ss'] == pytest.approx(
        groups['Total']['ss'], rel=1e-12)
    assert groups['Error']['df'] == 17
    assert surface['stationary_point']['kind'] in ('maximum', 'minimum', 'saddle')


def test_lack_of_fit_appears_with_replicates():
    doubled = pd.concat([PAPER, PAPER.assign(Ts=PAPER['Ts'] * 1.01)], ignore_index=True)
    rows = {r['source']: r for r in stats.response_surface(doubled, paper_factors(),
                                                           'Ts')['anova']}
    assert rows['Pure Error']['df'] == 27
    assert rows['Lack-of-Fit']['df'] == rows['Error']['df'] - 27
    assert rows['Lack-of-Fit']['p'] is not None


def derringer_suich(value, goal):
    """Derringer and Suich (1980), J. Qual. Technol. 12, 214-219, Eqs. (1)-(3), written out
    independently of stats.py (``value`` a number or an array)."""
    value = np.asarray(value, dtype=float)
    low, high, weight = goal['low'], goal['high'], goal['weight']
    with np.errstate(invalid='ignore'):  # np.select evaluates every branch, even out of range
        if goal['goal'] == 'maximize':
            d = np.select([value <= low, value >= high], [0.0, 1.0],
                          ((value - low) / (high - low)) ** weight)
        elif goal['goal'] == 'minimize':
            d = np.select([value <= low, value >= high], [1.0, 0.0],
                          ((high - value) / (high - low)) ** weight)
        else:
            target = goal['target']
            d = np.select([(value < low) | (value > high), value <= target],
                          [0.0, ((value - low) / (target - low)) ** weight],
                          ((high - value) / (high - target)) ** weight)
    return d if d.ndim else float(d)


def composite_on_grid(surfaces, goals, coded):
    """Composite desirability (prod d_i^r_i)^(1/sum r_i) at coded points (n x 3), the surfaces
    evaluated through statsmodels' own predict."""
    frame = pd.DataFrame(coded, columns=['x0', 'x1', 'x2'])
    total = np.zeros(len(frame))
    for response, goal in goals.items():
        values = np.asarray(surfaces[response]['_model'].predict(frame))
        d = derringer_suich(values, goal)
        with np.errstate(divide='ignore'):
            total += goal['importance'] * np.log(d)
    return np.exp(total / sum(g['importance'] for g in goals.values()))


SURFACES = {r: stats.response_surface(PAPER, paper_factors(), r) for r in EXPECTED}
DESIGN_POINTS = np.array(list(itertools.product((-1.0, 0.0, 1.0), repeat=3)))
# 21 points per coded axis (steps of 0.1): finer than the optimiser needs to beat
DENSE = np.array(list(itertools.product(np.linspace(-1.0, 1.0, 21), repeat=3)))


@pytest.mark.parametrize('goals', [
    pytest.param(None, id='default-goals'),
    pytest.param({'Ts': {'goal': 'minimize', 'weight': 2.0, 'importance': 3.0},
                  'Fmax': {'goal': 'target', 'low': 100.0, 'high': 1000.0, 'target': 600.0,
                           'weight': 0.5}}, id='weights-importance-target'),
])
def test_desirability_optimum_is_inside_the_box_and_beats_the_design_points(goals):
    optimum = desirability.desirability_optimum(SURFACES, PAPER, paper_factors(), goals)
    complete = {r: v['goal'] for r, v in optimum['responses'].items()}
    coded = np.array([optimum['coded'][n] for n in NAMES])
    assert np.all(np.abs(coded) <= 1.0)
    # Each d and D follow from the predicted values by Derringer-Suich's formulas.
    for response, entry in optimum['responses'].items():
        assert entry['desirability'] == pytest.approx(
            derringer_suich(entry['predicted'], complete[response]), rel=1e-12)
        low, high = entry['prediction_interval_95']
        assert low <= entry['predicted'] <= high
    importance = sum(g['importance'] for g in complete.values())
    expected = np.prod([v['desirability'] ** (complete[r]['importance'] / importance)
                        for r, v in optimum['responses'].items()])
    assert optimum['composite_desirability'] == pytest.approx(expected, rel=1e-9)
    assert optimum['composite_desirability'] == pytest.approx(
        composite_on_grid(SURFACES, complete, coded[None, :])[0], rel=1e-9)
    # Better than every design point, and no point of a 0.1-step grid beats it.
    assert optimum['composite_desirability'] > composite_on_grid(SURFACES, complete,
                                                                 DESIGN_POINTS).max()
    assert optimum['composite_desirability'] >= composite_on_grid(SURFACES, complete,
                                                                  DENSE).max() - 1e-9


@pytest.mark.parametrize('value, goal, expected', [
    pytest.param(1.5, {'goal': 'minimize', 'low': 1.0, 'high': 3.0, 'weight': 1.0}, 0.75,
                 id='minimize'),
    pytest.param(1.5, {'goal': 'minimize', 'low': 1.0, 'high': 3.0, 'weight': 2.0}, 0.5625,
                 id='minimize-weight-2'),
    pytest.param(0.5, {'goal': 'minimize', 'low': 1.0, 'high': 3.0, 'weight': 2.0}, 1.0,
                 id='minimize-below-low'),
    pytest.param(2.5, {'goal': 'maximize', 'low': 1.0, 'high': 3.0, 'weight': 0.5},
                 math.sqrt(0.75), id='maximize-weight-half'),
    pytest.param(3.5, {'goal': 'maximize', 'low': 1.0, 'high': 3.0, 'weight': 1.0}, 1.0,
                 id='maximize-above-high'),
    pytest.param(1.5, {'goal': 'target', 'low': 1.0, 'high': 4.0, 'target': 2.0,
                       'weight': 3.0}, 0.125, id='target-below'),
    pytest.param(3.0, {'goal': 'target', 'low': 1.0, 'high': 4.0, 'target': 2.0,
                       'weight': 1.0}, 0.5, id='target-above'),
    pytest.param(4.5, {'goal': 'target', 'low': 1.0, 'high': 4.0, 'target': 2.0,
                       'weight': 1.0}, 0.0, id='target-outside'),
])
def test_desirability_values_by_hand(value, goal, expected):
    """Derringer-Suich d worked out by hand (e.g. ((3 - 1.5) / (3 - 1))^2 = 0.5625)."""
    assert desirability.desirability(value, goal) == pytest.approx(expected, abs=1e-15)
    assert derringer_suich(value, goal) == pytest.approx(expected, abs=1e-15)


@pytest.mark.parametrize('response', list(EXPECTED))
def test_anova_mean_squares_are_statsmodels_own(response):
    """MS = SS / DF of each source, against statsmodels' anova_lm of the same model."""
    rows = {r['source']: r for r in stats.anova_main_effects(PAPER, NAMES, response)['rows']}
    data = PAPER[[*NAMES, response]]  # without Table 4's column C, which patsy reads as C()
    direct = anova_lm(smf.ols(f'{response} ~ C(m) + C(Ps) + C(d)', data=data).fit(), typ=1)
    for source, label in (('m', 'C(m)'), ('Ps', 'C(Ps)'), ('d', 'C(d)'), ('error', 'Residual')):
        assert rows[source]['ms'] == pytest.approx(direct.loc[label, 'mean_sq'], rel=1e-12)
        assert rows[source]['df'] == direct.loc[label, 'df']
    assert rows['m']['f'] == pytest.approx(direct.loc['C(m)', 'F'], rel=1e-12)


def test_rsm_anova_mean_squares_and_group_f_tests():
    """The RSM ANOVA's MS column, and each group's F against statsmodels' F test of that group's
    coefficients being zero (Minitab's adjusted SS of a group is that extra sum of squares)."""
    surface = stats.response_surface(PAPER, paper_factors(), 'Ts')
    rows = {row['source']: row for row in surface['anova']}
    coded = pd.DataFrame({f'x{i}': (PAPER[f.name] - stats.linear_coding(f)[0])
                          / stats.linear_coding(f)[1] for i, f in enumerate(paper_factors())})
    coded['y'] = PAPER['Ts']
    direct = smf.ols('y ~ x0 + x1 + x2 + I(x0 ** 2) + I(x1 ** 2) + I(x2 ** 2) + x0:x1 + x0:x2 '
                     '+ x1:x2', data=coded).fit()
    assert rows['Error']['ms'] == pytest.approx(direct.mse_resid, rel=1e-10)
    assert rows['Model']['ms'] == pytest.approx(direct.ess / direct.df_model, rel=1e-10)
    assert rows['Model']['f'] == pytest.approx(direct.fvalue, rel=1e-10)
    for group, hypothesis in (('Linear', 'x0 = 0, x1 = 0, x2 = 0'),
                              ('Square', 'I(x0 ** 2) = 0, I(x1 ** 2) = 0, I(x2 ** 2) = 0'),
                              ('2-Way Interaction', 'x0:x1 = 0, x0:x2 = 0, x1:x2 = 0')):
        test = direct.f_test(hypothesis)
        assert rows[group]['f'] == pytest.approx(float(test.fvalue), rel=1e-9)
        assert rows[group]['ms'] == pytest.approx(float(test.fvalue) * direct.mse_resid,
                                                  rel=1e-9)
        assert rows[group]['p'] == pytest.approx(float(test.pvalue), rel=1e-6)
    single = direct.t_test('x0 = 0')
    assert rows['  m']['f'] == pytest.approx(float(np.squeeze(single.tvalue)) ** 2, rel=1e-9)


def test_the_paper_agrees_with_its_own_conclusions():
    paper = {r: stats.anova_main_effects(PAPER, NAMES, r) for r in EXPECTED}
    verdicts = stats.compare_with_paper(paper, paper)['conclusions']
    assert [v['holds_in_paper_table4'] for v in verdicts] == [True, True, True]


def test_full_factorial_is_table4_order():
    design = Design.paper_full_factorial()
    np.testing.assert_allclose(design.runs[NAMES].to_numpy(), PAPER[NAMES].to_numpy())
    np.testing.assert_allclose(design.coded().to_numpy(), PAPER[['A', 'B', 'C']].to_numpy())


ALPHA = 8 ** 0.25  # a rotatable CCD's axial distance, (2^k)^(1/4) for k = 3 factors


@pytest.mark.parametrize('kind, coded_levels, runs', [
    pytest.param('box_behnken', (-1.0, 0.0, 1.0), (12, 0, 3), id='box_behnken'),
    pytest.param('ccd_face_centred', (-1.0, 0.0, 1.0), (8, 6, 3), id='ccd_face_centred'),
    pytest.param('ccd_rotatable', (-ALPHA, -1.0, 0.0, 1.0, ALPHA), (8, 6, 3), id='ccd_rotatable'),
])
def test_response_surface_designs(kind, coded_levels, runs):
    """Run counts (edge or corner points, axial points, centre points) and each factor's levels;
    the rotatable design's axial points extrapolate with the outer segment's slope (for m,
    5 - 1.682 x 2 kg and 5 + 1.682 x 5 kg)."""
    design = Design.generate(kind)
    coded = design.coded().to_numpy()
    for column in coded.T:
        np.testing.assert_allclose(sorted(set(np.round(column, 9))), coded_levels, atol=1e-9)
    distance = np.sum(np.abs(coded) > 1e-9, axis=1)
    centre, axial = distance == 0, (distance == 1)
    assert (len(coded) - centre.sum() - axial.sum(), axial.sum(), centre.sum()) == runs
    for factor in paper_factors():
        low = factor.centre - coded_levels[-1] * (factor.centre - factor.low)
        high = factor.centre + coded_levels[-1] * (factor.high - factor.centre)
        assert design.runs[factor.name].min() == pytest.approx(low, rel=1e-9)
        assert design.runs[factor.name].max() == pytest.approx(high, rel=1e-9)


@pytest.mark.slow  # a whole analysis with its figures
def test_analyze_cli_on_the_paper_table(tmp_path, capsys):
    assert analyze.main(['--table', str(analyze.config_path('paper_table4.csv')),
                         '--out', str(tmp_path)]) == 0
    result = json.loads((tmp_path / 'analysis.json').read_text())
    rows = result['anova_main_effects']['Ts']['rows']
    assert {r['source'] for r in rows} == {'m', 'Ps', 'd', 'error', 'total'}
    assert set(rows[0]) == {'source', 'df', 'ss', 'ms', 'f', 'p', 'contribution_pct'}
    assert 'rsm' in result and 'optimum' in result
    assert (tmp_path / 'report.html').exists()
    assert len(list((tmp_path / 'figures').glob('surface_*.png'))) == 12
    assert 'paper conclusion (i)' in capsys.readouterr().out


# Table 4 trial = 9 (m level) + 3 (Ps level) + (d level) + 1, levels 0-2.
LATIN_SQUARE = [9 * a + 3 * b + (a + b) % 3 + 1 for a in range(3) for b in range(3)]
CONFOUNDED = [9 * a + 3 * b + b + 1 for a in range(3) for b in range(3)]  # d level = Ps level


@pytest.mark.parametrize('trials, reason', [
    pytest.param([1, 27], 'cannot fit', id='2-runs'),
    pytest.param(LATIN_SQUARE, 'cannot fit', id='latin-square'),
    pytest.param(CONFOUNDED, 'confounds', id='Ps-confounded-with-d'),
])
def test_a_design_too_small_for_a_model_loses_that_model_only(tmp_path, capsys, trials, reason):
    """2 runs fit no model; a 9-run Latin square (3^(3-1) fraction) fits the main-effects
    ANOVA (2 error DF) but not the 10-term quadratic; a fraction that sets d's level to Ps's
    fits neither. What cannot be fitted is named, the rest is written."""
    table = PAPER[PAPER['trial'].isin(trials)].assign(status='ok')
    table[['trial', *NAMES, 'Ts', 'OS', 'ITAE', 'Fmax', 'status']].to_csv(
        tmp_path / 'trials.csv', index=False)
    with pytest.warns(UserWarning, match=reason):
        status = analyze.main(['--table', str(tmp_path / 'trials.csv'), '--out',
                               str(tmp_path / 'out')])
    assert status == 0
    result = json.loads((tmp_path / 'out' / 'analysis.json').read_text())
    assert set(result['skipped']) == {'Ts', 'OS', 'ITAE', 'Fmax'}
    assert result['rsm'] == {} and result['optimum'] is None
    verdicts = result['comparison']['conclusions']
    assert [v['holds_in_paper_table4'] for v in verdicts] == [True, True, True]
    if trials != LATIN_SQUARE:
        assert result['anova_main_effects'] == {}
        assert [v['holds_on_rig'] for v in verdicts] == [None, None, None]
        assert 'not tested' in capsys.readouterr().out
    else:
        assert set(result['anova_main_effects']) == {'Ts', 'OS', 'ITAE', 'Fmax'}
        assert 'quadratic' in result['skipped']['Ts']
    assert 'main_effects.png' in (tmp_path / 'out' / 'report.html').read_text()


@pytest.mark.slow  # a whole analysis with its figures
def test_desirability_goals_from_a_file(tmp_path):
    goals = tmp_path / 'goals.yaml'
    goals.write_text('Fmax: {goal: target, low: 50.0, high: 2000.0, target: 800.0}\nTs: minimize\n')
    assert analyze.main(['--table', str(analyze.config_path('paper_table4.csv')),
                         '--out', str(tmp_path / 'out'), '--goals', str(goals)]) == 0
    optimum = json.loads((tmp_path / 'out' / 'analysis.json').read_text())['optimum']
    assert set(optimum['responses']) == {'Fmax', 'Ts'}
    assert optimum['responses']['Fmax']['goal']['goal'] == 'target'


def test_the_shipped_goals_file_is_valid():
    """The README's example (src/pneu_analysis/config/goals.yaml) must be a valid goals file."""
    goals = analyze.read_goals(analyze.config_path('goals.yaml'))
    assert goals['Ts'] == {'goal': 'minimize'}
    assert goals['Fmax'] == {'goal': 'target', 'low': 50.0, 'high': 400.0, 'target': 200.0,
                             'importance': 2.0}


@pytest.mark.parametrize('text, needle', [
    pytest.param('Speed: minimize\n', "'Speed' is not a response", id='unknown-response'),
    pytest.param('Ts: fastest\n', 'must be minimize, maximize or target', id='unknown-goal'),
    pytest.param('Ts: {goal: minimize, lower: 0}\n', 'a mapping with "goal"', id='unknown-key'),
    pytest.param('- Ts\n', 'expected a mapping', id='not-a-mapping'),
    pytest.param('Fmax: {goal: target, low: 50.0, high: 400.0, target: 50.0}\n',
                 'Fmax: the target must lie strictly between low and high, got low = 50.0, '
                 'target = 50.0, high = 400.0', id='target-equals-low'),
    pytest.param('Fmax: {goal: target, low: 50.0, high: 400.0, target: 500.0}\n',
                 'Fmax: the target must lie strictly between low and high', id='target-outside'),
    pytest.param('Ts: {goal: minimize, low: 3.0, high: 1.0}\n',
                 'Ts: desirability needs low < high, got low = 3.0, high = 1.0',
                 id='low-above-high'),
    pytest.param('Ts: {goal: minimize, low: 5.0}\n',
                 'Ts: desirability needs low < high, got low = 5.0, high = 4.17 (a bound not given '
                 'is the observed range, 0.69 to 4.17)', id='low-above-the-observed-range'),
    pytest.param('Ts: {goal: minimize, weight: 0}\n', 'Ts: weight = 0 must be positive',
                 id='zero-weight'),
    pytest.param('OS: {goal: minimize, importance: -1}\n', 'OS: importance = -1 must be positive',
                 id='negative-importance'),
    pytest.param('OS: {goal: minimize, weight: .nan}\n', 'OS: weight = nan must be a finite',
                 id='nan-weight'),
    pytest.param('OS: {goal: minimize, high: big}\n', "OS: high = 'big' must be a finite number",
                 id='text-bound'),
    pytest.param('Ts: {goal: minimize, target: 1.0}\n', 'Ts: a minimize goal takes no target',
                 id='target-of-a-minimize-goal'),
    pytest.param('Ts: [minimize\n', 'not a YAML file of desirability goals', id='not-yaml'),
])
def test_bad_goals_are_rejected_clearly(tmp_path, capsys, text, needle):
    goals = tmp_path / 'goals.yaml'
    goals.write_text(text)
    assert analyze.main(['--table', str(analyze.config_path('paper_table4.csv')),
                         '--out', str(tmp_path / 'out'), '--goals', str(goals)]) == 2
    error = capsys.readouterr().err
    assert needle in error
    assert f'analyze: {goals}: ' in error
    assert not (tmp_path / 'out').exists()


@pytest.mark.slow  # a whole analysis with its figures
def test_an_optimum_that_predicts_the_impossible_is_flagged(tmp_path, capsys):
    """Settling times lowered towards 0 s make the quadratic surface dip below zero inside the
    box; the optimum that minimizes Ts lands there, and says so."""
    table = PAPER.assign(Ts=PAPER['Ts'] - 0.68)
    optimum = desirability.desirability_optimum(
        {'Ts': stats.response_surface(table, paper_factors(), 'Ts')}, table, paper_factors(),
        {'Ts': 'minimize'})
    predicted = optimum['responses']['Ts']['predicted']
    assert predicted < 0
    assert optimum['warnings'] == [f'the optimum predicts Ts = {predicted:.4g} s is impossible: a '
                                   'settling time is counted from the step, so it cannot be '
                                   'negative; the surface extrapolates there, so this optimum '
                                   'cannot be trusted']
    path = tmp_path / 'trials.csv'
    table.to_csv(path, index=False)
    goals = tmp_path / 'goals.yaml'
    goals.write_text('Ts: minimize\n')
    with pytest.warns(UserWarning, match='the optimum predicts Ts = -'):
        assert analyze.main(['--table', str(path), '--out', str(tmp_path / 'out'), '--goals',
                             str(goals), '--paper', 'none']) == 0
    analysis = json.loads((tmp_path / 'out' / 'analysis.json').read_text())
    assert analysis['optimum']['warnings'] == optimum['warnings']
    assert 'WARNING: the optimum predicts Ts = -' in capsys.readouterr().out
    assert 'WARNING: the optimum predicts Ts = -' in (tmp_path / 'out' / 'report.html').read_text()
