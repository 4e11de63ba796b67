# Appendix C environment (C.3): emitter at the origin along +x, receiver 10 away on the
# x-axis facing +x, no absorption; FPI-RT with the Table 5.1 scattering parameters.
# `fpi-cl perturb-diagnostics` keeps M, weights, precision and the chain block from here
# (and enforces this geometry); `fpi-cl solve` runs it as a single perturbation solve.
solver: perturbation
weight: fpi-rt
segments: 66
paths: 1000000
seed: 1
precision: float
medium: {sigma_a: 0.0, sigma_b: 0.1, mu: 1.0, epsilon: 0.075}
source:   {position: [0, 0, 0],  direction: [1, 0, 0]}
receiver: {position: [10, 0, 0], direction: [1, 0, 0]}
arclength: 12
chain: {length: 10000, burn_in: 1000, thinning: 1, reproject_every: 100}
