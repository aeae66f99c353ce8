"""Bad trial tables: a clear error naming file, row/column and problem; nothing overwritten."""

import pandas as pd
import pytest

from pneu_experiment import analyze

PAPER = pd.read_csv(analyze.config_path('paper_table4.csv'))


def broken(table_path, change):
    table = PAPER.copy()
    table = change(table)
    table.to_csv(table_path, index=False)


CASES = [
    pytest.param(lambda t: t.drop(columns=['Ts']), "missing column(s) ['Ts']", id='missing'),
    pytest.param(lambda t: t.rename(columns={'OS': 'overshoot'}), "missing column(s) ['OS']",
                 id='misnamed'),
    pytest.param(lambda t: t.astype({'Fmax': object}).assign(
        Fmax=['x' if i == 4 else v for i, v in enumerate(t['Fmax'])]),
        "column 'Fmax', row 6: 'x' is not a number", id='non-numeric'),
    pytest.param(lambda t: t.assign(Ts=[None if i == 2 else v for i, v in enumerate(t['Ts'])]),
                 "column 'Ts', row 4: empty or NaN", id='nan'),
    pytest.param(lambda t: t.assign(d=0.025), "factor 'd' has a single level", id='one-level'),
]
# A table too small for a model is not bad input: it loses that model only
# (tests/test_statistics.py, test_a_design_too_small_for_a_model_loses_that_model_only).


@pytest.mark.parametrize('change, needle', CASES)
def test_bad_tables_fail_clearly_and_touch_nothing(tmp_path, capsys, change, needle):
    table_path = tmp_path / 'trials.csv'
    broken(table_path, change)
    out = tmp_path / 'out'
    out.mkdir()
    (out / 'analysis.json').write_text('previous')
    assert analyze.main(['--table', str(table_path), '--out', str(out)]) == 2
    error = capsys.readouterr().err
    assert needle in error
    assert 'analyze:' in error
    assert (out / 'analysis.json').read_text() == 'previous'
    assert sorted(p.name for p in out.iterdir()) == ['analysis.json']


def test_failed_trials_are_excluded_with_a_warning(tmp_path):
    table = PAPER.assign(status=['ok'] * 26 + ['failed: plant rejected the factors'])
    table.loc[26, 'Ts'] = None
    path = tmp_path / 'trials.csv'
    table.to_csv(path, index=False)
    with pytest.warns(UserWarning, match=r'excluded trials.*27 \(failed'):
        assert analyze.main(['--table', str(path), '--out', str(tmp_path / 'out'),
                             '--paper', 'none']) == 0
