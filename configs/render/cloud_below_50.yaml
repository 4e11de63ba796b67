# The same cloud lit from below (dissertation §6.4.1, figures 6.10-6.11): the emitter 10
# units under its centre, facing up (+y), across the receiver's view; high scattering,
# sigma_b = 50 times the density.
# 18-segment paths: the dissertation's 66 (segments: 66) works too, at ~3x the time per
# path and with noisier pixels (the effective sample size per pixel falls with M).
segments: 18
paths_per_pixel: 20000
seed: 1
precision: float
emitter:  {position: [0, -10, 5], direction: [0, 1, 0]}
receiver:
  center: [0, 0, 10]
  normal: [0, 0, 1]        # light arrives along +normal
  up: [0, 1, 0]
  width: 8.0
  height: 8.0
  pixels: [33, 33]         # [columns, rows]; row 0 is the +up edge
  integrate: irradiance
arclength: {max_factor: 4.0, sampling: log}
medium: {sigma_a: 0.04, sigma_b: 0.1, mu: 1.0, epsilon: 0.075}
objects:
  - {type: vdb, file: cloud.vdb, grid: density, transform: {scale: 2.5, translate: [0, 0, 5]}, sigma_a: 0.04, sigma_b: 50}
output: {name: cloud_below_50}
