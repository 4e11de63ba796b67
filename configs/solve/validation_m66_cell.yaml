# One cell of validation_m66.yaml (S = 15, receiver angle 0) for runs to 1e8 paths and beyond:
# the same paths as that cell of the sweep (path i draws the same numbers), so counts nest.
#   fpi-cl solve configs/solve/validation_m66_cell.yaml --paths 1e8    (~66 s on a 2-core CPU)
solver: generation
weight: fpi-rt
estimator: measure
midpoint: bridge
segments: 66
paths: 1000000
seed: 1
precision: float
medium: {sigma_a: 0.004, sigma_b: 0.1, mu: 1.0, epsilon: 0.075}
source:   {position: [0, 0, 0],  direction: [1, 0, 0]}
receiver: {position: [10, 0, 0], direction: [1, 0, 0]}
sweep:
  arclength: [15]
  receiver_angle_deg: [0]
