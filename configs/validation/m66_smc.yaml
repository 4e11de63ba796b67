# M = 66, FPI-RT: tempered SMC (the solver's defaults: a pilot, 8 counted runs of 1024
# particles, one check run of 4096) on 15 cells of the validation grid — S = 11, 12, 15,
# 18, 20 at 0, 90 and 180° (the hard cells of the full grid included: S = 20 at 90°,
# S = 15 at 180°) — beside path generation (unbiased, ESS 1-4 here) and the
# dissertation's estimator at 1e6 paths. ~2-4 min per cell on a 2-core CPU;
# configs/validation/m66.yaml runs the whole 50-cell grid (~3.5 h here).
title: "M = 66: FPI-RT by tempered SMC on 15 cells, beside path generation"
segments: 66
paths: 1000000
seed: 1
precision: float
medium: {sigma_a: 0.004, sigma_b: 0.1, mu: 1.0, epsilon: 0.075}
source:   {position: [0, 0, 0],  direction: [1, 0, 0]}
receiver: {position: [10, 0, 0], direction: [1, 0, 0]}
sweep:
  arclength: [11, 12, 15, 18, 20]
  receiver_angle_deg: [0, 90, 180]
weights: [fpi-rt]
methods: [generation-measure, generation-dissertation, smc]
