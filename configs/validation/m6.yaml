# Validation study, M = 6 (dissertation §5.3.3 and §5.4.1: Tables 5.5-5.7 and 5.10-5.11).
# The validation environment of Table 5.1 and figure 5.14: emitter at the origin along +x,
# receiver 10 away on the x-axis, its direction rotated 0-180 deg about +z.
# FPI-SW: quadrature (the truth) against angle integration and path generation, each
# with the unbiased `measure` estimator and with the dissertation's `uniform` one;
# FPI-RT: the same against its own quadrature (fpi_cl/analytic/fpi_rt_reference.py:
# the recursion with FPI-RT joints, stated relative error <= 7e-3, 1-20 s per cell, about
# 5 minutes for the grid). `fpi-cl validate configs/validation/m6.yaml` takes a few
# minutes more on a 2-core CPU (10 million samples per cell and method; the angle
# integration closes in ~1-70 % of them).
title: "M = 6: FPI-SW and FPI-RT against quadrature"
segments: 6
paths: 10000000           # samples per cell and Monte Carlo method
seed: 1
precision: float
medium: {sigma_a: 0.004, sigma_b: 0.1, mu: 1.0, epsilon: 0.075}
source:   {position: [0, 0, 0],  direction: [1, 0, 0]}
receiver: {position: [10, 0, 0], direction: [1, 0, 0]}
sweep:
  arclength: [11, 12, 13, 14, 15, 16, 17, 18, 19, 20]
  receiver_angle_deg: [0, 45, 90, 135, 180]
weights: [fpi-sw, fpi-rt]
methods: [quadrature, angles-measure, generation-measure, angles-uniform, generation-dissertation]
