"""MCAP recording and replay, and the completeness check of a trial's record."""

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from pneu_experiment import recording
from pneu_experiment.experiment_node import TOPICS
from pneu_plant import messages

TICK_NS = 1_000_000
START_NS = 5 * TICK_NS


def write_trial(path, ticks, skip_pressure_at=None, duration_ticks=None):
    recorder = recording.McapRecorder(
        path, {t: (type_name, qos) for t, (_, type_name, qos) in TOPICS.items()})
    recorder.add_metadata('trial', {'trial': 7, 'm': 3.0, 'start_stamp_ns': START_NS,
                                    'duration': (duration_ticks or ticks) * 1e-3})
    for k in range(ticks):
        stamp = START_NS + k * TICK_NS
        joint, chamber_1, chamber_2 = messages.state_messages(stamp, 1e-3 * k, 0.1, 2e5 + k,
                                                              1e5, 0.5 * k)
        recorder.write(messages.STATE_TOPIC, stamp, serialize_message(joint), stamp)
        if k != skip_pressure_at:
            recorder.write(messages.PRESSURE_TOPICS[0], stamp, serialize_message(chamber_1),
                           stamp)
        recorder.write(messages.PRESSURE_TOPICS[1], stamp, serialize_message(chamber_2), stamp)
        command = messages.command_message(stamp, 2.5 + 0.01 * k)
        recorder.write(messages.COMMAND_TOPIC, stamp, serialize_message(command), stamp)
    assert not path.exists()  # only a finished file gets its final name
    recorder.close()


def test_a_trial_survives_the_round_trip(tmp_path):
    path = tmp_path / 'trial_07.mcap'
    write_trial(path, 20, skip_pressure_at=4, duration_ticks=15)
    metadata, arrays = recording.read_trial(path)
    assert metadata['trial'] == '7' and float(metadata['m']) == 3.0
    np.testing.assert_allclose(arrays['t'], np.arange(15) * 1e-3)  # cropped to the duration
    np.testing.assert_allclose(arrays['x'], 1e-3 * np.arange(15))
    np.testing.assert_allclose(arrays['force'], 0.5 * np.arange(15))
    np.testing.assert_allclose(arrays['u'], 2.5 + 0.01 * np.arange(15))
    assert np.isnan(arrays['P1'][4]) and np.isnan(arrays['P1']).sum() == 1  # the lost sample
    assert arrays['P2'][0] == 1e5


def test_header_stamp_is_read_without_deserializing():
    joint, _, _ = messages.state_messages(3_000_000_123, 0.0, 0.0, 1e5, 1e5, 0.0)
    assert recording.cdr_header_stamp(serialize_message(joint)) == 3_000_000_123


@pytest.mark.parametrize('stamps, expected', [
    pytest.param({'a': range(0, 10), 'b': range(0, 10)}, {}, id='complete'),
    pytest.param({'a': [0, 1, 2, 4, 5, 6, 7, 8, 9], 'b': range(0, 10)}, {'a': 1}, id='one-gap'),
    pytest.param({'a': range(0, 9)}, {'a': 1}, id='last-tick-missing'),
    pytest.param({'a': [*range(0, 10), 0, 3]}, {}, id='duplicates-count-once'),
    pytest.param({'a': []}, {'a': 10}, id='nothing'),
])
def test_missing_ticks(stamps, expected):
    scaled = {topic: [START_NS + s * TICK_NS for s in values] for topic, values in stamps.items()}
    assert recording.missing_ticks(scaled, START_NS, START_NS + 10 * TICK_NS, TICK_NS) == expected
