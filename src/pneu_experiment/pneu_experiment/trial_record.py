"""One trial's record, ROS-free: the serialized messages as they were received, kept in memory
while the trial runs (so nothing is deserialized or written in the 1 kHz loop), then judged and
reduced after it.

* **Completeness.** On the emulator's 1 ms grid every tick of the trial must be present on every
  stream (and, in lockstep, answered). A physical rig has no grid: its record is complete when
  the state rate stays within ``rate_tolerance`` of the nominal rate and no interval between
  states is longer than ``max_gap``; pressures, when the driver publishes them, are held to the
  same rule.
* **Loop quality.** The fraction of states answered by a command, the latency of the answers
  (command receive time minus the receive time of the state it answers, both on the recorder's
  clock: the loop as a third node sees it), the state rate, its gaps and the samples missing
  from it, and the driver's watchdog trips. ``loop_problems`` says which limit a trial broke.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

import pneu_recording as recording
from pneu_contract import contract


@dataclass(frozen=True)
class LoopLimits:
    """Limits a realtime or physical trial's loop must keep to count as ``ok``.

    ``min_answered``: fraction of states answered; ``max_latency_p99`` [s]; ``max_skipped``:
    fraction of the trial's samples missing from the state stream; ``max_watchdog_trips``.
    """

    min_answered: float = 0.99
    max_latency_p99: float = 0.005
    max_skipped: float = 0.001
    max_watchdog_trips: int = 0


@dataclass(frozen=True)
class RecordRules:
    """When a record without a 1 ms grid is complete: state rate within ``rate_tolerance``
    (fraction) of ``nominal_rate`` [Hz], no interval between samples above ``max_gap`` [s]."""

    nominal_rate: float = contract.NOMINAL_STATE_RATE
    rate_tolerance: float = 0.05
    max_gap: float = 0.02


@dataclass
class TrialRecord:
    """The messages of one trial window [start_ns, end_ns) of the driver's clock.

    ``add`` keeps every message as received: (receive time [ns, recorder clock], stamp [ns,
    driver clock; for a command the stamp it answers; None if unstamped], CDR bytes).
    """

    start_ns: int
    end_ns: int
    messages: dict = field(default_factory=dict)  # topic -> list of (receive_ns, stamp_ns, data)

    def extend(self, topic: str, receipts, stamps, datas) -> None:
        """Keep messages of ``topic`` (a recorder's pass), oldest first.

        Parameters
        ----------
        topic : str
        receipts : sequence of int
            Their receive times [ns, recorder clock].
        stamps : sequence of int or None
            Their stamps [ns, driver clock].
        datas : sequence of bytes
            Their CDR bytes.
        """
        self.messages.setdefault(topic, []).extend(zip(receipts, stamps, datas, strict=True))

    def in_window(self, topic: str) -> list:
        """The messages of ``topic`` whose stamp lies in the trial window (``in_trial``, the
        project's one window rule; all if unstamped), first receipt of each stamp only (a state
        re-published while the plant waited is the same sample)."""
        seen, kept = set(), []
        for receive_ns, stamp_ns, data in self.messages.get(topic, []):
            if stamp_ns is None:
                kept.append((receive_ns, stamp_ns, data))
            elif recording.in_trial(stamp_ns, self.start_ns, self.end_ns) \
                    and stamp_ns not in seen:
                seen.add(stamp_ns)
                kept.append((receive_ns, stamp_ns, data))
        return kept

    def stamps(self, topic: str) -> np.ndarray:
        """Sorted unique stamps [ns] of ``topic`` in the window."""
        return np.array(sorted(s for _, s, _ in self.in_window(topic) if s is not None),
                        dtype=np.int64)


def missing_on_grid(stamps: np.ndarray, start_ns: int, end_ns: int, period_ns: int) -> int:
    """How many ticks of the grid start_ns + k period_ns in [start_ns, end_ns) have no stamp."""
    expected = np.arange(start_ns, end_ns, period_ns, dtype=np.int64)
    return int(expected.size - np.isin(expected, stamps).sum())


def stream_quality(stamps: np.ndarray, start_ns: int, end_ns: int,
                   nominal_rate: float = contract.NOMINAL_STATE_RATE) -> dict:
    """State rate [Hz], longest interval [s], intervals longer than 1.5 nominal periods, and the
    samples missing (in those intervals, and before the first / after the last sample)."""
    period = 1.0 / nominal_rate
    if stamps.size < 2:
        return {'state_rate': math.nan, 'max_gap': (end_ns - start_ns) * 1e-9, 'gaps': 0,
                'skipped_ticks': int(round((end_ns - start_ns) * 1e-9 / period))}
    intervals = np.diff(stamps) * 1e-9
    long = intervals[intervals > 1.5 * period]
    edges = ((stamps[0] - start_ns) + (end_ns - stamps[-1])) * 1e-9
    skipped = int(np.sum(np.round(long / period) - 1)) + max(int(round(edges / period)) - 1, 0)
    return {'state_rate': float((stamps.size - 1) / (intervals.sum())),
            'max_gap': float(max(intervals.max(), (stamps[0] - start_ns) * 1e-9,
                                 (end_ns - stamps[-1]) * 1e-9)),
            'gaps': int(long.size), 'skipped_ticks': skipped}


def answer_quality(states: list, commands: list) -> dict:
    """Fraction of states answered and the answers' latency percentiles [s].

    ``states``/``commands``: (receive_ns, stamp_ns, ...) tuples; a command's stamp is the state
    it answers. The first answer to each state counts.
    """
    received = {stamp: receive for receive, stamp, *_ in states}
    answered = {}
    for receive, stamp, *_ in commands:
        if stamp in received and stamp not in answered:
            answered[stamp] = receive
    if not received:
        return {'answered': math.nan, 'latency_p50': math.nan, 'latency_p99': math.nan}
    # The receipts of two streams are taken on two sockets: under load a command can be
    # stamped received a few microseconds before the state it answers. The loop's latency is
    # not negative; the recorder's view bounds it from below, so at 0.
    latency = np.maximum(np.array([answered[s] - received[s] for s in answered],
                                  dtype=float), 0.0) * 1e-9
    return {'answered': len(answered) / len(received),
            'latency_p50': float(np.percentile(latency, 50)) if latency.size else math.nan,
            'latency_p99': float(np.percentile(latency, 99)) if latency.size else math.nan}


def loop_problems(quality: dict, limits: LoopLimits, n_samples: int) -> list[str]:
    """The loop limits a trial broke, each with its figure ('answered 93.1 % < 99 %')."""
    problems = []
    answered = quality.get('answered', math.nan)
    if not answered >= limits.min_answered:
        problems.append(f'answered {100 * answered:.1f} % < {100 * limits.min_answered:g} %')
    p99 = quality.get('latency_p99', math.nan)
    if not p99 <= limits.max_latency_p99:
        problems.append(f'p99 latency {1e3 * p99:.1f} ms > {1e3 * limits.max_latency_p99:g} ms')
    skipped = quality.get('skipped_ticks', 0)
    if n_samples and skipped > limits.max_skipped * n_samples:
        problems.append(f'{skipped} of {n_samples} samples skipped > '
                        f'{100 * limits.max_skipped:g} %')
    trips = quality.get('watchdog_trips', math.nan)
    if isinstance(trips, (int, float)) and math.isfinite(trips) \
            and trips > limits.max_watchdog_trips:
        problems.append(f'{int(trips)} watchdog trip(s)')
    return problems


def grid_problems(record: TrialRecord, topics, period_ns: int) -> list[str]:
    """Ticks missing from each of ``topics`` on the emulator's grid."""
    total = (record.end_ns - record.start_ns) // period_ns
    problems = []
    for topic in topics:
        missing = missing_on_grid(record.stamps(topic), record.start_ns, record.end_ns,
                                  period_ns)
        if missing:
            problems.append(f'{topic} misses {missing} of {total} ticks')
    return problems


def rate_problems(record: TrialRecord, topics, rules: RecordRules) -> list[str]:
    """Streams whose rate or longest gap break ``rules`` (a record without a grid)."""
    problems = []
    for topic in topics:
        stamps = record.stamps(topic)
        quality = stream_quality(stamps, record.start_ns, record.end_ns, rules.nominal_rate)
        rate, gap = quality['state_rate'], quality['max_gap']
        if not abs(rate - rules.nominal_rate) <= rules.rate_tolerance * rules.nominal_rate:
            problems.append(f'{topic} at {rate:.0f} Hz, outside {rules.nominal_rate:g} Hz '
                            f'+- {100 * rules.rate_tolerance:g} %')
        if gap > rules.max_gap:
            problems.append(f'{topic} has a gap of {1e3 * gap:.1f} ms > '
                            f'{1e3 * rules.max_gap:g} ms')
    return problems
