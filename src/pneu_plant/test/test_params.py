"""Plant parameters: the two packaged sets and the rejection of bad values."""

import dataclasses

import pytest

from pneu_plant.model import PlantParams


def test_default_set_changes_only_friction_from_table2():
    default, printed = PlantParams.default(), PlantParams.paper_table2()
    changed = {f.name for f in dataclasses.fields(PlantParams)
               if getattr(default, f.name) != getattr(printed, f.name)}
    # What the default set changes on purpose (config/default.yaml says why) ...
    assert {'coulomb_friction', 'breakaway_force', 'seal_friction_coefficient'} <= changed
    # ... and nothing the paper prints besides those.
    printed_names = {'piston_mass', 'stroke', 'heat_capacity_ratio', 'dead_length',
                     'gas_constant', 'temperature', 'reference_density', 'sonic_conductance',
                     'critical_pressure_ratio', 'viscous_friction', 'stribeck_velocity'}
    assert not changed & printed_names


def test_printed_friction_exceeds_the_small_bore_force():
    printed = dataclasses.replace(PlantParams.paper_table2(), bore=0.006, supply_pressure=0.6e6)
    assert printed.coulomb_friction > printed.piston_area * printed.supply_pressure


@pytest.mark.parametrize('name, value, needle', [
    pytest.param('bore', -0.01, 'bore = -0.01 m is outside the allowed range', id='bore'),
    pytest.param('supply_pressure', 5e7, 'supply_pressure = 50000000.0 Pa', id='pressure'),
    pytest.param('load_mass', float('nan'), 'load_mass = nan', id='nan-mass'),
    pytest.param('substeps', 2.5, 'substeps = 2.5 must be a whole number', id='substeps'),
    pytest.param('initial_state', 'open', "initial_state = 'open' must be one of", id='state'),
    pytest.param('breakaway_force', 0.5, 'breakaway_force = 0.5 N must be >= coulomb_friction',
                 id='cross-check'),
])
def test_invalid_values_are_rejected_with_name_value_and_range(name, value, needle):
    with pytest.raises(ValueError) as error:
        dataclasses.replace(PlantParams.default(), **{name: value})
    assert needle in str(error.value)


def test_unknown_yaml_parameter_is_an_error(tmp_path):
    path = tmp_path / 'bad.yaml'
    path.write_text('/**:\n  ros__parameters:\n    bore_diameter: 0.01\n')
    with pytest.raises(ValueError, match="unknown plant parameter.*bore_diameter"):
        PlantParams.from_yaml(path)
