"""The confirmation run: the optimum's factors read back from analysis.json, and a confirmation
record compared with the surfaces' prediction and 95 % prediction interval at exactly its
factors."""

import json

import pytest
import statsmodels.formula.api as smf

from pneu_analysis import analysis, analyze, confirmation, stats
from pneu_analysis.design import paper_factors
from pneu_analysis.trials import read_trials

NAMES = ['m', 'Ps', 'd']
PAPER_PATH = analyze.config_path('paper_table4.csv')
PAPER = read_trials(PAPER_PATH, NAMES)[0]
FACTORS = {'m': 7.0, 'Ps': 0.5, 'd': 0.04}
MEASURED = {'Ts': 2.0, 'OS': 9.0, 'ITAE': None, 'Fmax': 900.0}


def record(tmp_path, **changes):
    path = tmp_path / 'confirmation.json'
    path.write_text(json.dumps({'trial': 28, 'factors': FACTORS, 'status': 'ok',
                                'measured': MEASURED, **changes}))
    return path


def direct_prediction(response, factors):
    """The quadratic model fitted directly in actual units (the same model as the coded RSM)."""
    fit = smf.ols(f'{response} ~ m + Ps + d + I(m**2) + I(Ps**2) + I(d**2) + m:Ps + m:d + Ps:d',
                  data=PAPER).fit()
    frame = fit.get_prediction(dict(factors.items())).summary_frame(alpha=0.05)
    return float(frame['mean'].iloc[0]), [float(frame['obs_ci_lower'].iloc[0]),
                                          float(frame['obs_ci_upper'].iloc[0])]


def test_a_confirmation_is_predicted_at_exactly_its_factors(tmp_path):
    entry = confirmation.read_confirmation(record(tmp_path), NAMES)
    result = analysis.analyse(PAPER, paper_factors(), [], confirmation_record=entry)['confirmation']
    assert (result['trial'], result['status'], result['factors']) == (28, 'ok', FACTORS)
    for response, measured in MEASURED.items():
        got = result['responses'][response]
        predicted, interval = direct_prediction(response, FACTORS)
        assert got['predicted'] == pytest.approx(predicted, rel=1e-9)
        assert got['prediction_interval_95'] == pytest.approx(interval, rel=1e-9)
        assert got['measured'] == measured
        expected = None if measured is None else interval[0] <= measured <= interval[1]
        assert got['inside_interval'] is expected
    assert result['responses']['OS']['inside_interval'] is False  # 9 % against about 4 %
    assert result['warnings'] == []


@pytest.mark.slow  # two whole analyses with their figures
def test_the_optimum_s_factors_round_trip_through_analysis_json(tmp_path, capsys):
    """The experiment reads the optimum's factors from analysis.json, runs them, and the
    analysis of its record predicts exactly what the optimum predicted."""
    out = tmp_path / 'out'
    assert analyze.main(['--table', str(PAPER_PATH), '--out', str(out), '--paper', 'none']) == 0
    analysis = json.loads((out / 'analysis.json').read_text())
    factors = confirmation.optimum_factors(out / 'analysis.json')
    assert factors == analysis['optimum']['actual']
    measured = {r: v['predicted'] for r, v in analysis['optimum']['responses'].items()}
    path = record(tmp_path, factors=factors, measured=measured)
    capsys.readouterr()
    assert analyze.main(['--table', str(PAPER_PATH), '--out', str(out), '--paper', 'none',
                         '--confirmation', str(path)]) == 0
    result = json.loads((out / 'analysis.json').read_text())['confirmation']
    for response, entry in result['responses'].items():
        optimum = analysis['optimum']['responses'][response]
        assert entry['predicted'] == pytest.approx(optimum['predicted'], rel=1e-9)
        assert entry['prediction_interval_95'] == pytest.approx(
            optimum['prediction_interval_95'], rel=1e-9)
        assert entry['inside_interval'] is True
    html = (out / 'report.html').read_text()
    assert 'Confirmation run (trial 28, ok)' in html and '<th>95 % PI low</th>' in html
    assert 'confirmation run (trial 28, ok):' in capsys.readouterr().out


def test_an_analysis_without_an_optimum_says_so(tmp_path):
    path = tmp_path / 'analysis.json'
    path.write_text(json.dumps({'optimum': None, 'skipped': {'Ts': 'too small'}}))
    with pytest.raises(ValueError, match=f'{path}: no desirability optimum'):
        confirmation.optimum_factors(path)


def test_a_confirmation_outside_the_design_is_flagged(tmp_path):
    entry = confirmation.read_confirmation(
        record(tmp_path, factors={'m': 12.0, 'Ps': 0.5, 'd': 0.04}, status='not_settled'), NAMES)
    surfaces = {'Ts': stats.response_surface(PAPER, paper_factors(), 'Ts')}
    result = confirmation.compare(entry, surfaces, paper_factors())
    assert set(result['responses']) == {'Ts'}
    assert result['warnings'] == [
        "no response surface for ['OS', 'Fmax']: measured but not predicted",
        "factors ['m'] lie outside the design's range: the prediction extrapolates",
        "the confirmation trial's status is 'not_settled'"]


@pytest.mark.parametrize('changes, needle', [
    pytest.param({'factors': {'m': 7.0, 'Ps': 0.5}}, "factors must give exactly ['m', 'Ps', 'd']",
                 id='factor-missing'),
    pytest.param({'factors': {**FACTORS, 'd': 'wide'}}, "factors.d = 'wide' must be a finite",
                 id='factor-text'),
    pytest.param({'trial': 2.5}, 'trial = 2.5 must be a whole number', id='trial-2.5'),
    pytest.param({'measured': {**MEASURED, 'OS': -1.0}},
                 'measured.OS: OS = -1 % is impossible', id='impossible-OS'),
    pytest.param({'measured': {'Speed': 1.0}}, 'measured must map responses', id='not-a-response'),
    pytest.param({'extra': 1}, "expected an object with exactly ['factors', 'measured', "
                 "'status', 'trial']", id='unknown-key'),
])
def test_bad_confirmation_files_are_rejected_clearly(tmp_path, capsys, changes, needle):
    path = record(tmp_path, **changes)
    assert analyze.main(['--table', str(PAPER_PATH), '--out', str(tmp_path / 'out'),
                         '--confirmation', str(path)]) == 2
    error = capsys.readouterr().err
    assert error.startswith(f'analyze: {path}: ') and needle in error
    assert not (tmp_path / 'out').exists()


def test_a_confirmation_file_that_is_not_json_is_named(tmp_path):
    path = tmp_path / 'confirmation.json'
    path.write_bytes(b'\x89PNG\r\n')
    with pytest.raises(ValueError, match='confirmation.json: not a JSON file'):
        confirmation.read_confirmation(path, NAMES)
