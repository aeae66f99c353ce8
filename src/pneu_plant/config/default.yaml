# The rig's default parameter set: Table 2 of Saravanakumar et al. (2014) with only what must
# change for the model to be physically consistent at all 27 corners of the design. Each change
# says why; config/paper_table2.yaml keeps the printed values.
# Factors (m, Ps, d) at the design centre (Table 3, level 2); the experiment sets them per trial.
/**:
  ros__parameters:
    load_mass: 5.0                  # m [kg], Table 3
    supply_pressure: 400000.0       # Ps [Pa gauge], Table 3 (0.4 MPa)
    bore: 0.025                     # d [m], Table 3
    piston_mass: 0.5                # M [kg], Table 2
    stroke: 0.2                     # l [m], Table 2
    heat_capacity_ratio: 1.4        # kappa, Table 2
    dead_length: 0.02               # l0 [m], Table 2
    gas_constant: 288.0             # R [J/(kg K)], Table 2 (287.1 for dry air; kept)
    temperature: 298.0              # T [K], Table 2
    reference_density: 1.225        # rho0 [kg/m^3], Table 2 (ISO 8778 gives 1.185; kept)
    sonic_conductance: 1.462e-8     # C [m^3/(s Pa)], Table 2; about 250 l/min ANR choked at 6 bar
    critical_pressure_ratio: 0.28   # b, Table 2
    laminar_pressure_ratio: 0.999   # not in the paper: laminar branch as in Simscape's ISO 6358 orifice
    viscous_friction: 250.0         # f1 [N s/m], Table 2
    # CHANGED 100 -> 1.0 N: Fk must stay well below the weakest corner's force, A * Ps = 5.65 N for
    # d = 6 mm at 0.2 MPa (paper README), or Table 4's 6 mm trials could not move at all.
    coulomb_friction: 1.0           # Fk [N]
    stribeck_velocity: 0.1          # vs [m/s], Table 2
    # CHANGED 200 -> 1.5 N: breakaway 1.5 x Fk, the same reason; breakaway above kinetic friction
    # is what produces stick-slip in small seals.
    breakaway_force: 1.5            # Fpr [N]
    # CHANGED 3 -> 1e-6 N/Pa: 3 N/Pa adds 1.2 MN at 0.4 MPa (paper README); 1e-6 N/Pa adds 0.6 N
    # at the largest pressure difference (0.6 MPa), comparable with Fk.
    seal_friction_coefficient: 1.0e-6  # kp [N/Pa]
    stick_velocity: 1.0e-4          # Karnopp band [m/s]: far below any velocity of a trial
    stick_time_constant: 1.0e-3     # [s] decay of the residual velocity of a stuck piston
    atmospheric_pressure: 101325.0  # [Pa abs]
    inclination: 0.0                # theta [rad]: horizontal rig, as the paper's study
    gravity: 9.80665                # g [m/s^2]
    valve_dead_zone: 0.0            # [V] half width; critically lapped valve (the paper gives none)
    valve_time_constant: 0.0        # [s]; the paper assumes valve dynamics much faster than motion
    substeps: 20                    # per 1 ms tick (50 us), see the validation tests
    initial_state: vented           # both chambers at atmosphere at the step (the paper is silent)
