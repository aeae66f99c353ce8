"""The trials table: its columns, resume (finished trials kept, failed ones run again, the file
rewritten atomically), older tables, and the loop-quality columns the analysis shows but does not
model."""

import csv
import json

import pandas as pd
import pytest

from pneu_analysis import analyze, trials
from pneu_analysis.trials import TrialsError, TrialsWriter, read_trials

NAMES = ['m', 'Ps', 'd']
PAPER = pd.read_csv(analyze.config_path('paper_table4.csv'))
OLD_HEADER = ['trial', *NAMES, 'Ts', 'OS', 'ITAE', 'Fmax', 'ess', 'status']  # before issue #13


def row(trial, status='ok', **extra):
    return {'trial': trial, 'm': 3.0, 'Ps': 0.2, 'd': 0.006, 'Ts': 1.5, 'OS': 2.0, 'ITAE': 0.01,
            'Fmax': 5.0, 'ess': 1e-4, 'status': status, **extra}


def lines(path):
    return path.read_text().splitlines()


def test_loop_quality_columns_sit_between_ess_and_status():
    assert trials.columns(NAMES) == [
        'trial', 'm', 'Ps', 'd', 'Ts', 'OS', 'ITAE', 'Fmax', 'ess', 'answered', 'latency_p50',
        'latency_p99', 'state_rate', 'max_gap', 'gaps', 'skipped_ticks', 'watchdog_trips',
        'status']
    assert all(c in trials.UNITS for c in trials.LOOP_QUALITY)


def test_resume_keeps_finished_trials_and_drops_failed_ones(tmp_path):
    path = tmp_path / 'trials.csv'
    writer = TrialsWriter(path, NAMES)
    writer.append(row(1))
    writer.append(row(2, 'not_settled'))
    writer.append(row(3, 'failed: record incomplete: /piston/joint_states misses 3 of 8000 ticks'))
    writer.append(row(4, 'failed: loop answered 71 % of the states'))
    writer.append(row(5))
    writer.close()
    before = lines(path)
    writer = TrialsWriter(path, NAMES)  # a resumed run
    assert lines(path) == before  # opening changes nothing
    assert writer.done_trials() == {1, 2, 5}
    assert writer.drop_failed() == [3, 4]
    assert lines(path) == [before[0], before[1], before[2], before[5]]  # the kept rows as written
    assert sorted(p.name for p in tmp_path.iterdir()) == ['trials.csv']  # no temporary left
    writer.append(row(3))  # the failed trial, run again
    writer.close()
    assert [int(r['trial']) for r in csv.DictReader(path.open())] == [1, 2, 5, 3]
    assert TrialsWriter(path, NAMES).done_trials() == {1, 2, 3, 5}


def test_a_failed_rewrite_leaves_the_table_as_it_was(tmp_path, monkeypatch):
    path = tmp_path / 'trials.csv'
    writer = TrialsWriter(path, NAMES)
    writer.append(row(1))
    writer.append(row(2, 'failed: plant rejected the factors'))
    before = path.read_bytes()

    def crash(*_):
        raise OSError('disk full')

    monkeypatch.setattr(trials.os, 'replace', crash)
    with pytest.raises(OSError, match='disk full'):
        writer.drop_failed()
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ['trials.csv']


def test_an_older_table_is_read_and_resumed_with_the_new_columns(tmp_path):
    path = tmp_path / 'trials.csv'
    with path.open('w', newline='') as stream:
        old = csv.DictWriter(stream, fieldnames=OLD_HEADER)
        old.writeheader()
        old.writerow(row(1))
        old.writerow(row(2, 'failed: plant rejected the factors', m=5.0, Ps=0.4, d=0.025))
        old.writerow(row(3, m=10.0, Ps=0.6, d=0.05))
    table, excluded = read_trials(path, NAMES)  # the analysis reads it as it is
    assert table['trial'].tolist() == [1, 3] and excluded['trial'].tolist() == [2]
    writer = TrialsWriter(path, NAMES)  # a resumed run
    assert lines(path)[0] == ','.join(trials.columns(NAMES))
    assert writer.done_trials() == {1, 3}
    assert writer.drop_failed() == [2]
    writer.append(row(2, m=5.0, Ps=0.4, d=0.025, answered=0.999, gaps=0))
    writer.close()
    rows = list(csv.DictReader(path.open()))
    assert [r['trial'] for r in rows] == ['1', '3', '2']
    assert rows[0]['Ts'] == '1.5' and rows[0]['answered'] == '' and rows[2]['answered'] == '0.999'
    assert read_trials(path, NAMES)[0]['answered'].tolist()[-1] == 0.999


def test_an_unfinished_last_line_is_dropped_before_appending(tmp_path):
    path = tmp_path / 'trials.csv'
    writer = TrialsWriter(path, NAMES)
    writer.append(row(1))
    writer.close()
    with path.open('a') as stream:
        stream.write('2,5.0,0.4,0.025,1.2,3.')  # the run stopped while writing trial 2's row
    writer = TrialsWriter(path, NAMES)
    assert writer.done_trials() == {1}
    writer.append(row(2))
    writer.close()
    assert [r['trial'] for r in csv.DictReader(path.open())] == ['1', '2']


def test_a_table_of_another_design_is_refused(tmp_path):
    path = tmp_path / 'trials.csv'
    TrialsWriter(path, ['m', 'Ps']).close()
    with pytest.raises(TrialsError, match=r'trials.csv: columns .* are not those of this design'):
        TrialsWriter(path, NAMES)


def test_loop_quality_is_shown_but_not_modelled(tmp_path):
    """A Latin square of Table 4 (9 runs: a main-effects ANOVA, no surface) with loop quality
    for some trials and none for others: the ANOVA is the same as without the columns, the trial
    table of analysis.json and the report carry them."""
    square = [9 * a + 3 * b + (a + b) % 3 + 1 for a in range(3) for b in range(3)]
    table = PAPER[PAPER['trial'].isin(square)][['trial', *NAMES, 'Ts', 'OS', 'ITAE', 'Fmax']]
    plain = tmp_path / 'plain.csv'
    table.to_csv(plain, index=False)
    loop = table.assign(ess=1e-4, answered=[0.9995] * 4 + [None] * 5,
                        latency_p50=[2e-4] * 4 + [None] * 5, latency_p99=[8e-4] * 4 + [None] * 5,
                        state_rate=[1000.0] * 4 + [None] * 5, max_gap=[2.1e-3] * 4 + [None] * 5,
                        gaps=[3] * 4 + [None] * 5, skipped_ticks=[1] * 4 + [None] * 5,
                        watchdog_trips=[0] * 4 + [None] * 5, status='ok')
    with_loop = tmp_path / 'loop.csv'
    loop.to_csv(with_loop, index=False)
    results = {}
    for name, path in (('plain', plain), ('loop', with_loop)):
        with pytest.warns(UserWarning, match='quadratic'):
            assert analyze.main(['--table', str(path), '--out', str(tmp_path / name),
                                 '--paper', 'none']) == 0
        results[name] = json.loads((tmp_path / name / 'analysis.json').read_text())
    assert results['loop']['anova_main_effects'] == results['plain']['anova_main_effects']
    assert results['loop']['loop_quality_columns'] == list(trials.LOOP_QUALITY)
    assert results['plain']['loop_quality_columns'] == []
    first = results['loop']['trials'][0]
    assert (first['answered'], first['latency_p99'], first['gaps']) == (0.9995, 8e-4, 3.0)
    assert results['loop']['trials'][-1]['answered'] is None
    report = (tmp_path / 'loop' / 'report.html').read_text()
    assert '<th>latency_p99 [s]</th>' in report and '<th>state_rate [Hz]</th>' in report
    assert '<td>0.0008</td>' in report
