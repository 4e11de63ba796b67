"""The generation solver in numpy: the benchmark's baseline and an end-to-end oracle."""
from __future__ import annotations

import numpy as np

from fpi_cl.model import records as logsum
from fpi_cl.model.weights import joint_log_weight_fn, path_log_weight
from fpi_cl.reference.paths import generate_paths


def reference_log_contributions(config, bc, first: int, count: int, seed: int, ws=None):
    """Per-path log contributions (as the kernel's sample_log_contribution) in float64."""
    from fpi_cl.model.weights import weight_setup
    ws = ws or weight_setup(config, bc)
    paths = np.arange(first, first + count, dtype=np.uint64)
    y, beta, log_factor, valid = generate_paths(paths, bc.q, bc.n_free, seed, 0,
                                                config.precision, config.midpoint)
    lw = path_log_weight(beta, bc.source_direction, bc.receiver_direction,
                         joint_log_weight_fn(config, ws))
    if config.estimator == "measure":
        lw = lw + log_factor
    return np.where(valid, lw, -np.inf)


def reference_estimate(config, bc, paths: int, seed: int, batch: int = 1 << 14,
                       contributions=None) -> logsum.Estimate:
    """The numpy estimate of G_M for one condition, reduced like the device's: paths in
    batches of whole work-items, each batch a canonical tree pushed onto the stream.
    `contributions(config, bc, first, count, seed, ws)` gives the per-path log
    contributions (default: path generation)."""
    from fpi_cl.model.records import CHUNK
    from fpi_cl.model.weights import weight_setup
    contributions = contributions or reference_log_contributions
    ws = weight_setup(config, bc)
    stream = logsum.PairwiseStream()
    batch = max(CHUNK, batch - batch % CHUNK)
    done = 0
    while done < paths:
        count = min(batch, paths - done)
        lw = contributions(config, bc, done, count, seed, ws)
        recs = logsum.records_from_log_weights(lw, CHUNK)
        size = 1 << max(0, (recs.shape[0] - 1).bit_length())
        padded = np.concatenate([recs, logsum.empty(size - recs.shape[0])])
        stream.push(logsum.tree_reduce(padded), int(np.log2(size)))
        done += count
    return logsum.estimate(stream.total(), ws.log_scale, per_valid=config.estimator == "uniform")
