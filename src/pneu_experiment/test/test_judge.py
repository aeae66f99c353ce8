"""The judge on records in the wrong units (``pneu_experiment.judge``, ROS-free: the records
hold decoded tuples, the decoders pass them through): a position in mm, gauge pressures and a
rest reading that is not atmospheric fail the trial with the plausibility line and no metrics;
readings in the contract's units get their metrics and status."""

import math

import numpy as np
import pytest

from pneu_contract.plausibility import ATMOSPHERE, Limits
from pneu_experiment.judge import Rules, judge
from pneu_experiment.trial_record import LoopLimits, RecordRules, TrialRecord

MS = 1_000_000  # [ns]
START = 5 * MS
SUPPLY = 0.4e6  # [Pa gauge]
LIMITS = Limits(0.2, SUPPLY)
RULES = Rules(grid=True, answered_grid=False, loop_checked=False, limits=LoopLimits(),
              record=RecordRules(), vented_start=True)


def record(position_scale=1.0, pressure_offset=0.0, rest=ATMOSPHERE, ticks=2000):
    """A 0 -> 0.1 m step in the contract's units, then scaled and offset as a driver might."""
    trial = TrialRecord(START, START + ticks * MS)
    messages = {}  # topic -> its (stamp, values) per tick
    for k in range(ticks):
        t, stamp = k * 1e-3, START + k * MS
        x = 0.1 * (1.0 - math.exp(-t / 0.1))
        v = math.exp(-t / 0.1)
        messages.setdefault('piston/joint_states', []).append(
            (stamp, position_scale * x, position_scale * v, 10.0))
        p1 = rest if k == 0 else ATMOSPHERE + SUPPLY * (1.0 - math.exp(-t / 0.05))
        for topic, pressure in (('chamber1/pressure', p1), ('chamber2/pressure', rest)):
            messages.setdefault(topic, []).append((stamp, pressure - pressure_offset))
    for topic, values in messages.items():
        stamps = [value[0] for value in values]
        trial.extend(topic, stamps, stamps, values)
    return trial


def same(data):
    return data


@pytest.mark.parametrize('trial, status', [
    pytest.param(record(), None, id='si-units'),
    pytest.param(record(position_scale=1000.0), 'failed: x = 100 m is beyond the 0.2 m stroke: '
                 'is the position in mm?', id='mm'),
    pytest.param(record(pressure_offset=ATMOSPHERE), 'failed: chamber 1 reads 0 kPa absolute, '
                 'below atmospheric (101 kPa): are the pressures gauge, or not in Pa?; chamber 2 '
                 'reads 0 kPa absolute, below atmospheric (101 kPa): are the pressures gauge, or '
                 'not in Pa?', id='gauge'),
    pytest.param(record(rest=300e3), 'failed: chamber 1 reads 300 kPa absolute at rest (valve '
                 'centred, vented), not atmospheric (101 kPa +- 20 kPa): are the chambers '
                 'vented, and the pressures in Pa?; chamber 2 reads 300 kPa absolute at rest '
                 '(valve centred, vented), not atmospheric (101 kPa +- 20 kPa): are the chambers '
                 'vented, and the pressures in Pa?', id='not-vented'),
])
def test_implausible_readings_fail_the_trial_without_metrics(trial, status):
    result = judge(trial, {'trial': 1}, RULES, 0.1, 0.0, [], same, LIMITS, same)
    if status is None:
        assert not result['status'].startswith('failed'), result['status']
        assert result['OS'] == pytest.approx(0.0, abs=1e-6)
    else:
        assert result['status'] == status
        assert 'Ts' not in result and 'OS' not in result


def test_the_rest_reading_is_judged_only_for_a_vented_start():
    rules = Rules(**{**RULES.__dict__, 'vented_start': False})
    result = judge(record(rest=300e3), {'trial': 1}, rules, 0.1, 0.0, [], same, LIMITS, same)
    assert not result['status'].startswith('failed') and np.isfinite(result['Ts'])
