"""A trial's record: completeness on the emulator's grid and without one, and the loop quality."""

import math

import numpy as np
import pytest

from pneu_experiment.trial_record import (
    LoopLimits,
    RecordRules,
    TrialRecord,
    answer_quality,
    grid_problems,
    loop_problems,
    missing_on_grid,
    rate_problems,
    stream_quality,
)

MS = 1_000_000  # [ns]
START = 7 * MS


def grid_record(ticks=100, drop=(), command_latency_ms=0.3, unanswered=()):
    record = TrialRecord(START, START + ticks * MS)
    states = [START + k * MS for k in range(ticks) if k not in drop]
    answered = [stamp for stamp in states if (stamp - START) // MS not in unanswered]
    _extend(record, 'state', [stamp + 100_000 for stamp in states], states)
    _extend(record, 'command', [stamp + 100_000 + int(command_latency_ms * MS)
                                for stamp in answered], answered)
    return record


def _extend(record, topic, receipts, stamps, datas=None):
    """``record.extend`` of messages with empty bytes unless ``datas`` are given."""
    record.extend(topic, receipts, stamps, [b''] * len(stamps) if datas is None else datas)


def test_the_window_keeps_the_first_receipt_of_each_stamp_only():
    record = TrialRecord(START, START + 3 * MS)
    # the previous trial's; one, again; another; after (the window is [start, end))
    _extend(record, 'state', [1, 2, 3, 4, 5],
            [START - MS, START, START, START + 2 * MS, START + 3 * MS],
            [b'before', b'a', b're-published', b'b', b'after'])
    assert [data for _, _, data in record.in_window('state')] == [b'a', b'b']
    np.testing.assert_array_equal(record.stamps('state'), [START, START + 2 * MS])


@pytest.mark.parametrize('drop, expected', [
    pytest.param((), 0, id='complete'), pytest.param((5,), 1, id='one'),
    pytest.param((0, 99), 2, id='both-ends'), pytest.param(range(100), 100, id='all')])
def test_missing_ticks_on_the_grid(drop, expected):
    record = grid_record(drop=set(drop))
    assert missing_on_grid(record.stamps('state'), START, START + 100 * MS, MS) == expected
    problems = grid_problems(record, ['state'], MS)
    assert problems == ([f'state misses {expected} of 100 ticks'] if expected else [])


def test_stream_quality_counts_gaps_and_missing_samples():
    stamps = np.array([START + k * MS for k in range(100) if k not in (10, 11, 12, 50)])
    quality = stream_quality(stamps, START, START + 100 * MS)
    assert quality['gaps'] == 2
    assert quality['skipped_ticks'] == 4
    assert quality['max_gap'] == pytest.approx(4e-3)
    assert quality['state_rate'] == pytest.approx(95 / 0.099)


def test_a_jittered_stream_without_a_grid_is_complete():
    rng = np.random.default_rng(3)
    stamps = START + np.cumsum(rng.normal(1.0, 0.1, 2000)).astype(float) * MS
    record = TrialRecord(START, int(stamps[-1]) + MS)
    stamps = [int(stamp) for stamp in stamps.astype(np.int64)]
    _extend(record, 'state', stamps, stamps)
    assert rate_problems(record, ['state'], RecordRules()) == []
    assert missing_on_grid(record.stamps('state'), record.start_ns, record.end_ns, MS) > 100


@pytest.mark.parametrize('rate, gap, needles', [
    pytest.param(500.0, None, ['at 500 Hz, outside 1000 Hz +- 5 %'], id='500Hz'),
    pytest.param(1000.0, 50, ['has a gap of 51.0 ms > 20 ms'], id='gap'),
])
def test_a_stream_off_its_rate_or_with_a_gap_is_incomplete(rate, gap, needles):
    period = int(1e9 / rate)
    stamps = [START + k * period for k in range(int(rate))]
    if gap is not None:
        stamps = [s for s in stamps if not START + 100 * MS < s <= START + (100 + gap) * MS]
    record = TrialRecord(START, START + 1000 * MS)
    _extend(record, 'state', stamps, stamps)
    problems = rate_problems(record, ['state'], RecordRules())
    for needle in needles:
        assert any(needle in p for p in problems), problems


def test_answer_quality_is_the_answered_fraction_and_the_latency():
    record = grid_record(command_latency_ms=0.4, unanswered=set(range(0, 100, 10)))
    quality = answer_quality(record.in_window('state'), record.in_window('command'))
    assert quality['answered'] == pytest.approx(0.9)
    assert quality['latency_p50'] == pytest.approx(0.4e-3)
    assert quality['latency_p99'] == pytest.approx(0.4e-3)
    nothing = answer_quality(record.in_window('state'), [])
    assert nothing['answered'] == 0.0 and math.isnan(nothing['latency_p99'])


@pytest.mark.parametrize('quality, needle', [
    pytest.param({'answered': 0.931}, 'answered 93.1 % < 99 %', id='answered'),
    pytest.param({'answered': 1.0, 'latency_p99': 0.012}, 'p99 latency 12.0 ms > 5 ms',
                 id='latency'),
    pytest.param({'answered': 1.0, 'latency_p99': 0.001, 'skipped_ticks': 5},
                 '5 of 1000 samples skipped > 0.1 %', id='skipped'),
    pytest.param({'answered': 1.0, 'latency_p99': 0.001, 'watchdog_trips': 2},
                 '2 watchdog trip(s)', id='trips'),
])
def test_loop_problems_name_the_broken_limit(quality, needle):
    assert needle in loop_problems(quality, LoopLimits(), 1000)


def test_a_good_loop_has_no_problems():
    quality = {'answered': 0.999, 'latency_p99': 0.0008, 'skipped_ticks': 1,
               'watchdog_trips': 0}
    assert loop_problems(quality, LoopLimits(), 1000) == []
    assert loop_problems({**quality, 'watchdog_trips': math.nan}, LoopLimits(), 1000) == []
