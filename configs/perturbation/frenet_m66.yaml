# The prior work's Frenet-Serret root-solve perturbation (§3.3), numpy/scipy: a
# throughput baseline, slow by design (about 1e2 paths/s). Its failure rate is reported.
solver: frenet-root-solve
weight: fpi-rt
segments: 66
paths: 2000
seed: 1
precision: double
medium: {sigma_a: 0.004, sigma_b: 0.1, mu: 1.0, epsilon: 0.075}
source:   {position: [0, 0, 0],  direction: [1, 0, 0]}
receiver: {position: [10, 0, 0], direction: [1, 0, 0]}
arclength: 12
chain: {length: 1000, burn_in: 0}
