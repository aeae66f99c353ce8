"""LoopQuality's period figures: the states published, and the tick period error's p99 and
maximum as a full sort gives them (the node takes them from the top of the magnitudes only)."""

import random

import pytest

from pneu_plant.loop_quality import (
    DIAG_PERIOD_ERROR_MAX,
    DIAG_PERIOD_ERROR_P99,
    DIAG_PUBLISHED,
    LoopQuality,
)


@pytest.mark.parametrize('count', [1, 2, 99, 100, 101, 1000, 1001, 5000],
                         ids=lambda count: f'{count}-ticks')
def test_period_error_p99_and_max_are_those_of_the_sorted_magnitudes(count):
    """Exact (the same integers [ns] / 1e6), for errors of both signs and repeated values."""
    generator = random.Random(count)
    errors = [generator.choice([-1, 1]) * generator.randrange(0, 3_000_000)
              for _ in range(count)]
    errors[count // 2] = -max(abs(e) for e in errors) - 1  # the largest magnitude: negative
    quality = LoopQuality()
    quality.errors_ns = list(errors)
    values = quality.values(end_period=False)
    ordered = sorted(abs(e) for e in errors)
    assert values[DIAG_PERIOD_ERROR_P99] == ordered[int(0.99 * (count - 1))] / 1e6
    assert values[DIAG_PERIOD_ERROR_MAX] == ordered[-1] / 1e6


def test_states_published_counts_each_stamp_once_ticked_or_not():
    """'states published' counts every state that can be answered, ticked or not (the one an
    activation or a reset publishes), and a re-published state (the same stamp) once, so the
    states answered never exceed it."""
    quality = LoopQuality()
    for stamp_ns in (0, 0, 1_000_000, 2_000_000, 2_000_000):  # activation, re-sent, ticks
        quality.publish(stamp_ns)
    quality.ticks = 2
    assert quality.values(end_period=False)[DIAG_PUBLISHED] == 3
