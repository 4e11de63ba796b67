# The cloud scenes lit from below without the cloud: the empty environment of
# dissertation figure 6.11a, with the same random numbers as the cloud renders.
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
output: {name: cloud_below_none}
