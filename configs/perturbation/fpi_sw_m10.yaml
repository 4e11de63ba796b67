# Perturbation chains against generation where both are healthy: FPI-SW, M = 10, the
# validation environment. Compare with the same file under `solver: generation`.
solver: perturbation
weight: fpi-sw
segments: 10
paths: 1000000
seed: 1
precision: float
medium: {sigma_a: 0.004, sigma_b: 0.1, mu: 1.0, epsilon: 0.075}
source:   {position: [0, 0, 0],  direction: [1, 0, 0]}
receiver: {position: [10, 0, 0], direction: [1, 0, 0]}
sweep:
  arclength: [11, 12, 14, 16]
chain: {length: 10000, burn_in: 1000}
