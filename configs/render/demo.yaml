# The default scene of `make demo`: the beam through a volume sphere of radius 3
# (sigma_b = 0.5) with the image plane through its centre, as in sphere_r3.yaml but with
# 10-segment paths, 64 x 64 pixels and 4000 samples each, so that it renders in about 20
# seconds on a 2-core CPU.
segments: 10
paths_per_pixel: 4000
seed: 1
precision: float
emitter:  {position: [0, 0, 0], direction: [0, 0, 1]}
receiver:
  center: [0, 0, 10]
  normal: [0, 0, 1]        # light arrives along +normal
  up: [0, 1, 0]
  width: 12.0
  height: 12.0
  pixels: [64, 64]         # [columns, rows]; row 0 is the +up edge
  integrate: irradiance
arclength: {max_factor: 4.0, sampling: log}
medium: {sigma_a: 0.04, sigma_b: 0.1, mu: 1.0, epsilon: 0.075}
objects:
  - {type: sphere, center: [0, 0, 10], radius: 3.0, sigma_a: 0.04, sigma_b: 0.5}
output: {name: demo}
