"""The FPI-SW ground truth for M = 4, 5, 6 with its stated error (what `validate` and
the tests compare the Monte Carlo estimators with).

  M = 4  the corrected closed form (fpi_sw.py); error: its distance from the 1-D
         quadrature of the discrete integral (rounding, ~1e-15)
  M = 5  the recursion eq. 5.8 over the closed form (fpi_sw_recursion.py); error: the
         largest of its refinement estimate, the direct 3-D quadrature's (fpi_sw_m5.py)
         and the distance between the two
  M = 6  the recursion eq. 5.9; error: its refinement estimate
Errors are of the natural log of G_M (≈ relative errors).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from fpi_cl.analytic.fpi_sw import log_g4_closed_form, log_g4_quadrature
from fpi_cl.analytic.fpi_sw_m5 import log_g5_direct
from fpi_cl.analytic.fpi_sw_recursion import log_g5_recursion, log_g6_recursion

MAX_SEGMENTS = 6


@dataclass(frozen=True)
class Reference:
    log_value: float     # -inf: no path; +inf: G diverges (M = 4 at q = 0)
    log_error: float
    method: str
    detail: dict = field(default_factory=dict)


def fpi_sw_reference(bc, alpha: float) -> Reference:
    m = bc.segments
    if m == 4:
        value = log_g4_closed_form(bc, alpha)
        if not math.isfinite(value):
            return Reference(value, 0.0, "closed form (corrected eq. 5.7)")
        quad, quad_err = log_g4_quadrature(bc, alpha)
        return Reference(value, max(abs(value - quad), quad_err), "closed form (corrected eq. 5.7)",
                         {"quadrature_1d": quad})
    if m == 5:
        rec, rec_err = log_g5_recursion(bc, alpha)
        if not math.isfinite(rec):
            return Reference(rec, 0.0, "recursion eq. 5.8 + direct 3-D quadrature")
        direct, direct_err = log_g5_direct(bc, alpha)
        return Reference(rec, max(rec_err, direct_err, abs(rec - direct)),
                         "recursion eq. 5.8 + direct 3-D quadrature",
                         {"direct_3d": direct, "recursion_error": rec_err, "direct_error": direct_err})
    if m == 6:
        rec, rec_err = log_g6_recursion(bc, alpha)
        return Reference(rec, rec_err, "recursion eq. 5.9")
    raise ValueError(f"no FPI-SW reference for M = {m} (M <= {MAX_SEGMENTS})")
