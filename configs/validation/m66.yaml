# Validation study, M = 66 (dissertation §5.4.2: Tables 5.12-5.15, figures 5.25-5.28):
# FPI-RT path generation in the validation environment (Table 5.1, figure 5.14) and its
# convergence with the number of paths, 1e6, 1e7, 1e8 per cell (1e9 with --full).
# No quadrature exists at this M and angle integration cannot close 64 free steps, so
# the study compares the unbiased estimator with the dissertation's and with itself at
# growing path counts. On a 2-core CPU (~1.5e6 paths/s) the full default study takes
# about 2.5 hours (66 s per cell at 1e8); --convergence-paths 1e5,1e6,1e7 takes ~17 min.
title: "M = 66: FPI-RT path generation and its convergence"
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
methods: [generation-measure, generation-dissertation]
convergence:
  paths: [1e6, 1e7, 1e8]
  full: [1e9]
  methods: [generation-measure]
