"""The benchmarks' own arithmetic and page assembly (bench/ is run by hand, by `make bench`;
its measurements are not tests, but how it turns samples into figures and figures into the
page is)."""

import math
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parent.parent / 'bench'
sys.path.insert(0, str(BENCH))

import cpu  # noqa: E402
import run_all  # noqa: E402

ACTIVE = {'states published': 1000, 'lifecycle state': 'active'}
HELD = {'states published': 100, 'lifecycle state': 'inactive'}
NAN = math.nan


def _status(samples, diagnostics=ACTIVE):
    """A plant status as bench_lockstep.Diagnostics keeps it: its fourth item the values, its
    fifth the CPU samples [s] of the registered processes."""
    return (None, None, None, dict(diagnostics), samples)


@pytest.mark.parametrize('statuses, expected', [
    ([_status({'plant': 0.0}), _status({'plant': 0.4}), _status({'plant': 0.8})],
     {'plant': 400.0}),
    # the experiment registered one period late, starting up (0.9 s of CPU) while the plant
    # ticks, holding the plant for its first trial, and gone before the last: its CPU over its
    # own ticking periods after the hold, not its start-up, not diluted by the others
    ([_status({'plant': 0.0}), _status({'plant': 0.4, 'experiment': 1.0}),
      _status({'plant': 0.8, 'experiment': 1.9}),
      _status({'plant': 0.9, 'experiment': 2.0}, HELD),
      _status({'plant': 1.3, 'experiment': 2.2}),
      _status({'plant': 1.7, 'experiment': 2.45}), _status({'plant': 2.1, 'experiment': NAN})],
     {'plant': 400.0, 'experiment': 250.0}),
    # an experiment whose hold of the plant was never seen: no figure, and no total, rather
    # than its start-up as ticks or a total without it
    ([_status({'plant': 0.0}), _status({'plant': 0.4, 'experiment': 1.0}),
      _status({'plant': 0.8, 'experiment': 1.9})], {'plant': 400.0, 'experiment': NAN}),
    # a period in which the plant did not tick throughout does not count
    ([_status({'plant': 0.0}), _status({'plant': 0.9}, {'states published': 10,
                                                        'lifecycle state': 'active'}),
      _status({'plant': 1.3})], {'plant': 400.0}),
    ([_status({'plant': 0.0})], {}),
], ids=['one-process', 'late-and-gone-process', 'late-process-no-hold', 'idle-period',
        'no-period'])
def test_cpu_per_tick_counts_each_process_over_its_own_periods(statuses, expected):
    """CPU per tick [us] within 1e-9 us; the total is the sum of the processes'."""
    found = cpu.cpu_per_tick(statuses)
    if not expected:
        assert found == {}
        return
    assert found.pop('total') == pytest.approx(sum(expected.values()), abs=1e-9, nan_ok=True)
    assert found == pytest.approx(expected, abs=1e-9, nan_ok=True)


def test_a_failed_benchmark_is_one_line_on_the_page_and_the_others_still_render(monkeypatch):
    """A benchmark that failed, and one whose lines raise, each become one line naming it."""
    import floor

    def broken(figures):
        raise KeyError('policies')

    monkeypatch.setattr(floor, 'lines', broken)
    figures = {'pingpong': {}, 'pingpong_load': '1.00', 'lockstep': {'error': 'lockstep failed'},
               'fifo': [], 'normal': [], 'two_processes': [], 'floor': {'forms': {}},
               'driver_double': {'error': 'bench_driver_double failed: no double'},
               'container': {'skip': 'no podman here'}}
    page = '\n'.join(run_all.graph_block(figures))
    assert "- floor failed: 'policies'" in page
    assert '- bench_driver_double failed: no double' in page
    assert '- not measured: no podman here' in page


def _floor_row(cpu: dict) -> dict:
    """One form's row of floor.measure (what floor.lines reads)."""
    return {'cpu': {**cpu, 'total': sum(cpu.values())}, 'label': 'a form',
            'total_range': (0.0, 1.0), 'recorded': 1.0, 'wakeups': {'total': 1.0},
            'answered': 1.0, 'latency_p99_ms': 0.3, 'shm': True, 'policies': {}}


@pytest.mark.parametrize('controller, composed, verdicts', [
    pytest.param(200.0, 300.0, ['2.00 x the raw ping-pong\'s CPU per side with no work at all, '
                                'above the 1.3 x target: out of reach',
                                '300 us of CPU per tick with no work at all, leaving 150 us'],
                 id='controller-out-of-reach-composed-within'),
    pytest.param(120.0, 500.0, ['1.20 x the raw ping-pong\'s CPU per side with no work at all, '
                                'within the 1.3 x target',
                                '500 us of CPU per tick with no work at all, above the 450 us '
                                'target'], id='controller-within-composed-above'),
])
def test_the_floor_names_the_targets_it_puts_out_of_reach(controller, composed, verdicts):
    """bench/floor.py's lines say, for the controller in a process of its own (form a) and for
    the composed graph (form b), whether the floor alone puts issue 21's target out of reach
    (against the raw ping-pong side of the same run: 100 us here)."""
    import floor

    figures = {'pingpong_raw': (5000.0, 100.0), 'priority': 10, 'rounds': 2, 'seconds': 3.0,
               'load_before': '1.00', 'load_after': '1.00', 'target_us': 450.0,
               'forms': {'a': _floor_row({'plant': 300.0, 'controller': controller,
                                          'recorder': 100.0}),
                         'b': _floor_row({'plant+controller': composed - 100.0,
                                          'recorder': 100.0})}}
    page = '\n'.join(floor.lines(figures))
    for verdict in verdicts:
        assert verdict in page
