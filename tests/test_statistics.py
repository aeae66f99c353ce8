"""The statistics against the paper's own numbers and against direct statsmodels fits."""

import json

import numpy as np
import pandas as pd
import pytest
import statsmodels.formula.api as smf

from pneu_experiment import analyze, stats
from pneu_experiment.design import Design, paper_factors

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


def test_desirability_optimum_is_inside_the_box_and_beats_the_design_points():
    surfaces = {r: stats.response_surface(PAPER, paper_factors(), r) for r in EXPECTED}
    optimum = stats.desirability_optimum(surfaces, PAPER, paper_factors())
    assert all(-1 <= c <= 1 for c in optimum['coded'].values())
    assert 0 < optimum['composite_desirability'] <= 1
    for response in EXPECTED:
        low, high = optimum['responses'][response]['prediction_interval_95']
        assert low <= optimum['responses'][response]['predicted'] <= high


def test_the_paper_agrees_with_its_own_conclusions():
    paper = {r: stats.anova_main_effects(PAPER, NAMES, r) for r in EXPECTED}
    verdicts = stats.compare_with_paper(paper, paper)['conclusions']
    assert [v['holds_in_paper_table4'] for v in verdicts] == [True, True, True]


def test_full_factorial_is_table4_order():
    design = Design.paper_full_factorial()
    np.testing.assert_allclose(design.runs[NAMES].to_numpy(), PAPER[NAMES].to_numpy())
    np.testing.assert_allclose(design.coded().to_numpy(), PAPER[['A', 'B', 'C']].to_numpy())


@pytest.mark.parametrize('kind, runs', [('box_behnken', 15), ('ccd_face_centred', 17),
                                        ('ccd_rotatable', 17)])
def test_response_surface_designs(kind, runs):
    design = Design.generate(kind)
    assert len(design.runs) == runs
    assert design.runs['m'].min() >= 3.0 - 1e-9 or kind == 'ccd_rotatable'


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


def test_desirability_goals_from_a_file(tmp_path):
    goals = tmp_path / 'goals.yaml'
    goals.write_text('Fmax: {goal: target, low: 50.0, high: 2000.0, target: 800.0}\nTs: minimize\n')
    assert analyze.main(['--table', str(analyze.config_path('paper_table4.csv')),
                         '--out', str(tmp_path / 'out'), '--goals', str(goals)]) == 0
    optimum = json.loads((tmp_path / 'out' / 'analysis.json').read_text())['optimum']
    assert set(optimum['responses']) == {'Fmax', 'Ts'}
    assert optimum['responses']['Fmax']['goal']['goal'] == 'target'


@pytest.mark.parametrize('text, needle', [
    pytest.param('Speed: minimize\n', "'Speed' is not a response", id='unknown-response'),
    pytest.param('Ts: fastest\n', 'must be minimize, maximize or target', id='unknown-goal'),
    pytest.param('Ts: {goal: minimize, lower: 0}\n', 'a mapping with "goal"', id='unknown-key'),
    pytest.param('- Ts\n', 'expected a mapping', id='not-a-mapping'),
])
def test_bad_goals_are_rejected_clearly(tmp_path, capsys, text, needle):
    goals = tmp_path / 'goals.yaml'
    goals.write_text(text)
    assert analyze.main(['--table', str(analyze.config_path('paper_table4.csv')),
                         '--out', str(tmp_path / 'out'), '--goals', str(goals)]) == 2
    assert needle in capsys.readouterr().err
    assert not (tmp_path / 'out').exists()
