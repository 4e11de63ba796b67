# A time-of-flight curve in physical units (docs/physical.md): the photon density n(x_R, S)
# (per mm^3, per mm of path) 9 mm ahead of a pencil beam in an infinite medium with
# mu_s 1/mm, g 0.9 (mu_s' 0.1/mm), mu_a 0.005/mm, n 1.37. `fpi-cl crosscheck mcx` runs the
# same case in MCX-CL.
weight: physical
solver: forward
segments: 130
length_unit: mm
medium: {sigma_a: 0.005, sigma_b: 1.0, g: 0.9, epsilon: 0.0, refractive_index: 1.37}
source: {position: [0, 0, 0], direction: [0, 0, 1]}
receiver: {position: [0, 0, 9], direction: integrate}
sweep: {arclength: [12, 14, 16, 18, 20, 22, 24, 26, 28]}
paths: 1000000
seed: 1
