# Two M = 66 cells of the validation environment (Table 5.1, figure 5.14) by tempered SMC:
# S = 12 and 20 at 0° and 90° (S = 12, 0° is easy, S = 20, 90° hard). smc is the default here (FPI-RT, M >= 7);
# the block spells out its defaults.
#   fpi-cl solve configs/solve/validation_m66_smc.yaml --format json
weight: fpi-rt
segments: 66
seed: 1
precision: float
medium: {sigma_a: 0.004, sigma_b: 0.1, mu: 1.0, epsilon: 0.075}
source:   {position: [0, 0, 0],  direction: [1, 0, 0]}
receiver: {position: [10, 0, 0], direction: [1, 0, 0]}
sweep:
  arclength: [12, 20]
  receiver_angle_deg: [0, 90]
smc: {particles: 1024, runs: 8, check_runs: 1, moves_per_temperature: 2000, cess: 0.9}
