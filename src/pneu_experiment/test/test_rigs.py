"""The emulator rig's tail after a trial window: it waits until every other stream holds the
last tick's message, however the messages come in, and no longer."""

from types import SimpleNamespace

import pytest

from pneu_experiment.recorder import COMMAND, PRESSURES, STATE
from pneu_experiment.rigs import EmulatorRig
from pneu_experiment.trial_record import TrialRecord

LAST = 10  # the last tick's stamp [ns] (any)


def _messages(*stamps):
    return [(0, stamp, b'') for stamp in stamps]


# Per spin: topic -> the stamps that come in it.
ORDERED = [{PRESSURES[0]: [8, 9], PRESSURES[1]: [8]}, {PRESSURES[1]: [9]},
           {PRESSURES[0]: [LAST]}, {PRESSURES[1]: [LAST, 11]}]


@pytest.mark.parametrize('spins, clock_mode, expected_spins', [
    pytest.param([], 'realtime', 0, id='there-already'),
    pytest.param([{PRESSURES[0]: [LAST], PRESSURES[1]: [LAST]}], 'realtime', 1,
                 id='in-the-first-spin'),
    pytest.param(ORDERED, 'realtime', 4, id='one-by-one'),
    pytest.param([{PRESSURES[0]: [LAST, 7], PRESSURES[1]: [12]}, {PRESSURES[1]: [6, LAST, 5]}],
                 'realtime', 2, id='out-of-order'),
    pytest.param(ORDERED + [{COMMAND: [LAST]}], 'lockstep', 5, id='lockstep-waits-for-the-answer'),
    pytest.param([{STATE: [LAST]}, {PRESSURES[0]: [LAST]}] * 3, 'realtime', None,
                 id='never-complete'),
])
def test_the_tail_waits_for_the_last_tick_of_every_other_stream(spins, clock_mode,
                                                                 expected_spins, monkeypatch):
    monkeypatch.setattr('pneu_experiment.rigs.TAIL_WAIT', 0.3)
    record = TrialRecord(0, LAST + 1)
    record.extend(STATE, *zip(*_messages(LAST), strict=True))
    for topic in PRESSURES:  # all but the last tick, unless it is there already
        stamps = range(LAST + (not spins))
        record.extend(topic, *zip(*_messages(*stamps), strict=True))
    done = []

    def spin_once(timeout):
        if len(done) < len(spins):
            for topic, stamps in spins[len(done)].items():
                record.extend(topic, *zip(*_messages(*stamps), strict=True))
        done.append(timeout)

    rig = SimpleNamespace(clock_mode=clock_mode, node=SimpleNamespace(
        peers=SimpleNamespace(spin_once=spin_once)))
    rig.grid_topics = lambda: EmulatorRig.grid_topics(rig)
    EmulatorRig.tail(rig, record, LAST)
    if expected_spins is None:  # until the deadline: every spin after the last delivery too
        assert len(done) > len(spins)
    else:
        assert len(done) == expected_spins
