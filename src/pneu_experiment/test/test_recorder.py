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
    recorder.add(STATE, [_state(10_000 * MS)], [1_000 * MS])
    recorder.open(start, 1.0)
    recorder.add(STATE, [_state(first + k * PERIOD_NS) for k in range(5)],
                 [1_000 * MS + (k + 1) * MS for k in range(5)])
    assert recorder.stamp_step is None
    recorder.add(STATE, [_state(first + 10_005 * MS)], [1_006 * MS])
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


def _reference_note(state, stamps, receipts):
    """The stall checks' bookkeeping one state at a time (the rule ``_note_states`` keeps for a
    whole pass): whether a new state came, and ``stamp_step``."""
    previous, received_before = state['previous'], state['received_before']
    new = False
    for stamp_ns, receive_ns in zip(stamps, receipts, strict=True):
        new = new or previous is None or stamp_ns != previous
        if previous is not None and state['step'] is None:
            ahead = (0 if received_before is None
                     else (stamp_ns - previous) - (receive_ns - received_before))
            if stamp_ns < previous:
                state['step'] = (previous, stamp_ns - previous - PERIOD_NS)
            elif ahead > CLOCK_JUMP_NS:
                state['step'] = (previous, ahead)
        previous, received_before = stamp_ns, receive_ns
    state['previous'], state['received_before'] = previous, received_before
    return new


@pytest.mark.parametrize('pairs', [
    pytest.param(ticks(12), id='steady'),
    pytest.param(ticks(4) + [(3 * MS, 4 * MS)] * 5 + ticks(3, 4 * MS, 9 * MS), id='held'),
    pytest.param(ticks(4) + ticks(8, 10_005 * MS, 5 * MS), id='forward'),
    pytest.param(ticks(5, 10_000 * MS) + ticks(7, 4 * MS, 5 * MS), id='back'),
    pytest.param(ticks(3) + ticks(3, 10_005 * MS, 3 * MS) + ticks(6, 2 * MS, 6 * MS),
                 id='forward-then-back'),
    pytest.param(ticks(6) + ticks(6, 6 * MS + CLOCK_JUMP_NS, 6 * MS), id='exactly-the-limit'),
    pytest.param(ticks(6) + ticks(6, 6 * MS + CLOCK_JUMP_NS + 1, 6 * MS), id='just-beyond'),
    pytest.param(ticks(4) + [(5 * MS, 4 * MS), (3 * MS, 5 * MS)] + ticks(6, 4 * MS, 6 * MS),
                 id='back-to-the-previous-stamp'),
])
@pytest.mark.parametrize('size', [1, 2, 5, 12], ids=lambda size: f'passes-of-{size}')
@pytest.mark.parametrize('window', [False, True], ids=['paced', 'new-window'])
def test_a_pass_of_states_is_noted_as_its_states_one_by_one(pairs, size, window):
    """Whatever the passes: the same step, and a new state noted exactly in the passes that
    hold one (a pass that repeats the previous stamp is a held driver's)."""
    recorder = SimpleNamespace(latest_state=(0, b''), _latest_receive_ns=None if window else 0,
                               stamp_step=None, last_state_wall=None, last_new_state_wall=None)
    reference = {'previous': 0, 'received_before': recorder._latest_receive_ns, 'step': None}
    for start in range(0, len(pairs), size):
        stamps, receipts = zip(*pairs[start:start + size], strict=True)
        recorder.last_new_state_wall = None
        Recorder._note_states(recorder, list(stamps), list(receipts), b'')
        assert (recorder.last_new_state_wall is not None) == _reference_note(
            reference, stamps, receipts)
        assert recorder.stamp_step == reference['step']
    assert recorder.latest_state[0] == pairs[-1][0]
