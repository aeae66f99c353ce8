"""A results folder holds one experiment: a resume with another definition is refused."""

import pytest
import yaml

from pneu_analysis.design import Design
from pneu_experiment import provenance


def definition(**changes):
    values = {'setpoint': 0.1, 'duration': 8.0, 'rig': 'emulator',
              'controller': {'error_gain': 50.0}, 'plant': {'bore': 0.025}}
    values.update(changes)
    return provenance.definition(Design.paper_full_factorial(), values['setpoint'],
                                 values['duration'], values['rig'], values['controller'],
                                 values['plant'])


def test_a_new_folder_records_the_definition_and_the_session(tmp_path):
    provenance.open_run(tmp_path, definition(), has_trials=False)
    document = yaml.safe_load((tmp_path / 'experiment.yaml').read_text())
    assert document['definition']['setpoint'] == 0.1
    assert len(document['definition']['runs']) == 27
    session = document['sessions'][0]
    assert session['versions']['numpy'] and session['started'] and 'git_commit' in session


def test_the_same_definition_resumes_and_adds_a_session(tmp_path):
    provenance.open_run(tmp_path, definition(), has_trials=False)
    provenance.open_run(tmp_path, definition(), has_trials=True)
    document = yaml.safe_load((tmp_path / 'experiment.yaml').read_text())
    assert len(document['sessions']) == 2


@pytest.mark.parametrize('changes, needle', [
    pytest.param({'setpoint': 0.12}, 'setpoint: 0.1 -> 0.12', id='setpoint'),
    pytest.param({'duration': 4.0}, 'duration: 8.0 -> 4.0', id='duration'),
    pytest.param({'controller': {'error_gain': 60.0}}, 'controller.error_gain: 50.0 -> 60.0',
                 id='controller'),
    pytest.param({'plant': {'bore': 0.05}}, 'plant.bore: 0.025 -> 0.05', id='plant'),
    pytest.param({'rig': 'physical', 'plant': None}, "rig: 'emulator' -> 'physical'", id='rig'),
])
def test_another_definition_is_refused_saying_what_differs(tmp_path, changes, needle):
    provenance.open_run(tmp_path, definition(), has_trials=False)
    before = (tmp_path / 'experiment.yaml').read_text()
    with pytest.raises(provenance.DefinitionMismatchError, match='holds a different') as error:
        provenance.open_run(tmp_path, definition(**changes), has_trials=True)
    assert needle in str(error.value) and 'new results_dir' in str(error.value)
    assert (tmp_path / 'experiment.yaml').read_text() == before


def test_another_design_is_refused(tmp_path):
    provenance.open_run(tmp_path, definition(), has_trials=False)
    other = provenance.definition(Design.generate('box_behnken'), 0.1, 8.0, 'emulator',
                                  {'error_gain': 50.0}, {'bore': 0.025})
    with pytest.raises(provenance.DefinitionMismatchError, match='27 runs -> 15 runs'):
        provenance.open_run(tmp_path, other, has_trials=True)


def test_trials_without_a_definition_are_refused(tmp_path):
    with pytest.raises(provenance.DefinitionMismatchError, match='experiment is unknown'):
        provenance.open_run(tmp_path, definition(), has_trials=True)
