"""The broad part's table (docs/method.md §3.1) where Chebyshev fails: its size doubles until
the tolerance is met, or until doubling stops helping because float32 rounding of the
values sets the error."""
from __future__ import annotations

import numpy as np

from fpi_cl.model.weights import TABLE_TOLERANCE, build_broad_table


def test_a_table_stops_doubling_where_float32_rounding_sets_its_error():
    """At λ = 100 the values reach |log K| ~ 90, whose float32 rounding (~3e-6) is above the
    tolerance: the table stops at the first size whose doubling no longer helps (it went on
    to 2^20 entries, 70 s, at the same error), and that error is the rounding's."""
    table = build_broad_table(100.0, 1.0, 0.075)
    assert table.t_last <= 4096, table.t_last
    floor = float(np.abs(table.values).max()) * 2.0 ** -24
    assert TABLE_TOLERANCE < table.max_error < 4 * floor


def test_where_rounding_is_below_the_tolerance_the_tolerance_is_met():
    for lam in (0.5, 3.0):
        table = build_broad_table(lam, 1.0, 0.075)
        assert table.max_error <= TABLE_TOLERANCE, (lam, table.max_error)
