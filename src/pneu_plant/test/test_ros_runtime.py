"""Stopping on signals: the flag handlers of ``init`` and the interrupting block."""

import os
import signal
import time

import pytest

from pneu_plant import ros_runtime


@pytest.mark.parametrize('stop_signal', [signal.SIGINT, signal.SIGTERM], ids=['INT', 'TERM'])
def test_a_stop_signal_interrupts_long_work_at_once(stop_signal):
    before = signal.getsignal(stop_signal)
    start = time.monotonic()
    with pytest.raises(KeyboardInterrupt), ros_runtime.stop_signals_interrupt():
        os.kill(os.getpid(), stop_signal)
        time.sleep(10.0)  # the "analysis": must not run to its end
    assert time.monotonic() - start < 5.0
    assert signal.getsignal(stop_signal) is before
