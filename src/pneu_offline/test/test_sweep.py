"""The uncertainty sweep: bad specs refused, one sample equal to the batch path and the analysis
run directly, the same dataset with 1 process or 2 Dask workers and any chunking, resume, and
the summary against a direct computation from the dataset."""

import dataclasses
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from scipy.stats import binomtest

from pneu_analysis import explain, stats
from pneu_analysis.metrics import RESPONSES
from pneu_fuzzy_controller.fuzzy_pd import FuzzyPD
from pneu_offline.batch import run_design
from pneu_offline.sweep import cli, engine, evaluate, spec, summary

# 27 trials of 1 s: most settle (the slowest default trial needs 2 s), so every ANOVA fits and
# the verdicts are tested, at about a second per sample.
BASE = {'design': 'full_factorial', 'duration': 1.0, 'samples': 4, 'seed': 7,
        'parameters': {'coulomb_friction': {'distribution': 'log_uniform', 'low': 2.0,
                                            'high': 5.0},
                       'initial_state': {'distribution': 'choice',
                                         'choices': ['vented', 'retracted']},
                       'error_gain': {'distribution': 'uniform', 'low': 40.0, 'high': 100.0}}}


def write_spec(folder, document) -> str:
    path = folder / 'spec.yaml'
    path.write_text(yaml.safe_dump(document))
    return str(path)


def with_parameter(name, entry):
    return {**BASE, 'parameters': {**BASE['parameters'], name: entry}}


@pytest.mark.parametrize('document, key, words', [
    pytest.param(with_parameter('coulomb_frction', {'distribution': 'uniform', 'low': 1.0,
                                                    'high': 2.0}),
                 'parameters.coulomb_frction', 'did you mean coulomb_friction', id='misspelt'),
    pytest.param({**BASE, 'sample': 4}, 'sample', 'did you mean samples', id='top-key'),
    pytest.param(with_parameter('bore', {'distribution': 'uniform', 'low': 0.01, 'high': 0.02}),
                 'parameters.bore', 'set by the design', id='design-factor'),
    pytest.param(with_parameter('viscous_friction', {'distribution': 'gauss', 'mean': 1.0,
                                                     'std': 1.0}),
                 'parameters.viscous_friction.distribution', 'not one of', id='distribution'),
    pytest.param(with_parameter('viscous_friction', {'distribution': 'uniform', 'low': -1.0,
                                                     'high': 2.0}),
                 'parameters.viscous_friction.low', 'outside [0, 100000]', id='out-of-range'),
    pytest.param(with_parameter('viscous_friction', {'distribution': 'uniform', 'low': 3.0,
                                                     'high': 2.0}),
                 'parameters.viscous_friction.high', 'must be above low', id='empty-range'),
    pytest.param(with_parameter('viscous_friction', {'distribution': 'normal', 'mean': 250.0,
                                                     'std': 0.0}),
                 'parameters.viscous_friction.std', 'must be > 0', id='zero-std'),
    pytest.param(with_parameter('viscous_friction', {'distribution': 'uniform', 'low': 1.0}),
                 'parameters.viscous_friction', "missing ['high']", id='missing-bound'),
    pytest.param(with_parameter('initial_state', {'distribution': 'choice',
                                                  'choices': ['vented', 'extended']}),
                 'parameters.initial_state.choices', "'extended' is not one of", id='choice'),
    pytest.param(with_parameter('initial_state', {'distribution': 'uniform', 'low': 0.0,
                                                  'high': 1.0}),
                 'parameters.initial_state.distribution', 'use a choice', id='numeric-choice'),
    pytest.param({**BASE, 'method': 'sobol', 'samples': 6}, 'samples', 'power of 2',
                 id='sobol-count'),
    pytest.param({**BASE, 'samples': 0}, 'samples', 'outside [1,', id='no-samples'),
    pytest.param({**BASE, 'design': 'nowhere.csv'}, 'design', 'is not a file', id='design'),
    pytest.param(['a', 'list'], 'spec', 'not a YAML mapping', id='not-a-mapping'),
    pytest.param({**BASE, 'method': 'grid', 'samples': None},
                 'parameters.coulomb_friction.distribution', 'a grid takes choices only',
                 id='grid-range'),
    pytest.param({**BASE, 'method': 'grid', 'parameters': {
        'initial_state': BASE['parameters']['initial_state']}}, 'samples',
                 'every combination (2)', id='grid-samples'),
])
def test_a_bad_spec_is_one_line_naming_the_key_and_nothing_starts(tmp_path, capsys, document,
                                                                   key, words):
    out = tmp_path / 'out'
    status = cli.main(['--spec', write_spec(tmp_path, document), '--out', str(out)])
    error = capsys.readouterr().err.strip()
    assert status == 2
    assert len(error.splitlines()) == 1 and f': {key}: ' in error and words in error, error
    assert not out.exists()


def test_each_sample_draws_from_the_seed_and_its_index_alone():
    small = spec.parse({**BASE, 'samples': 5}, Path('.'))
    large = spec.parse({**BASE, 'samples': 50}, Path('.'))
    np.testing.assert_array_equal(small.unit_draws(), large.unit_draws()[:5])
    values = small.values(small.unit_draws()[3])
    assert 2.0 <= values['coulomb_friction'] <= 5.0 and 40.0 <= values['error_gain'] <= 100.0
    assert values['initial_state'] in ('vented', 'retracted')


def test_a_grid_runs_every_combination_the_first_unknown_slowest():
    drawn = spec.parse({'method': 'grid', 'parameters': {
        'error_gain': {'distribution': 'choice', 'choices': [40.0, 70.0, 100.0]},
        'initial_state': {'distribution': 'choice', 'choices': ['vented', 'retracted']}}},
        Path('.'))
    assert drawn.rows == drawn.samples == 6
    assert [tuple(drawn.values(u).values()) for u in drawn.unit_draws()] == [
        (40.0, 'vented'), (40.0, 'retracted'), (70.0, 'vented'), (70.0, 'retracted'),
        (100.0, 'vented'), (100.0, 'retracted')]


def test_a_normal_draw_is_truncated_to_the_parameter_range():
    drawn = spec.parse(with_parameter('valve_time_constant', {'distribution': 'normal',
                                                              'mean': 0.0, 'std': 0.05}), Path('.'))
    entry = next(p for p in drawn.parameters if p.name == 'valve_time_constant')
    values = [entry.value(u) for u in np.linspace(0.0, 0.999, 50)]
    assert min(values) >= 0.0 and max(values) <= 0.1  # ParameterSpec range [0, 0.1] s


@pytest.fixture(scope='module')
def ctx(tmp_path_factory):
    folder = tmp_path_factory.mktemp('spec')
    return evaluate.context(spec.load(write_spec(folder, BASE)))


def test_a_sample_equals_the_batch_path_and_the_analysis_run_directly(ctx):
    values = {'coulomb_friction': 3.0, 'initial_state': 'retracted', 'error_gain': 60.0}
    row = evaluate.evaluate(ctx, 11, values)
    params = dataclasses.replace(ctx.base, coulomb_friction=3.0, initial_state='retracted')
    controller = FuzzyPD(ctx.fis, 60.0, ctx.gains['derivative_gain'])
    table, _ = run_design(ctx.design, params, controller, 1.0, ctx.spec.setpoint)
    settled = table[table['status'] == 'ok'].reset_index(drop=True)
    names = ctx.factor_names
    anova = {r: stats.anova_main_effects(settled, names, r) for r in RESPONSES}
    verdicts = stats.compare_with_paper(anova, ctx.paper_anova)['conclusions']
    _, agreement = explain.fmax_rows(settled, ctx.paper_table, ctx.design.factors)
    assert row['error'] == '' and row['settled'] == len(settled) > 20
    for response in RESPONSES:  # exactly: the same functions on the same numbers
        for factor, share in stats.contributions(anova[response]).items():
            assert row[f'C_{response}_{factor}'] == share
    assert [row[f'holds_{v["conclusion"]}'] for v in verdicts] == \
        [v['holds_on_rig'] for v in verdicts]
    assert (row['Ts_mean'], row['Ts_max'], row['OS_max']) == \
        (settled['Ts'].mean(), settled['Ts'].max(), settled['OS'].max())
    assert row['fmax_median_dev'] == agreement['median_abs_relative_difference']
    assert row['fmax_max_dev'] == agreement['max_abs_relative_difference']


def test_a_draw_that_makes_an_invalid_plant_is_recorded_with_its_reason(ctx):
    row = evaluate.evaluate(ctx, 0, {'coulomb_friction': 7.0})  # above breakaway_force 6 N
    assert 'breakaway_force' in row['error'] and row['settled'] == 0
    assert row['holds_i'] is None and math.isnan(row['C_Ts_m'])
    assert evaluate.frame([row], ctx.spec, ctx.factor_names)['holds_i'].isna().all()


@pytest.fixture(scope='module')
def in_process(ctx, tmp_path_factory):
    out = tmp_path_factory.mktemp('one')
    return out, engine.run(ctx, out, workers=0, chunk_size=2)


def test_two_dask_workers_give_the_dataset_of_one_process_bit_for_bit(ctx, in_process,
                                                                      tmp_path):
    _, expected = in_process
    found = engine.run(ctx, tmp_path, workers=2, chunk_size=3)
    assert found['sample'].tolist() == list(range(4))
    pd.testing.assert_frame_equal(found, expected, check_exact=True)
    assert len(list((tmp_path / engine.PARTS).glob('part-*.parquet'))) == 2


def test_the_cli_runs_on_an_existing_cluster_given_its_address(ctx, in_process, tmp_path):
    """``--scheduler`` with the address of a cluster the sweep did not start (a LocalCluster
    standing in for a remote one): its scheduler ran the chunks, the dataset is the one of a
    single process, and the cluster outlives the sweep."""
    from distributed import Client

    _, expected = in_process
    out = tmp_path / 'out'
    # engine's, not Dask's defaults: a default Nanny leaves MALLOC_TRIM_THRESHOLD_ in this
    # process's environment, which every later cluster of it would inherit
    with engine.local_cluster(1) as cluster:
        status = cli.main(['--spec', write_spec(tmp_path, BASE), '--out', str(out),
                           '--scheduler', cluster.scheduler_address, '--chunk-size', '3'])
        with Client(cluster.scheduler_address) as client:
            assert len(client.scheduler_info()['workers']) == 1
            ran = client.run_on_scheduler(lambda dask_scheduler: list(dask_scheduler.task_prefixes))
    assert status == 0 and 'sweep' in ran
    pd.testing.assert_frame_equal(engine.read_dataset(out), expected, check_exact=True)


def test_the_sweeps_own_cluster_starts_without_dasks_frequent_wake_ups():
    """``engine.local_cluster``'s workers: no ``MALLOC_TRIM_THRESHOLD_``, no profiler, 1 s
    ticks and memory monitor (Dask's defaults: 65536, 10 ms, 20 ms, 100 ms)."""
    from distributed import Client

    def _quiet(dask_worker):  # local: sent by value (colcon imports this module by another
        import os  # name, which a worker could not import)

        return (os.environ.get('MALLOC_TRIM_THRESHOLD_'),
                {name: dask_worker.periodic_callbacks[name].callback_time
                 for name in ('tick', 'memory_monitor', 'profile')
                 if name in dask_worker.periodic_callbacks})

    with engine.local_cluster(1) as cluster, Client(cluster) as client:
        assert list(client.run(_quiet).values()) == [(None, {'tick': 1000, 'memory_monitor':
                                                             1000})]


def test_a_rerun_runs_only_the_missing_samples(ctx, in_process, tmp_path, monkeypatch):
    source, expected = in_process
    parts = sorted((source / engine.PARTS).glob('part-*.parquet'))
    (tmp_path / engine.PARTS).mkdir()
    (tmp_path / engine.SPEC_FILE).write_bytes((source / engine.SPEC_FILE).read_bytes())
    (tmp_path / engine.PARTS / parts[0].name).write_bytes(parts[0].read_bytes())
    (tmp_path / engine.PARTS / 'part-000000002-000000003.tmp').write_bytes(b'half a part')
    ran = []
    original = engine.evaluate_chunk
    monkeypatch.setattr(engine, 'evaluate_chunk',
                        lambda c, samples, rows: ran.append(list(samples)) or original(c, samples,
                                                                                       rows))
    found = engine.run(ctx, tmp_path, workers=0, chunk_size=4)
    assert ran == [[2, 3]]
    pd.testing.assert_frame_equal(found, expected, check_exact=True)
    assert not list((tmp_path / engine.PARTS).glob('*.tmp'))


def test_a_folder_of_another_spec_is_refused(in_process, tmp_path, capsys):
    source, _ = in_process
    other = write_spec(tmp_path, {**BASE, 'seed': 8})
    assert cli.main(['--spec', other, '--out', str(source), '--workers', '0']) == 2
    assert 'holds a sweep of another spec' in capsys.readouterr().err


@pytest.mark.slow
def test_a_killed_sweep_resumes_into_each_sample_once(in_process, tmp_path):
    _, expected = in_process
    path = write_spec(tmp_path, BASE)
    out = tmp_path / 'out'
    command = [sys.executable, '-m', 'pneu_offline.sweep.cli', '--spec', path, '--out', str(out),
               '--workers', '1', '--chunk-size', '2']
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                               start_new_session=True)
    deadline = time.monotonic() + 120
    while not list((out / engine.PARTS).glob('part-*.parquet')) and time.monotonic() < deadline:
        time.sleep(0.2)
    os.killpg(process.pid, signal.SIGKILL)  # the client and its cluster, mid-sweep
    process.wait()
    assert subprocess.run(command, capture_output=True, timeout=300).returncode == 0
    pd.testing.assert_frame_equal(engine.read_dataset(out), expected, check_exact=True)


def test_the_summary_equals_a_direct_computation_from_the_dataset(ctx, in_process):
    out, table = in_process
    result = summary.write(out, table, ctx.spec, ctx.factor_names)
    assert (out / 'summary.json').is_file() and (out / 'sweep.html').is_file()
    for number in ('i', 'ii', 'iii'):
        holds = table[f'holds_{number}'].dropna().astype(bool)
        entry = result['conclusions'][number]
        assert entry['tested'] == len(holds) and entry['probability'] == holds.mean()
        interval = binomtest(int(holds.sum()), len(holds)).proportion_ci(0.95, 'exact')
        assert entry['interval_95'] == [interval.low, interval.high]
        # judged on every response: the samples with a %C of the named factor on each
        named = {'i': ['C_Ts_m'], 'ii': ['C_OS_Ps', 'C_ITAE_Ps'], 'iii': ['C_Fmax_d']}[number]
        every = table[f'holds_{number}'][table[named].notna().all(axis=1)].dropna().astype(bool)
        assert entry['on_every_response']['tested'] == len(every)
        assert entry['on_every_response']['holds'] == int(every.sum())
    for response in RESPONSES:
        for factor in ctx.factor_names:
            values = table[f'C_{response}_{factor}'].dropna().to_numpy()
            expected = {str(q): float(np.quantile(values, q)) for q in summary.QUANTILES}
            found = result['contribution_pct'][response][factor]
            assert found == {'n': len(values), **expected}
    page = (out / 'summary.md').read_text()
    for number, entry in result['conclusions'].items():
        assert f'| ({number}) {entry["text"]} | {entry["tested"]} | {entry["holds"]} | ' \
               f'{entry["probability"]:.3f} (' in page
    # 4 samples: too few for the given-data indices, and the summary says so
    assert 'fewer than' in result['first_order']['Ts']['why_none']


def test_sobol_indices_name_the_unknown_that_decides(tmp_path):
    """A synthetic dataset on a Saltelli sample: %C of m on Ts set by the first unknown alone,
    so its first-order and total indices are near 1 and the other's near 0 (tolerance 0.1, the
    estimator's error at N = 256)."""
    drawn = spec.parse({**BASE, 'method': 'sobol', 'samples': 256}, Path('.'))
    unit = drawn.unit_draws()
    names = ['m', 'Ps', 'd']
    table = pd.DataFrame({f'C_{r}_{f}': 100.0 * unit[:, 0] for r in RESPONSES for f in names})
    entry = summary.sobol_indices(table, drawn, names)['Ts']
    assert entry['decides'] == 'coulomb_friction' and entry['clear']
    assert entry['ST']['coulomb_friction'] == pytest.approx(1.0, abs=0.1)
    assert abs(entry['S1']['error_gain']) < 0.1 and abs(entry['ST']['error_gain']) < 0.1


def test_first_order_indices_of_a_random_sample_name_the_unknown_that_decides():
    """A synthetic dataset on 1,000 independent draws: %C of m on Ts set by the first unknown
    alone, so its given-data first-order index is near 1 and the others' near 0 (tolerance 0.1,
    well above the estimator's bias of about 10 classes / 1,000 values); %C of Ps on OS set by
    the first and the third alike, so neither is clear of the other."""
    drawn = spec.parse({**BASE, 'samples': 1000}, Path('.'))
    unit = drawn.unit_draws()
    names = ['m', 'Ps', 'd']
    table = pd.DataFrame({'sample': np.arange(1000),
                          **{f'C_{r}_{f}': 100.0 * unit[:, 0] for r in RESPONSES for f in names}})
    table['C_OS_Ps'] = 50.0 * (unit[:, 0] + unit[:, 2])
    found = summary.first_order_indices(table, drawn, names)
    assert found['OS']['decides'] in ('coulomb_friction', 'error_gain')
    assert not found['OS']['clear']
    entry = found['Ts']
    assert entry['decides'] == 'coulomb_friction' and entry['clear'] and entry['n'] == 1000
    assert entry['S1']['coulomb_friction'] == pytest.approx(1.0, abs=0.1)
    assert abs(entry['S1']['error_gain']) < 0.1 and abs(entry['S1']['initial_state']) < 0.1


def test_a_response_some_sobol_samples_lack_gets_first_order_indices_from_the_others():
    """A synthetic Saltelli dataset: %C of Ps on OS set by the first unknown, missing where the
    third is below 0.25 (as when no trial overshoots) or the plant is invalid. No total indices
    (Saltelli's estimator needs every row), and the given-data first-order index of the first
    unknown, from the rows that have a value, near 1 (tolerance 0.1, as above)."""
    drawn = spec.parse({**BASE, 'method': 'sobol', 'samples': 256}, Path('.'))
    unit = drawn.unit_draws()
    names = ['m', 'Ps', 'd']
    table = pd.DataFrame({'sample': np.arange(len(unit)), 'error': '',
                          **{f'C_{r}_{f}': 100.0 * unit[:, 0] for r in RESPONSES for f in names}})
    table.loc[:4, 'error'] = 'coulomb_friction must not exceed breakaway_force'
    lacking = (unit[:, 2] < 0.25) | (table['error'] != '').to_numpy()
    table.loc[lacking, 'C_OS_Ps'] = np.nan
    found = summary.sobol_indices(table, drawn, names)
    entry = found['OS']
    assert 'ST' not in entry and entry['n'] == len(unit) - lacking.sum()
    assert entry['why_no_total'].startswith(f'{lacking.sum()} samples have no C_OS_Ps: 5 invalid')
    assert entry['decides'] == 'coulomb_friction' and entry['clear']
    assert entry['S1']['coulomb_friction'] == pytest.approx(1.0, abs=0.1)
    assert 'ST' in found['Ts']  # the responses every sample has keep Saltelli's estimate
    page = summary.markdown({**summary.summarize(table.assign(
        **{f'holds_{c}': pd.array([True] * len(table), dtype='boolean')
           for c in evaluate.CONCLUSIONS}, settled=27, Ts_mean=1.0, Ts_max=1.0, OS_max=1.0,
        fmax_median_dev=0.1, fmax_max_dev=0.1), drawn, names)}, names)
    assert 'OS: coulomb_friction (first order only)' in page and 'no total indices' in page
