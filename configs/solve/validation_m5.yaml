# Validation environment, M = 5: the dissertation's 5-segment FPI-RT validation.
# Emitter at the origin along +x, receiver 10 away on the x-axis, its direction rotated
# 0-180 deg about +z; weighting parameters of Table 5.1. Unbiased (measure) estimator.
solver: generation
weight: fpi-rt
estimator: measure
midpoint: bridge
segments: 5
paths: 1000000
seed: 1
precision: float
medium: {sigma_a: 0.004, sigma_b: 0.1, mu: 1.0, epsilon: 0.075}
source:   {position: [0, 0, 0],  direction: [1, 0, 0]}
receiver: {position: [10, 0, 0], direction: [1, 0, 0]}
sweep:
  arclength: [11, 12, 13, 14, 15, 16, 17, 18, 19, 20]
  receiver_angle_deg: [0, 45, 90, 135, 180]
