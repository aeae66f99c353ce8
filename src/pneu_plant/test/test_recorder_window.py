"""The recorder window's hold rule (lockstep), ROS-free: a tick waits while it would run more
than the window ahead of the recorder, never without a recorder, and at most ``timeout``."""

import pytest

from pneu_plant.recorder_window import RecorderWindow

MS = 1_000_000  # [ns]


def window(acked=None):
    w = RecorderWindow(window_ns=100 * MS, timeout=1.0)
    if acked is not None:
        w.acknowledged(acked)
    return w


def test_without_a_recorder_every_tick_runs():
    assert window().allows(10_000 * MS, now=0.0)


@pytest.mark.parametrize('stamp, allowed', [
    pytest.param(100 * MS, True, id='inside'),
    pytest.param(200 * MS, True, id='at-the-edge'),
    pytest.param(201 * MS, False, id='one-tick-beyond'),
])
def test_a_tick_runs_only_inside_the_window(stamp, allowed):
    assert window(acked=100 * MS).allows(stamp, now=0.0) is allowed


def test_a_held_tick_runs_once_the_recorder_catches_up():
    w = window(acked=100 * MS)
    assert not w.allows(250 * MS, now=0.0)
    w.acknowledged(150 * MS)
    assert w.allows(250 * MS, now=0.01)
    assert w.holds == 1 and w.timeouts == 0


def test_a_silent_recorder_is_waited_for_at_most_the_timeout_then_again_once_it_is_back():
    w = window(acked=100 * MS)
    assert not w.allows(250 * MS, now=0.0)
    assert not w.allows(250 * MS, now=0.9)
    assert w.allows(250 * MS, now=1.01)  # gone on without it
    assert w.timeouts == 1
    assert w.allows(5000 * MS, now=1.02)  # not waited for again ...
    w.acknowledged(4990 * MS)  # ... until it acknowledges something new
    assert not w.allows(5100 * MS, now=1.03)


def test_a_recorder_that_left_is_not_waited_for():
    w = window(acked=100 * MS)
    w.recorder_gone()
    assert w.allows(10_000 * MS, now=0.0)


def test_acknowledgements_never_go_back():
    w = window(acked=150 * MS)
    w.acknowledged(120 * MS)  # a late, older one
    assert w.acked_ns == 150 * MS
