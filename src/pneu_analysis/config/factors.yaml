# The paper's Table 3: the three factors, their levels 1/2/3 (coded -1/0/+1) and the plant
# parameter each sets. `to_si` converts the factor's unit to the parameter's SI unit.
factors:
  - {name: m, parameter: load_mass, unit: kg, levels: [3, 5, 10], to_si: 1.0}
  - {name: Ps, parameter: supply_pressure, unit: MPa, levels: [0.2, 0.4, 0.6], to_si: 1.0e6}
  - {name: d, parameter: bore, unit: m, levels: [0.006, 0.025, 0.05], to_si: 1.0}
