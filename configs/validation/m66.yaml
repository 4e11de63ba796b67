# Validation study, M = 66 (dissertation §5.4.2: Tables 5.12-5.15, figures 5.25-5.28):
# FPI-RT in the validation environment (Table 5.1, figure 5.14). No quadrature exists at
# this M and angle integration cannot close 64 free steps; the reference is the tempered
# SMC solver (8 runs of 1024 particles and one of 4096 per cell, the P-to-4P check built
# in), beside path generation (unbiased, but its FPI-RT ESS is 1-4 here), its convergence
# with the number of paths (1e6, 1e7, 1e8; 1e9 with --full) and the dissertation's
# estimator. On a 2-core CPU smc takes ~2-4 min per cell (~3.5 h for the grid; m66_smc.yaml
# runs 15 of its cells); generation
# ~66 s per cell at 1e8 (--convergence-paths 1e6,1e7 keeps that part to ~6 min).
title: "M = 66: FPI-RT by tempered SMC, beside path generation and its convergence"
segments: 66
paths: 1000000
seed: 1
precision: float
medium: {sigma_a: 0.004, sigma_b: 0.1, mu: 1.0, epsilon: 0.075}
source:   {position: [0, 0, 0],  direction: [1, 0, 0]}
receiver: {position: [10, 0, 0], direction: [1, 0, 0]}
sweep:
  arclength: [11, 12, 13, 14, 15, 16, 17, 18, 19, 20]
  receiver_angle_deg: [0, 45, 90, 135, 180]
weights: [fpi-rt]
methods: [generation-measure, generation-dissertation, smc]
convergence:
  paths: [1e6, 1e7, 1e8]
  full: [1e9]
  methods: [generation-measure]
