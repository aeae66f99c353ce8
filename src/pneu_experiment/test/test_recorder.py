"""The recorder's view of the driver's clock: a step back or forward ends the trial, a driver
that stalls or drops samples does not (its stamps and their receipts advance alike)."""

import time
from types import SimpleNamespace

import pytest

from pneu_contract import cdr
from pneu_experiment.recorder import CLOCK_JUMP_NS, PERIOD_NS, STATE, Recorder

MS = 1_000_000  # [ns]


def _states(pairs):
    """Feed (stamp [ns], receive time [ns]) pairs, in passes of one, to a fresh recorder's
    state bookkeeping; its ``stamp_step``."""
    recorder = SimpleNamespace(latest_state=None, _latest_receive_ns=None, stamp_step=None,
                               last_state_wall=None, last_new_state_wall=None)
    for stamp, receive in pairs:
        Recorder._note_states(recorder, [stamp], [receive], b'')
    return recorder.stamp_step


def ticks(count, stamp0=0, receive0=0):
    return [(stamp0 + k * PERIOD_NS, receive0 + k * MS) for k in range(count)]


@pytest.mark.parametrize('pairs, step', [
    pytest.param(ticks(5), None, id='steady'),
    pytest.param(ticks(5) + ticks(5, 2000 * MS, 2000 * MS), None, id='stalled 2 s'),
    pytest.param(ticks(5) + ticks(5, 500 * MS, 5 * MS), None, id='495 ms ahead: under the limit'),
    pytest.param(ticks(5) + ticks(5, 10_005 * MS, 5 * MS), (4 * MS, 10_000 * MS),
                 id='forward 10 s'),
    pytest.param(ticks(5, 10_000 * MS) + ticks(5, 4 * MS, 5 * MS), (10_004 * MS, -10_001 * MS),
                 id='back 10 s'),
    pytest.param(ticks(5) + [(4 * MS, 5 * MS)], None, id='repeated stamp'),  # the stall check's
])
def test_a_stepped_driver_clock_is_told_from_a_stall(pairs, step):
    assert _states(pairs) == step


def test_the_forward_limit_is_beyond_any_gap_a_record_may_have():
    assert CLOCK_JUMP_NS >= 20 * PERIOD_NS  # gaps up to max_gap (20 ms) are the record's matter


def _recorder():
    return Recorder(SimpleNamespace(resolve_topic_name=lambda topic: topic), loop=None)


def _state(stamp_ns):
    return cdr.STATE.pack(stamp_ns, 0.0, 0.0, 0.0)


@pytest.mark.parametrize('start, first', [(10_000 * MS, 10_001 * MS), (20_000 * MS, 20_000 * MS)],
                         ids=['window at the latest state', 'window after a reset'])
def test_a_pause_before_the_window_is_no_clock_step(start, first):
    """The experiment paused 0.7 s before opening the window; the states queued meanwhile
    were received at their own pace: no step (the pause is no driver's)."""
    recorder = _recorder()
    recorder.add(STATE, [(_state(10_000 * MS), 1_000 * MS)])
    recorder.open(start, 1.0)
    recorder.add(STATE, [(_state(first + k * PERIOD_NS), 1_000 * MS + (k + 1) * MS)
                         for k in range(5)])
    assert recorder.stamp_step is None
    recorder.add(STATE, [(_state(first + 10_005 * MS), 1_006 * MS)])
    assert recorder.stamp_step == (first + 4 * PERIOD_NS, 10_000 * MS)  # a real step still is


def test_a_pass_is_recorded_as_received_with_its_receive_times():
    """Every message of a pass is kept, in order, with its stamp and its bytes; a receive
    time the middleware did not give (0) is the pass's own."""
    recorder = _recorder()
    recorder.open(0, 1.0)
    record_batch = recorder._callback_for(STATE)
    datas = [_state(k * PERIOD_NS) for k in range(3)]
    before = time.time_ns()
    record_batch([(datas[0], {'received_timestamp': 11}), (datas[1], {'received_timestamp': 0}),
                  (datas[2], {'received_timestamp': 13})])
    kept = recorder.record.messages[STATE]
    assert [(stamp, data) for _, stamp, data in kept] == [(k * PERIOD_NS, datas[k])
                                                          for k in range(3)]
    assert kept[0][0] == 11 and kept[2][0] == 13
    assert before <= kept[1][0] <= time.time_ns()
    assert recorder.latest_state == (2 * PERIOD_NS, datas[2])
