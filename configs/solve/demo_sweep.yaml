# Demo (`make demo`): a small FPI-RT sweep of the dissertation's validation environment
# (Table 5.1, figure 5.14) with 6-segment paths; well under a minute on a 2-core CPU.
solver: generation
weight: fpi-rt
estimator: measure
midpoint: bridge
segments: 6
paths: 1000000
seed: 1
precision: float
medium: {sigma_a: 0.004, sigma_b: 0.1, mu: 1.0, epsilon: 0.075}
source:   {position: [0, 0, 0],  direction: [1, 0, 0]}
receiver: {position: [10, 0, 0], direction: [1, 0, 0]}
sweep:
  arclength: [11, 12, 13, 14, 15, 16, 17, 18, 19, 20]
  receiver_angle_deg: [0, 45, 90, 135, 180]
