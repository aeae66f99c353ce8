"""Small designs analyse what they can (issue 17 item 6): a factor with one level drops out of
the models with its reason under ``skipped``; and ``analyze --out`` into a folder a running
experiment holds is refused (issue 22 item 2)."""

import json
import socket
import subprocess
import sys

import pandas as pd
import pytest

from pneu_analysis import analyze
from pneu_runtime.results_lock import ResultsLock

PAPER = pd.read_csv(analyze.config_path('paper_table4.csv'))
RESPONSES = ['Ts', 'OS', 'ITAE', 'Fmax']
# Two trials at one supply pressure, as a physical-rig check run is designed.
TWO_TRIALS = pd.DataFrame({'trial': [1, 2], 'm': [3.0, 10.0], 'Ps': [0.4, 0.4],
                           'd': [0.006, 0.05], 'Ts': [0.8, 1.9], 'OS': [1.2, 3.5],
                           'ITAE': [0.004, 0.009], 'Fmax': [10.0, 700.0], 'status': 'ok'})


def write(tmp_path, table) -> tuple[str, str]:
    """(trials CSV, design CSV) of ``table``."""
    table.to_csv(tmp_path / 'trials.csv', index=False)
    table[['trial', 'm', 'Ps', 'd']].to_csv(tmp_path / 'design.csv', index=False)
    return str(tmp_path / 'trials.csv'), str(tmp_path / 'design.csv')


def test_a_two_trial_design_with_one_level_of_ps_is_analysed(tmp_path, capsys):
    table, design = write(tmp_path, TWO_TRIALS)
    with pytest.warns(UserWarning, match="factor 'Ps' has a single level"):
        status = analyze.main(['--table', table, '--design', design, '--out',
                               str(tmp_path / 'out')])
    assert status == 0
    result = json.loads((tmp_path / 'out' / 'analysis.json').read_text())
    assert result['skipped']['Ps'] == ("factor 'Ps' has a single level (0.4 MPa): its effect "
                                       'cannot be estimated, so it drops out of the ANOVA and '
                                       'RSM')
    assert set(result['skipped']) == {'Ps', *RESPONSES}  # 2 runs fit no model of m and d
    assert result['n_trials'] == 2 and result['anova_main_effects'] == {}
    assert [v['holds_on_rig'] for v in result['comparison']['conclusions']] == [None] * 3
    assert "factor &#x27;Ps&#x27; has a single level" in \
        (tmp_path / 'out' / 'report.html').read_text()
    assert '2 trials analysed' in capsys.readouterr().out


@pytest.mark.slow  # a whole analysis with its figures
def test_the_factors_that_vary_are_modelled_without_the_one_that_does_not(tmp_path):
    """The 9 trials of Table 4 at Ps = 0.4 MPa (m x d): ANOVA and RSM of m and d, an optimum
    over them; conclusion (ii) (Ps dominates OS and ITAE) cannot be tested on the rig."""
    table, design = write(tmp_path, PAPER[PAPER['Ps'] == 0.4].assign(status='ok'))
    with pytest.warns(UserWarning, match="factor 'Ps' has a single level"):
        status = analyze.main(['--table', table, '--design', design, '--out',
                               str(tmp_path / 'out')])
    assert status == 0
    result = json.loads((tmp_path / 'out' / 'analysis.json').read_text())
    assert set(result['skipped']) == {'Ps'}
    for response in RESPONSES:
        sources = [row['source'] for row in result['anova_main_effects'][response]['rows']]
        assert sources == ['m', 'd', 'error', 'total']
        assert set(result['rsm'][response]['coding']) == {'m', 'd'}
    assert set(result['optimum']['actual']) == {'m', 'd'}
    verdicts = {v['conclusion']: v['holds_on_rig'] for v in result['comparison']['conclusions']}
    assert verdicts['ii'] is None and verdicts['i'] is not None and verdicts['iii'] is not None
    figures = sorted(p.name for p in (tmp_path / 'out' / 'figures').glob('surface_*.png'))
    assert figures == [f'surface_{r}_m_d.png' for r in sorted(RESPONSES)]


@pytest.fixture
def held_folder(tmp_path):
    """A results folder whose lock a running experiment (here a stand-in process) holds."""
    folder = tmp_path / 'results'
    holder = subprocess.Popen(
        [sys.executable, '-c',
         'import sys, time\n'
         'from pneu_runtime.results_lock import ResultsLock\n'
         'lock = ResultsLock(sys.argv[1], "experiment").acquire()\n'
         'print("held", flush=True)\n'
         'time.sleep(120)\n', str(folder)],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == 'held'
        yield folder, holder.pid
    finally:
        holder.kill()
        holder.wait(timeout=30)
        holder.stdout.close()


def test_analyze_out_into_a_folder_held_by_an_experiment_is_refused(tmp_path, held_folder,
                                                                    capsys):
    folder, pid = held_folder
    table, _ = write(tmp_path, TWO_TRIALS)
    assert analyze.main(['--table', table, '--out', str(folder)]) == 2
    error = capsys.readouterr().err
    assert error.count('\n') == 1
    assert error.startswith(f'analyze --out: results folder {folder} is in use by experiment '
                            f'(pid {pid} on {socket.gethostname()})')
    assert not (folder / 'analysis.json').exists()


def test_the_experiment_analyses_the_folder_it_holds(tmp_path):
    """The experiment calls analyze.main in its own process on its own folder."""
    table, _ = write(tmp_path, TWO_TRIALS)
    with ResultsLock(tmp_path / 'results', 'experiment'), \
            pytest.warns(UserWarning, match='single level'):
        assert analyze.main(['--table', table, '--out', str(tmp_path / 'results')]) == 0
    assert (tmp_path / 'results' / 'analysis.json').is_file()
