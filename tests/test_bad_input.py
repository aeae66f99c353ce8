"""Bad trial tables: a clear error naming file, row/column and problem; nothing overwritten."""

import numpy as np
import pandas as pd
import pytest

from pneu_analysis import analyze
from pneu_analysis.design import Design, load_design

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
    pytest.param(lambda t: t.astype({'Ts': object}).assign(
        Ts=['inf' if i == 3 else v for i, v in enumerate(t['Ts'])]),
        "column 'Ts', row 5: 'inf' is not a finite number", id='inf'),
    pytest.param(lambda t: t.astype({'Fmax': object}).assign(
        Fmax=['-inf' if i == 0 else v for i, v in enumerate(t['Fmax'])]),
        "column 'Fmax', row 2: '-inf' is not a finite number", id='minus-inf'),
    pytest.param(lambda t: pd.concat([t, t.iloc[[4]]]),
                 'trial 5 appears in rows [6, 29] (identical rows)', id='duplicate'),
    pytest.param(lambda t: pd.concat([t, t.iloc[[4]].assign(Ts=9.9)]),
                 "trial 5 appears in rows [6, 29] with conflicting values: column 'Ts' is '1.34' "
                 "in row 6 and '9.9' in row 29", id='conflicting'),
    pytest.param(lambda t: t.assign(d=[0.03 if i == 1 else v for i, v in enumerate(t['d'])]),
                 "column 'd', row 3: 0.03 is not one of the design's levels of d (0.006, 0.025, "
                 "0.05; actual units)", id='level-outside-the-design'),
    pytest.param(lambda t: t.assign(m=t['A']),
                 "column 'm', row 2: -1 is not one of the design's levels of m (3, 5, 10",
                 id='level-codes-for-actual-units'),
    pytest.param(lambda t: t.astype({'trial': object}).assign(
        trial=['1.5' if i == 0 else v for i, v in enumerate(t['trial'])]),
        "column 'trial', row 2: '1.5' is not a whole number", id='trial-1.5'),
    pytest.param(lambda t: t.assign(OS=[-0.5 if i == 6 else v for i, v in enumerate(t['OS'])]),
                 "column 'OS', row 8: OS = -0.5 % is impossible: overshoot is the excursion",
                 id='negative-OS'),
    pytest.param(lambda t: t.assign(Ts=[-0.1 if i == 6 else v for i, v in enumerate(t['Ts'])]),
                 "column 'Ts', row 8: Ts = -0.1 s is impossible", id='negative-Ts'),
    pytest.param(lambda t: t.assign(ITAE=[-1e-3 if i == 0 else v
                                          for i, v in enumerate(t['ITAE'])]),
                 "column 'ITAE', row 2: ITAE = -0.001 m s^2 is impossible", id='negative-ITAE'),
    pytest.param(lambda t: t.assign(Fmax=[-3.0 if i == 0 else v
                                          for i, v in enumerate(t['Fmax'])]),
                 "column 'Fmax', row 2: Fmax = -3 N is impossible: the force must point towards "
                 'the setpoint', id='negative-Fmax'),
    pytest.param(lambda t: t.assign(answered=[1.5] + [1.0] * 26),
                 "column 'answered', row 2: 1.5 must be in [0, 1]", id='answered-above-1'),
    pytest.param(lambda t: t.assign(gaps=[''] * 26 + [2.5]),
                 "column 'gaps', row 28: 2.5 must be a whole number >= 0", id='gaps-not-whole'),
    pytest.param(lambda t: t.assign(latency_p99=[-1e-3] + [''] * 26),
                 "column 'latency_p99', row 2: -0.001 s must be >= 0", id='negative-latency'),
    pytest.param(lambda t: t.assign(status='failed: plant rejected the factors'),
                 'no trial with status ok to analyse (27 excluded)', id='all-failed'),
]
# A table too small for a model, or with a factor at one level, is not bad input: it loses that
# model or that factor only (src/pneu_analysis/test/test_statistics.py,
# test_a_design_too_small_for_a_model_loses_that_model_only; test_small_designs.py).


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


@pytest.mark.slow  # a whole analysis with its figures
def test_failed_trials_are_excluded_with_a_warning(tmp_path):
    table = PAPER.assign(status=['ok'] * 26 + ['failed: plant rejected the factors'])
    table.loc[26, 'Ts'] = None
    path = tmp_path / 'trials.csv'
    table.to_csv(path, index=False)
    with pytest.warns(UserWarning, match=r'excluded trials.*27 \(failed'):
        assert analyze.main(['--table', str(path), '--out', str(tmp_path / 'out'),
                             '--paper', 'none']) == 0


@pytest.mark.parametrize('content, needle', [
    pytest.param(bytes(range(256)) * 4, 'not a text CSV file', id='binary'),
    pytest.param(b'', 'cannot read', id='empty'),
])
def test_unreadable_tables_are_named(tmp_path, capsys, content, needle):
    path = tmp_path / 'trials.csv'
    path.write_bytes(content)
    assert analyze.main(['--table', str(path), '--out', str(tmp_path / 'out')]) == 2
    error = capsys.readouterr().err
    assert f'analyze: {path}: {needle}' in error
    assert not (tmp_path / 'out').exists()


def test_levels_of_another_design_are_accepted_with_that_design(tmp_path, capsys):
    """A rotatable CCD's axial points are not among the three levels, but are levels of the
    design named with --design (the check is against the design, not against a grid)."""
    design = Design.generate('ccd_rotatable')
    table = design.runs.assign(Ts=np.linspace(0.5, 2.0, len(design.runs)), OS=1.0, ITAE=0.01,
                               Fmax=100.0)  # one response that varies: one surface to draw
    path = tmp_path / 'trials.csv'
    table.to_csv(path, index=False)
    out = tmp_path / 'out'
    assert analyze.main(['--table', str(path), '--out', str(out), '--paper', 'none']) == 2
    assert "is not one of the design's levels of m" in capsys.readouterr().err
    assert analyze.main(['--table', str(path), '--out', str(out), '--paper', 'none',
                         '--design', 'ccd_rotatable']) == 0


@pytest.mark.parametrize('content, needle', [
    pytest.param('trial,m,Ps,d\n1.5,3,0.2,0.006\n2,5,0.4,0.025\n',
                 "column 'trial', row 2: '1.5' is not a whole number >= 1", id='trial-1.5'),
    pytest.param('trial,m,Ps,d\n0,3,0.2,0.006\n', "column 'trial', row 2: '0' is not a whole",
                 id='trial-0'),
    pytest.param('trial,m,Ps,d\n1,3,0.2,0.006\n1,5,0.4,0.025\n',
                 'trial 1 appears in rows [2, 3]: trial numbers must be unique', id='duplicate'),
    pytest.param('trial,m,Ps,d\n1,3,0.2,x\n', "column 'd': rows [2] are not finite numbers "
                 '(row 1 is the header; actual units: m)', id='not-a-number'),
    pytest.param('trial,m,Ps,d\n1,-1,-1,-1\n2,0,0,0\n3,1,1,1\n',
                 'looks like level codes; a design file gives actual units (m [kg], Ps [MPa], '
                 'd [m])', id='level-codes'),
    pytest.param('trial,m,Ps\n1,3,0.2\n', "missing factor column(s) ['d']; found ['trial', 'm', "
                 "'Ps'] (a design gives each factor in actual units", id='missing-column'),
    pytest.param('trial,m,Ps,d\n', 'the design has no runs', id='no-runs'),
])
def test_bad_design_files_are_rejected_with_file_and_row(tmp_path, content, needle):
    path = tmp_path / 'design.csv'
    path.write_text(content)
    with pytest.raises(ValueError) as error:
        load_design(str(path))
    assert str(error.value).startswith(f'{path}: ')
    assert needle in str(error.value)


def test_a_binary_design_file_is_named(tmp_path):
    path = tmp_path / 'design.csv'
    path.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(ValueError, match='not a text CSV design') as error:
        load_design(str(path))
    assert str(path) in str(error.value)


def test_a_hand_written_design_in_actual_units_loads():
    design = Design.from_csv(analyze.config_path('paper_table4.csv'))
    assert design.runs['trial'].tolist() == list(range(1, 28))
    assert design.levels() == {'m': [3.0, 5.0, 10.0], 'Ps': [0.2, 0.4, 0.6],
                               'd': [0.006, 0.025, 0.05]}
