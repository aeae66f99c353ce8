# Issue 19's study, part 2: which unknown decides each verdict, with total indices too. The
# same unknowns as sweep_issue19.yaml, drawn as Saltelli's sample of base N = 128: N (k + 2) =
# 1,408 designs for the k = 9 unknowns, each the whole 27-trial design. Its report is
# docs/sweep-report/sobol/ (set beside the random study in docs/sweep-report/README.md), run on
# this machine with 2 workers by (docs/benchmarks.md gives this machine's samples/s):
#   nice -n 15 ros2 run pneu_offline sweep \
#       --spec src/pneu_offline/config/sweep_issue19_sobol.yaml \
#       --out docs/sweep-report/sobol --workers 2 --chunk-size 25
# Units are SI (docs/sweep.md). The ranges bracket the defaults of docs/modelling.md.
design: full_factorial
setpoint: 0.1
duration: 8.0
samples: 128
seed: 2026
method: sobol
parameters:
  # the seal friction at the 25 mm reference bore and how it scales with the bore
  coulomb_friction: {distribution: log_uniform, low: 2.0, high: 6.0}        # N (default 4)
  breakaway_force: {distribution: uniform, low: 6.0, high: 12.0}           # N, >= Fk (default 6)
  viscous_friction: {distribution: log_uniform, low: 100.0, high: 600.0}    # N s/m (default 250)
  friction_bore_exponent: {distribution: uniform, low: 0.0, high: 1.5}      # 1 (default 1)
  # the valve of each cylinder: its size at 25 mm and how it scales with the bore
  sonic_conductance: {distribution: log_uniform, low: 0.7e-8, high: 3.0e-8}  # m^3/(s Pa)
  valve_bore_exponent: {distribution: uniform, low: 0.0, high: 2.0}         # 1 (default 2)
  initial_state: {distribution: choice, choices: [vented, retracted]}
  error_gain: {distribution: uniform, low: 40.0, high: 100.0}               # 1/m (default 70)
  derivative_gain: {distribution: uniform, low: 1.0, high: 4.0}             # s/m (default 2)
