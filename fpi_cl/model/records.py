"""Log-space records on the host (docs/method.md §4), mirroring the kernels' records.clh:
one module for merges, the canonical tree and estimates, used by solves, renders and chains.

Records are rows (E, s, s2, n, n_valid, n_bad) with E an integer base-2 scale. Merging
rescales by exact powers of two, so the host continues the device's canonical pairwise
tree bit for bit: results do not depend on the work-group size, the batch size or how
batches are spread over devices. Totals are exact to float64 relative precision however
far outside double range they are (E is unbounded).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import mpmath
import numpy as np

WORDS = 6
# Paths per work-item (the leaves of the reduction tree). Part of the definition of the
# result: changing it changes the last bits of every number, so it is a constant, not a
# setting. A multiple of every lane count.
CHUNK = 16
EMPTY_E = -1.0e300
ESS_TRUSTED = 100.0


def pow2_at_least(n: int) -> int:
    return 1 << max(0, (n - 1).bit_length())


def pow2_at_most(n: int) -> int:
    return 1 << max(0, n.bit_length() - 1)


def empty(count: int = 1) -> np.ndarray:
    r = np.zeros((count, WORDS))
    r[:, 0] = EMPTY_E
    return r


def _rescale(frm: np.ndarray, to: np.ndarray) -> np.ndarray:
    return np.ldexp(1.0, np.maximum(frm - to, -2100.0).astype(np.int64))


def merge(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise merge of record arrays (..., 6), the same arithmetic as record_merge."""
    e = np.maximum(a[..., 0], b[..., 0])
    ka, kb = _rescale(a[..., 0], e), _rescale(b[..., 0], e)
    out = np.empty(np.broadcast(a, b).shape)
    out[..., 0] = e
    out[..., 1] = a[..., 1] * ka + b[..., 1] * kb
    out[..., 2] = a[..., 2] * (ka * ka) + b[..., 2] * (kb * kb)
    out[..., 3:] = a[..., 3:] + b[..., 3:]
    return out


def tree_reduce(records: np.ndarray) -> np.ndarray:
    """Canonical pairwise tree over a power-of-two number of records."""
    r = np.asarray(records, dtype=np.float64)
    if r.shape[0] & (r.shape[0] - 1):
        raise ValueError("tree_reduce needs a power-of-two count")
    while r.shape[0] > 1:
        r = merge(r[0::2], r[1::2])
    return r[0]


def records_from_log_weights(lw: np.ndarray, per_item: int) -> np.ndarray:
    """Per-item records from log-weights in path order, as record_add builds them."""
    lw = np.asarray(lw, dtype=np.float64)
    items = -(-lw.shape[0] // per_item)
    recs = empty(items)
    for j in range(per_item):
        col = lw[j::per_item]
        record_add(recs[: col.shape[0]], col)
    return recs


def record_add(records: np.ndarray, lw: np.ndarray) -> None:
    """In place: one log-weight lw[i] into each record i, as records.clh's record_add."""
    r = records
    finite = np.isfinite(lw)
    bad = np.isnan(lw) | (np.isinf(lw) & (lw > 0))
    l2 = np.where(finite, lw * math.log2(math.e), r[:, 0])
    e = np.maximum(r[:, 0], np.ceil(l2))
    k = _rescale(r[:, 0], e)
    t = np.where(finite, np.exp2(l2 - e), 0.0)
    r[:, 0] = e
    r[:, 1] = r[:, 1] * k + t
    r[:, 2] = r[:, 2] * (k * k) + t * t
    r[:, 3] += 1.0
    r[:, 4] += finite
    r[:, 5] += bad


class PairwiseStream:
    """Continues the canonical tree across batches that arrive in path order.

    push(record, level) takes the record of an aligned block of 2^level leaves; the
    stack merges equal levels as a binary counter, and total() folds what is left from
    the smallest block up, which is the perfect tree padded with empty records.
    """

    def __init__(self):
        self._stack: list[tuple[int, np.ndarray]] = []

    def push(self, record: np.ndarray, level: int) -> None:
        rec = np.asarray(record, dtype=np.float64)
        while self._stack and self._stack[-1][0] == level:
            _, left = self._stack.pop()
            rec = merge(left, rec)
            level += 1
        if self._stack and self._stack[-1][0] < level:
            raise ValueError("blocks must arrive in path order, largest first")
        self._stack.append((level, rec))

    def total(self) -> np.ndarray:
        if not self._stack:
            return empty(1)[0]
        acc = self._stack[-1][1]
        for _, rec in reversed(self._stack[:-1]):
            acc = merge(rec, acc)
        return acc


def tree_reduce_rows(recs: np.ndarray) -> np.ndarray:
    """(rows, 2^k, WORDS) -> (rows, WORDS): each row along the canonical pairwise tree."""
    r = np.asarray(recs, dtype=np.float64)
    while r.shape[1] > 1:
        r = merge(r[:, 0::2], r[:, 1::2])
    return r[:, 0]


def spread(s, s2, n):
    """(relative standard error of the mean, effective sample size) of weight sums s, s2
    over n samples, element-wise: NaN where undefined (no weight, or one sample)."""
    s, s2, n = (np.asarray(x, dtype=np.float64) for x in (s, s2, n))
    pos = s > 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(pos & (n > 1), np.sqrt(np.maximum(n * s2 / (s * s) - 1.0, 0.0)
                                              / np.maximum(n - 1.0, 1.0)), np.nan)
        ess = np.where(pos, s * s / np.where(pos, s2, 1.0), 0.0)
    return rel, ess


@dataclass
class Estimates:
    """Estimates of many records at once (the pixels of a render), in float64: log10 of
    the mean (-inf where it is 0), its relative standard error, ESS, valid fraction."""
    log10: np.ndarray
    rel_stderr: np.ndarray
    ess: np.ndarray
    valid_fraction: np.ndarray
    bad: int

    @classmethod
    def from_records(cls, recs: np.ndarray, shape=None) -> "Estimates":
        recs = np.asarray(recs, dtype=np.float64).reshape(-1, WORDS)
        e, s, s2, n, n_valid, n_bad = (recs[:, k] for k in range(WORDS))
        pos = s > 0.0
        with np.errstate(divide="ignore", invalid="ignore"):
            lg = np.where(pos, np.log10(np.where(pos, s, 1.0)) + e * math.log10(2.0)
                          - np.log10(np.maximum(n, 1.0)), -np.inf)
            vf = np.where(n > 0, n_valid / np.maximum(n, 1.0), 0.0)
        rel, ess = spread(s, s2, n)
        shape = shape or (recs.shape[0],)
        return cls(lg.reshape(shape), rel.reshape(shape), ess.reshape(shape), vf.reshape(shape),
                   int(n_bad.sum()))


@dataclass(frozen=True)
class Estimate:
    value: str                 # decimal mantissa and exponent, e.g. "2.0513e+124"
    log10: Optional[float]     # None when the value is 0
    rel_stderr: Optional[float]
    ess: float
    paths: int
    valid_fraction: float
    bad: int
    warning: Optional[str]


def format_value(log10_value: Optional[mpmath.mpf], digits: int = 5) -> str:
    if log10_value is None:
        return "0"
    with mpmath.workdps(40):
        x = mpmath.mpf(log10_value)
        exponent = int(mpmath.floor(x))
        mantissa = float(mpmath.power(10, x - exponent))
    text = f"{mantissa:.{digits - 1}f}"
    if text.startswith("10"):
        exponent += 1
        text = f"{mantissa / 10:.{digits - 1}f}"
    return f"{text}e{exponent:+d}"


def estimate(record: np.ndarray, log_scale: float = 0.0, per_valid: bool = False) -> Estimate:
    """Mean of the weights in `record` times e^log_scale.

    per_valid: divide by the valid samples only (the `uniform` estimator's mean over
    paths that exist) instead of by all samples (the unbiased `measure` estimator).
    """
    e, s, s2, n, n_valid, n_bad = (float(x) for x in record)
    n_int, n_valid_int, bad = int(n), int(n_valid), int(n_bad)
    denom = n_valid if per_valid else n
    warnings = []
    if bad:
        warnings.append(f"{bad} samples had NaN or +Inf weights and were dropped")
    if s <= 0.0 or denom <= 0.0:
        if n_int and not n_valid_int:
            warnings.append("no valid sample: the value is 0 within this many paths")
        return Estimate("0", None, None, 0.0, n_int, (n_valid / n) if n else 0.0, bad,
                        "; ".join(warnings) or None)
    with mpmath.workdps(40):
        lg = (mpmath.log10(mpmath.mpf(s)) + mpmath.mpf(e) * mpmath.log10(2)
              + mpmath.mpf(log_scale) / mpmath.log(10) - mpmath.log10(denom))
    rel_a, ess_a = spread(s, s2, denom)
    ess = float(ess_a)
    if denom > 1:
        rel = float(rel_a)
    else:
        rel = None
        warnings.append("one sample: no standard error")
    if ess < ESS_TRUSTED:
        warnings.append(f"effective sample size {ess:.3g} < {ESS_TRUSTED:.0f}: "
                        "the standard error is not reliable")
    return Estimate(format_value(lg), float(lg), rel, ess, n_int, n_valid / n, bad,
                    "; ".join(warnings) or None)
