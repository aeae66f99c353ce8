"""The comparison with the paper: verdicts explained with the data's own numbers, Fmax row by
row against A Ps, the ITAE column that cannot be compared, and the model's regime per bore (only
with --plant-params; without it the analysis never imports the plant package)."""

import dataclasses
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from pneu_analysis import analysis, analyze, explain
from pneu_analysis.design import paper_factors
from pneu_analysis.trials import read_trials
from pneu_plant.params import PlantParams
from pneu_plant.params import config_path as plant_config

NAMES = ['m', 'Ps', 'd']
PAPER_PATH = analyze.config_path('paper_table4.csv')
PAPER = read_trials(PAPER_PATH, NAMES)[0]
AREA = math.pi * PAPER['d'] ** 2 / 4.0
A_PS = AREA * PAPER['Ps'] * 1e6
# A rig whose physics the comparison must find: Ts set by the bore, OS rising with the load,
# Fmax 90 % of A Ps, ITAE growing like Ts^2 (a ramp: 0.1 m x Ts^2 / 6).
RIG = PAPER.assign(Ts=0.2 + 0.0018 / PAPER['d'] + 0.01 * PAPER['m'],
                   OS=0.5 * PAPER['m'] + 0.1 * PAPER['Ps'] + 100 * PAPER['d'],
                   Fmax=0.9 * A_PS)
RIG = RIG.assign(ITAE=0.1 * RIG['Ts'] ** 2 / 6.0)
DEFAULT_PLANT = plant_config('default.yaml')
SQUARE = [9 * a + 3 * b + (a + b) % 3 + 1 for a in range(3) for b in range(3)]


@pytest.fixture(scope='module')
def comparison():
    return analysis.analyse(RIG, paper_factors(), [], PAPER)['comparison']


def spans(table, response, unit):
    """'m 0.25-0.3 s, Ps ..., d ...': each factor's level means of ``response``, low-high."""
    parts = []
    for name in NAMES:
        means = table.groupby(name)[response].mean()
        parts.append(f'{name} {means.min():.3g}-{means.max():.3g} {unit}')
    return ', '.join(parts)


def test_each_verdict_is_explained_with_the_data_s_numbers(comparison):
    by_number = {c['conclusion']: c for c in comparison['conclusions']}
    first = by_number['i']
    assert (first['holds_on_rig'], first['holds_in_paper_table4']) == (False, True)
    assert first['explanation'].startswith('Rig: does not hold. Table 4: holds. Ts: on the rig d ')
    assert f'Level means on the rig: {spans(RIG, "Ts", "s")}' in first['explanation']
    assert f'in Table 4: {spans(PAPER, "Ts", "s")}' in first['explanation']
    area_ratio = (0.05 / 0.006) ** 2
    assert f'A spans {area_ratio:.0f}x (6-50 mm bore)' in first['explanation']
    assert 'the load m 3.3x (3-10 kg' in first['explanation']  # no plant parameters: M unknown
    assert first['reason'].startswith('Ts: d dominates on the rig')

    second = by_number['ii']
    assert (second['holds_on_rig'], second['holds_in_paper_table4']) == (False, True)
    os_means = RIG.groupby('m')['OS'].mean()
    assert ('On the rig OS rises with the load (3/5/10 kg: '
            + '/'.join(f'{v:.3g}' for v in os_means) + ' %); in Table 4 it falls with the load '
            '(3/5/10 kg: 4.53/3.13/2.03 %)') in second['explanation']
    assert "the paper's ITAE cannot be compared" in second['reason']

    third = by_number['iii']
    assert (third['holds_on_rig'], third['holds_in_paper_table4']) == (True, True)
    assert '0.006 m: rig 0.90-0.90, paper 0.85-0.99' in third['explanation']
    assert 'Table 4 rows 8, 17, 26 print 2.6-2.7x A Ps' in third['explanation']


def test_the_explanation_follows_the_data():
    """The same rig with Ts set by the load instead: the verdict and its numbers change."""
    rig = RIG.assign(Ts=0.5 + 0.3 * RIG['m'] + 0.001 * RIG['d'])
    first = analysis.analyse(rig, paper_factors(), [], PAPER)['comparison']['conclusions'][0]
    assert first['holds_on_rig'] is True
    assert first['explanation'].startswith('Rig: holds. Table 4: holds. Ts: on the rig m ')
    assert f'Level means on the rig: {spans(rig, "Ts", "s")}' in first['explanation']


def test_fmax_row_by_row_against_a_ps(comparison):
    rows = comparison['fmax_rows']
    assert [r['trial'] for r in rows] == list(range(1, 28))
    np.testing.assert_allclose([r['A_Ps'] for r in rows], A_PS, rtol=1e-12)
    np.testing.assert_allclose([r['rig_ratio'] for r in rows], 0.9, rtol=1e-12)
    np.testing.assert_allclose([r['paper_ratio'] for r in rows], PAPER['Fmax'] / A_PS,
                               rtol=1e-12)
    assert [r['trial'] for r in rows if r['paper_inconsistent']] == [8, 17, 26]
    consistent = ~PAPER['trial'].isin([8, 17, 26])
    difference = np.abs(0.9 * A_PS[consistent] / PAPER['Fmax'][consistent] - 1.0)
    agreement = comparison['fmax_agreement']
    assert agreement['rows'] == 24
    assert agreement['median_abs_relative_difference'] == pytest.approx(np.median(difference))
    assert agreement['max_abs_relative_difference'] == pytest.approx(difference.max())
    assert agreement['paper_inconsistent_trials'] == [8, 17, 26]


def test_the_paper_s_itae_is_declared_not_comparable(comparison):
    itae = comparison['itae']
    assert itae['comparable'] is False
    assert itae['paper'] == {'ITAE': [0.439, 0.564], 'Ts': [0.69, 4.17]}
    for needle in ('"ms"', 'span only 0.439-0.564 (1.28x)', 'Ts spans 0.69-4.17 s (6.0x)',
                   'about 37x in ITAE'):
        assert needle in itae['reason']
    ts_ratio = RIG['Ts'].max() / RIG['Ts'].min()
    assert f'({ts_ratio:.1f}x).' in itae['reason']  # the rig's own Ts span, from its data


# Hand computation from default.yaml's printed values: 6 mm at 5 kg and 0.4 MPa gauge, friction
# 250 N s/m x (6 / 25), conductance 1.462e-8 x (6 / 25)^2, M = 0.5 kg, rho0 R T = 1.225 x 288 x
# 298, step 0.1 m.
SIX_MM = {'A': math.pi * 0.006 ** 2 / 4, 'f1': 250.0 * 0.24, 'C': 1.462e-8 * 0.24 ** 2,
          'M': 5.5, 'Ps': 0.4e6, 'rhoRT': 1.225 * 288.0 * 298.0}


@pytest.mark.parametrize('changes, regime', [
    pytest.param({}, 'viscous-limited', id='default-6mm-viscous'),
    pytest.param({'viscous_friction': 1.0}, 'inertia-limited', id='little-friction-inertia'),
    pytest.param({'bore': 0.05, 'valve_bore_exponent': 0.0}, 'flow-limited',
                 id='one-valve-50mm-flow'),
])
def test_the_model_limits_by_hand(changes, regime):
    params = dataclasses.replace(PlantParams.from_yaml(DEFAULT_PLANT), **{
        'bore': 0.006, 'load_mass': 5.0, 'supply_pressure': 0.4e6, **changes})
    limits = explain.limits(params, 0.1)
    assert limits['regime'] == regime
    if changes:
        return
    area, f1, c, mass, ps, rho_rt = SIX_MM.values()
    assert limits['mechanical_time_constant'] == pytest.approx(mass / f1, rel=1e-12)  # 0.0917 s
    assert limits['viscous_velocity'] == pytest.approx(area * ps / f1, rel=1e-12)  # 0.188 m/s
    assert limits['viscous_time'] == pytest.approx(0.1 * f1 / (area * ps), rel=1e-12)  # 0.531 s
    assert limits['flow_velocity'] == pytest.approx(rho_rt * c / area, rel=1e-12)  # 3.13 m/s
    assert limits['inertial_time'] == pytest.approx(math.sqrt(0.2 * mass / (area * ps)),
                                                    rel=1e-12)  # 0.312 s
    assert limits['fill_time'] == pytest.approx(
        ps * area * 0.12 / (rho_rt * c * (ps + 101325.0)), rel=1e-12)


def square_table(tmp_path):
    path = tmp_path / 'square.csv'
    RIG[RIG['trial'].isin(SQUARE)].to_csv(path, index=False)
    return path


def test_plant_params_add_the_model_per_bore(tmp_path, capsys):
    with pytest.warns(UserWarning, match='quadratic'):
        assert analyze.main(['--table', str(square_table(tmp_path)), '--out',
                             str(tmp_path / 'out'), '--plant-params', str(DEFAULT_PLANT)]) == 0
    comparison = json.loads((tmp_path / 'out' / 'analysis.json').read_text())['comparison']
    six = comparison['bores'][0]
    assert six['bore'] == 0.006 and six['model']['at'] == 'each design level of m and Ps'
    assert len(six['model']['conditions']) == 9 and six['model']['regime'] == 'viscous-limited'
    centre = next(c for c in six['model']['conditions'] if (c['m'], c['Ps']) == (5.0, 0.4))
    assert centre['mechanical_time_constant'] == pytest.approx(5.5 / 60.0, rel=1e-9)
    assert comparison['model_step'] == {
        'size': 0.1, 'source': 'the default step 0 -> 0.1 m (none was recorded)'}
    explanation = comparison['conclusions'][0]['explanation']
    assert 'M+m 3.0x (3.5-10.5 kg)' in explanation
    assert '0.006 m: viscous-limited 9/9, binding time' in explanation
    report = (tmp_path / 'out' / 'report.html').read_text()
    assert 'Fmax row by row' in report and 'viscous-limited' in report
    assert 'paper conclusion (i): rig disagrees; Table 4 agrees (Ts: d dominates on the rig' \
        in capsys.readouterr().out


def test_without_plant_params_the_plant_package_is_never_imported(tmp_path):
    script = ('import sys, warnings; warnings.simplefilter("ignore")\n'
              'from pneu_analysis import analyze\n'
              f'status = analyze.main(["--table", {str(square_table(tmp_path))!r}, "--out", '
              f'{str(tmp_path / "out")!r}])\n'
              'assert status == 0, status\n'
              'print(sorted(m for m in sys.modules if m.startswith("pneu_plant")))\n')
    done = subprocess.run([sys.executable, '-c', script], capture_output=True, text=True,
                          check=False)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().splitlines()[-1] == '[]'
    bores = json.loads((tmp_path / 'out' / 'analysis.json').read_text())['comparison']['bores']
    assert [b['bore'] for b in bores] == [0.006, 0.025, 0.05]
    assert all('model' not in b and 'fmax_over_A_Ps' in b['rig'] for b in bores)


@pytest.mark.parametrize('text, needle', [
    pytest.param('/**:\n  ros__parameters:\n    boer: 0.025\n',
                 "unknown plant parameter(s) ['boer']", id='misspelt'),
    pytest.param('/**:\n  ros__parameters:\n    viscous_friction: -1.0\n',
                 'viscous_friction = -1.0 N s/m is outside the allowed range', id='invalid'),
    pytest.param('/**:\n  ros__parameters: [\n', 'not a YAML parameters file', id='not-yaml'),
])
def test_bad_plant_params_are_named(tmp_path, capsys, text, needle):
    path = tmp_path / 'plant.yaml'
    path.write_text(text)
    assert analyze.main(['--table', str(PAPER_PATH), '--out', str(tmp_path / 'out'),
                         '--plant-params', str(path)]) == 2
    error = capsys.readouterr().err
    assert error.startswith(f'analyze: {path}: ') and needle in error
    assert not (tmp_path / 'out').exists()
