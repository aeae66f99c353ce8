"""The recorder's view of the driver's clock: a step back or forward ends the trial, a driver
that stalls or drops samples does not (its stamps and their receipts advance alike)."""

from types import SimpleNamespace

import pytest

from pneu_experiment.recorder import CLOCK_JUMP_NS, PERIOD_NS, Recorder

MS = 1_000_000  # [ns]


def _states(pairs):
    """Feed (stamp [ns], receive time [ns]) pairs, in passes of one, to a fresh recorder's
    state bookkeeping; its ``stamp_step``."""
    recorder = SimpleNamespace(latest_state=None, _latest_receive_ns=None, stamp_step=None,
                               last_state_wall=None, last_new_state_wall=None)
    for stamp, receive in pairs:
        Recorder._note_states(recorder, [stamp], [(b'', receive)])
    return recorder.stamp_step


def ticks(count, stamp0=0, receive0=0):
    return [(stamp0 + k * PERIOD_NS, receive0 + k * MS) for k in range(count)]


@pytest.mark.parametrize('pairs, step', [
    pytest.param(ticks(5), None, id='steady'),
    pytest.param(ticks(5) + ticks(5, 2000 * MS, 2000 * MS), None, id='stalled 2 s'),
    pytest.param(ticks(5) + ticks(5, 500 * MS, 5 * MS), None, id='skipped 495 ms at once'),
    pytest.param(ticks(5) + ticks(5, 10_005 * MS, 5 * MS), (4 * MS, 10_000 * MS),
                 id='forward 10 s'),
    pytest.param(ticks(5, 10_000 * MS) + ticks(5, 4 * MS, 5 * MS), (10_004 * MS, -10_001 * MS),
                 id='back 10 s'),
    pytest.param(ticks(5) + [(4 * MS, 5 * MS)], None, id='repeated stamp'),  # the stall check's
])
def test_a_stepped_driver_clock_is_told_from_a_stall(pairs, step):
    assert _states(pairs) == step


def test_the_forward_limit_is_beyond_any_gap_the_record_checks_allow():
    assert CLOCK_JUMP_NS >= 100 * PERIOD_NS  # gaps of up to 20 ms are a record's own matter
