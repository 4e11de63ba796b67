# A time-of-flight curve in a diffusive medium (docs/physical.md §7): the photon density
# n(x_R, S) (per mm^3, per mm of path) at (5, 5, 0) mm from a pencil beam along +x in an
# infinite medium with mu_s 5/mm, g 0 (isotropic: mu_s' = mu_s), mu_a 0.01/mm, n 1. The
# walk forgets its direction within a millimetre, so the forward solver's bridge guide
# pulls each run toward the receiver; the tail needs M ~ 1000 (docs/physical.md §7).
# `fpi-cl crosscheck mcx` runs the same case in MCX-CL.
weight: physical
solver: forward
forward: {guide: bridge}
segments: 1032
length_unit: mm
medium: {sigma_a: 0.01, sigma_b: 5.0, g: 0.0, epsilon: 0.0}
source: {position: [0, 0, 0], direction: [1, 0, 0]}
receiver: {position: [5, 5, 0], direction: integrate}
sweep: {arclength: [12, 16, 20, 24, 28, 32, 36, 40]}
paths: 200000
seed: 1
