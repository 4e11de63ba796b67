# One boundary condition, no sweep: FPI-RT G_6 at arclength 12 in the validation
# environment (receiver 10 away on the x-axis, aligned with the emitter).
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
arclength: 12
