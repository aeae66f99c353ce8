"""Lockstep on the emulator: the plant runs at most a bounded window ahead of what the
recorder acknowledged, so a recorder starved of CPU makes the plant wait instead of losing
samples. ROS-free: the node feeds it acknowledgements and asks it before each tick.

A recorder that stops acknowledging does not stop the plant: after ``timeout`` of holding, the
plant goes on without it (counted in ``timeouts``) until an acknowledgement newer than the last
one comes. With no recorder (nothing ever acknowledged, or its publisher gone) the plant ticks as
fast as the controller answers, as before.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class RecorderWindow:
    """The hold rule of the recorder window.

    Parameters
    ----------
    window_ns : int
        How far [ns] a tick's stamp may run ahead of the newest acknowledged stamp.
    timeout : float
        Longest hold [s] before the plant goes on without the recorder.
    """

    window_ns: int
    timeout: float
    acked_ns: int | None = None  # the newest acknowledged stamp [ns]
    present: bool = False  # a recorder acknowledges
    held_since: float | None = None  # [s] monotonic, of the current hold
    gave_up_at_ns: int | None = None  # the acknowledgement the plant stopped waiting for
    holds: int = 0  # ticks held (counted once per hold)
    timeouts: int = 0

    def acknowledged(self, stamp_ns: int) -> None:
        """The recorder holds every sample up to ``stamp_ns`` [ns]."""
        if self.acked_ns is None or stamp_ns > self.acked_ns:
            self.acked_ns = stamp_ns
        self.present = True
        if self.gave_up_at_ns is not None and stamp_ns > self.gave_up_at_ns:
            self.gave_up_at_ns = None  # it is back: wait for it again

    def recorder_gone(self) -> None:
        """No publisher of acknowledgements is left: tick without the window."""
        self.present = False
        self.held_since = None

    def allows(self, stamp_ns: int, now: float) -> bool:
        """Whether the tick stamped ``stamp_ns`` [ns] may be published at ``now`` [s]."""
        if not self.present or self.gave_up_at_ns is not None \
                or stamp_ns - self.acked_ns <= self.window_ns:
            self.held_since = None
            return True
        if self.held_since is None:
            self.held_since = now
            self.holds += 1
            return False
        if now - self.held_since > self.timeout:
            self.timeouts += 1
            self.gave_up_at_ns = self.acked_ns
            self.held_since = None
            return True
        return False
