"""The log-space reduction: exact totals far outside double range, order independence."""
import math

import mpmath
import numpy as np

from fpi_cl.model import records as logsum


def exact_mean_log10(lw):
    with mpmath.workdps(60):
        total = mpmath.fsum(mpmath.exp(mpmath.mpf(float(x))) for x in lw if np.isfinite(x))
        return mpmath.log10(total / len(lw))


def reduce_canonically(lw, per_item=16):
    recs = logsum.records_from_log_weights(lw, per_item)
    size = 1 << (recs.shape[0] - 1).bit_length()
    return logsum.tree_reduce(np.concatenate([recs, logsum.empty(size - recs.shape[0])]))


def test_merge_equals_mpmath_sum_from_1e_minus_300_to_1e600():
    rng = np.random.default_rng(3)
    lw = math.log(10.0) * rng.uniform(-300.0, 600.0, size=5000)
    lw[::97] = -np.inf                       # zero-weight samples count in n only
    est = logsum.estimate(reduce_canonically(lw))
    truth = exact_mean_log10(lw)
    assert abs(est.log10 - float(truth)) <= 1e-13 * abs(float(truth))
    assert est.value == logsum.format_value(truth)
    assert est.paths == 5000 and est.valid_fraction == np.isfinite(lw).mean()


def test_heavy_and_light_weights_keep_float64_relative_precision():
    """A few weights near 1e+600 with many near 1: the small ones still count, exactly."""
    lw = np.concatenate([np.full(1000, 0.0), [600 * math.log(10.0)] * 3, np.full(1000, -5.0)])
    est = logsum.estimate(reduce_canonically(lw))
    assert abs(est.log10 - float(exact_mean_log10(lw))) <= 1e-13 * 600
    assert abs(est.ess - 3.0) < 1e-9


def test_stream_over_batches_equals_the_padded_tree():
    """Blocks pushed in path order (any power-of-two batch sizes) give the same bits as
    one tree over all records padded with empty ones."""
    rng = np.random.default_rng(5)
    recs = logsum.records_from_log_weights(rng.normal(0, 30, size=16 * 1000), 16)
    size = 1 << (recs.shape[0] - 1).bit_length()
    whole = logsum.tree_reduce(np.concatenate([recs, logsum.empty(size - recs.shape[0])]))
    for block in (1, 8, 64, 256):
        stream, pos = logsum.PairwiseStream(), 0
        while pos < recs.shape[0]:
            take = min(block, pos & -pos if pos else block)
            part = recs[pos:pos + take]
            padded = 1 << max(0, (part.shape[0] - 1).bit_length())
            part = np.concatenate([part, logsum.empty(padded - part.shape[0])])
            stream.push(logsum.tree_reduce(part), int(math.log2(padded)))
            pos += take
        assert np.array_equal(stream.total(), whole)


def test_nan_weights_are_dropped_and_reported():
    lw = np.array([0.0, np.nan, 1.0, np.inf, -np.inf])
    est = logsum.estimate(reduce_canonically(lw, per_item=1))
    assert est.bad == 2 and est.paths == 5
    assert "NaN" in est.warning
    assert np.isfinite(est.log10)


def test_value_strings():
    assert logsum.format_value(mpmath.log10(mpmath.mpf("2.0513e124"))) == "2.0513e+124"
    assert logsum.format_value(mpmath.mpf(400000) + mpmath.log10(3)) == "3.0000e+400000"
    assert logsum.format_value(mpmath.log10(mpmath.mpf("9.99996e-3"))) == "1.0000e-2"
    assert logsum.format_value(None) == "0"
