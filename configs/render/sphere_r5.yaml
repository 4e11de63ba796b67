# A volume sphere of radius 5 (sigma_b = 0.5) between the emitter and the plane, the
# plane through its centre (dissertation §6.3.1, figures 6.3-6.4).
# 18-segment paths: the dissertation's 66 (segments: 66) works too, at ~3x the time per
# path and with noisier pixels (the effective sample size per pixel falls with M).
segments: 18
paths_per_pixel: 20000
seed: 1
precision: float
emitter:  {position: [0, 0, 0], direction: [0, 0, 1]}
receiver:
  center: [0, 0, 10]
  normal: [0, 0, 1]        # light arrives along +normal
  up: [0, 1, 0]
  width: 12.0
  height: 12.0
  pixels: [33, 33]         # [columns, rows]; row 0 is the +up edge
  integrate: irradiance
arclength: {max_factor: 4.0, sampling: log}
medium: {sigma_a: 0.04, sigma_b: 0.1, mu: 1.0, epsilon: 0.075}
objects:
  - {type: sphere, center: [0, 0, 10], radius: 5.0, sigma_a: 0.04, sigma_b: 0.5}
output: {name: sphere_r5}
