"""The controller's control surface against an independent fuzzy engine (pyfuzzylite).

The reference is built from the exported ``.fis`` file alone: this test reads the file with
its own few lines (not the package's reader), writes the same system in fuzzylite's FLL
language and lets fuzzylite evaluate it (Minimum conjunction, weighted-average Takagi-Sugeno
defuzzification, inputs locked to their ranges). Both compute the same closed-form expression
in float64, so they must agree to rounding: 1e-9 V.
"""

import re

import fuzzylite as fl
import numpy as np
import pytest

from pneu_fuzzy_controller.fuzzy_pd import FuzzyPD

TOLERANCE = 1e-9  # [V]
TERM_KINDS = {'trimf': 'Triangle', 'trapmf': 'Trapezoid', 'constant': 'Constant'}


def fis_to_fll(text: str) -> str:
    sections = re.split(r'^\[(\w+)\]\s*$', text, flags=re.M)[1:]
    blocks = dict(zip(sections[::2], sections[1::2], strict=True))

    def fields(block):
        return dict(re.findall(r'^(\w+)=(.*)$', block, flags=re.M))

    variables, lines = {}, ['Engine: reference']
    for name in sorted(k for k in blocks if k.startswith(('Input', 'Output'))):
        values = fields(blocks[name])
        variable = values['Name'].strip("'")
        low, high = values['Range'].strip('[]').split()
        terms = re.findall(r"^MF\d+='([^']+)':'(\w+)',\[([^\]]*)\]", blocks[name], flags=re.M)
        variables[name] = (variable, [t[0] for t in terms])
        if name.startswith('Input'):
            lines += [f'InputVariable: {variable}', '  enabled: true', f'  range: {low} {high}',
                      '  lock-range: true']
        else:
            lines += [f'OutputVariable: {variable}', '  enabled: true', f'  range: {low} {high}',
                      '  lock-range: false', '  aggregation: none',
                      '  defuzzifier: WeightedAverage TakagiSugeno', '  default: nan',
                      '  lock-previous: false']
        lines += [f'  term: {t} {TERM_KINDS[kind]} {params}' for t, kind, params in terms]
    inputs = [variables[k] for k in sorted(variables) if k.startswith('Input')]
    output = variables['Output1']
    lines += ['RuleBlock: rules', '  enabled: true', '  conjunction: Minimum',
              '  disjunction: Maximum', '  implication: none', '  activation: General']
    for rule in blocks['Rules'].strip().splitlines():
        antecedent, consequent = re.match(r'([\d\s]+),\s*(\d+)', rule).groups()
        terms = [f'{inputs[i][0]} is {inputs[i][1][int(t) - 1]}'
                 for i, t in enumerate(antecedent.split())]
        lines.append(f'  rule: if {" and ".join(terms)} then {output[0]} is '
                     f'{output[1][int(consequent) - 1]}')
    return '\n'.join(lines) + '\n'


@pytest.fixture(scope='module')
def exported(tmp_path_factory):
    path = tmp_path_factory.mktemp('fis') / 'exported.fis'
    FuzzyPD.default().to_fis(path)
    return path


def reference_surface(path, e, de):
    engine = fl.FllImporter().from_string(fis_to_fll(path.read_text()))
    engine.input_variable('e').value = e
    engine.input_variable('de').value = de
    engine.process()
    return np.asarray(engine.output_variable('u').value, dtype=float)


def test_surface_matches_fuzzylite_on_a_dense_grid(exported):
    # Inside, on every term corner and edge, and outside both ranges.
    e_values = np.unique(np.concatenate([np.linspace(-8, 8, 161), [-5, -2.5, 0, 2.5, 5]]))
    de_values = np.unique(np.concatenate([np.linspace(-2, 2, 81), [-1, 0, 1]]))
    e, de = (a.ravel() for a in np.meshgrid(e_values, de_values))
    ours = FuzzyPD.from_fis(exported).infer(e, de)
    theirs = reference_surface(exported, e, de)
    assert np.all(np.isfinite(theirs))
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=TOLERANCE)


def test_the_exported_file_is_the_controller(exported):
    rebuilt = FuzzyPD.from_fis(exported)
    assert rebuilt.fis == FuzzyPD.default().fis
