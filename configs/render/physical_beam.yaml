# A pencil beam into a tissue-like medium in physical units (lengths in mm): the
# time-integrated radiance of a unit impulse, integrated over the receiving hemisphere
# (irradiance), 5 mm ahead (docs/physical.md §6).
weight: physical
segments: 24
paths_per_pixel: 16384
seed: 1
medium: {sigma_a: 0.01, sigma_b: 1.0, g: 0.8, epsilon: 0.1}
emitter: {position: [0, 0, 0], direction: [0, 0, 1]}
receiver:
  center: [0, 0, 5]
  normal: [0, 0, 1]
  up: [0, 1, 0]
  width: 6.0
  height: 6.0
  pixels: [15, 15]
  integrate: irradiance
arclength: {max_factor: 4.0}
