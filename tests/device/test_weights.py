"""FPI-RT per-joint weights (docs/method.md §3): the closed-form series against direct quadrature of
eq. 3.18, and the device's kernel (Chebyshev or table fit) against the series."""
from __future__ import annotations

import math

import numpy as np
import pyopencl as cl
import pytest

from tests.helpers import first_bc, make_config
from fpi_cl.analytic.fpi_rt import log_joint_quadrature
from fpi_cl.solvers.generation import GenerationSolver
from fpi_cl.solvers.probes import PROBE_PROGRAM
from fpi_cl.model.weights import weight_setup
from fpi_cl.model.weights import TABLE_TOLERANCE, log_joint_series, phase_norm, series_lambda

# x = |T' - T| in [0, 2]: the straight joint, tiny turns, the narrow width ε, then broad.
TURNS = [0.0, 1e-3, 0.075, 0.3, 1.0, 2.0]

# (μ, ε, λ values): the validation phase function over λ from thin to dense media, a
# wider phase function with a larger ε, and the small μ whose broad part is so narrow
# that the quadrature at x >= 1 cancels through ~40 digits (exercises the precision rise).
SERIES_CASES = [
    (1.0, 0.075, [1e-3, 0.03, 1.0, 7.0, 50.0]),
    (0.5, 0.15, [1e-3, 1.0, 50.0]),
    (0.02, 0.075, [1e-3]),
]


@pytest.mark.parametrize("mu, eps, lam", [(mu, eps, lam) for mu, eps, lams in SERIES_CASES
                                          for lam in lams])
def test_series_equals_fourier_quadrature(mu, eps, lam):
    series = log_joint_series(np.array(TURNS), lam, mu, eps)
    for x, log_series in zip(TURNS, series):
        log_quad = log_joint_quadrature(x, lam, mu, eps)
        rel = math.expm1(log_series - log_quad)
        assert abs(rel) <= 1e-8, f"x={x}: series K differs from quadrature by {rel:.2e} relative"


def sigma_b_for_lambda(lam: float, ds: float, mu: float) -> float:
    return lam / (ds * phase_norm(mu))


# (label, σ_b or None, μ, ε, arclength, segments, λ when σ_b is None, fit kind expected).
# Validation media at several Δs (thin: λ ~ 0.01-0.4), dense media (λ = 50), and small
# μ where build_broad_fit falls back to the table.
MEDIA = [
    ("validation S=12 M=4", 0.1, 1.0, 0.075, 12.0, 4, None, "chebyshev"),
    ("validation S=12 M=66", 0.1, 1.0, 0.075, 12.0, 66, None, "chebyshev"),
    ("validation S=20 M=258", 0.1, 1.0, 0.075, 20.0, 258, None, "chebyshev"),
    ("dense λ=50 M=4", None, 1.0, 0.075, 12.0, 4, 50.0, "chebyshev"),
    ("dense λ=50 M=66", None, 1.0, 0.075, 12.0, 66, 50.0, "chebyshev"),
    ("μ=0.02 σ_b=0.1 M=66", 0.1, 0.02, 0.075, 12.0, 66, None, "table"),
    ("μ=0.05 λ=1 M=4", None, 0.05, 0.075, 12.0, 4, 1.0, "table"),
    ("μ=0.02 λ=10 M=66", None, 0.02, 0.075, 12.0, 66, 10.0, "table"),
]

# Dense in t = x² on [0, 4], plus a geometric run down to t ~ 0 where the narrow k = 0
# term and the broad part cross over.
T_GRID = np.unique(np.concatenate([np.linspace(0.0, 4.0, 40001), np.geomspace(1e-9, 4.0, 4000)]))


def media_config(sigma_b, mu, eps, arclength, segments, lam, precision):
    if sigma_b is None:
        sigma_b = sigma_b_for_lambda(lam, arclength / segments, mu)
    return make_config(weight="fpi-rt", precision=precision, segments=segments, arclength=arclength,
                       medium=dict(sigma_a=0.004, sigma_b=sigma_b, mu=mu, epsilon=eps))


def device_log_joint(solver, ws, t):
    """Run kernel `joint_weights` on t; returns (log K per t, the t the device saw)."""
    lanes = solver.lanes
    count = len(t)
    padded = -(-count // lanes) * lanes   # each work-item reads and writes `lanes` entries
    t_host = np.zeros(padded, solver.real)
    t_host[:count] = t
    ctx, queue, mf = solver.device.context, solver.device.queue, cl.mem_flags
    t_buf = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=t_host)
    out = np.empty(padded, solver.real)
    out_buf = cl.Buffer(ctx, mf.WRITE_ONLY, out.nbytes)
    kernel = solver.kernel(ws, "joint_weights", PROBE_PROGRAM)
    kernel(padded // lanes, None, count=count, t_in=t_buf, **solver.weight_args(ws), out=out_buf)
    cl.enqueue_copy(queue, out, out_buf).wait()
    return out[:count].astype(np.float64), t_host[:count].astype(np.float64)


def test_media_cover_both_fit_kinds():
    # If build_broad_fit's choice moves, MEDIA must be re-picked to keep covering both.
    kinds = set()
    for label, sigma_b, mu, eps, arclength, segments, lam, expected in MEDIA:
        config = media_config(sigma_b, mu, eps, arclength, segments, lam, "double")
        ws = weight_setup(config, first_bc(config))
        got = "chebyshev" if ws.chebyshev else "table"
        assert got == expected, f"{label}: fit is a {got}, MEDIA expects a {expected}"
        kinds.add(got)
    assert kinds == {"chebyshev", "table"}


@pytest.mark.parametrize("precision", ["float", "double"])
@pytest.mark.parametrize("label, sigma_b, mu, eps, arclength, segments, lam, kind", MEDIA,
                         ids=[m[0] for m in MEDIA])
@pytest.mark.opencl
def test_device_joint_weights_match_series(device, precision, label, sigma_b, mu, eps,
                                           arclength, segments, lam, kind):
    if precision == "double" and not device.has_double:
        pytest.skip("device has no double precision")
    config = media_config(sigma_b, mu, eps, arclength, segments, lam, precision)
    bc = first_bc(config)
    ws = weight_setup(config, bc)
    lam = series_lambda(config.medium.sigma_b, bc.ds, mu)
    assert ws.table_error is not None and ws.table_error <= TABLE_TOLERANCE
    solver = GenerationSolver(config, device)
    log_device, t_seen = device_log_joint(solver, ws, T_GRID)
    # Reference at the t the device received (float32 rounding of t alone moves log K by
    # up to ~2e-5 where d log K/dt = -1/(2ε²), which is not the kernel's error).
    log_series = log_joint_series(np.sqrt(t_seen), lam, mu, eps)
    error = np.abs(log_device - log_series)
    worst = int(np.argmax(error))
    assert np.all(np.isfinite(log_device))
    # docs/method.md §3: relative error of W_S <= 1e-5 against the series.
    assert error[worst] <= 1e-5, f"λ={lam:.3g}: |Δ log K| = {error[worst]:.2e} at t = {t_seen[worst]:.6g}"
    if precision == "double":
        # Double arithmetic leaves only the fit's own error: the reported figure (probed
        # on a coarser set) must describe it, or the solver's table warning means nothing.
        assert error[worst] <= 1.1 * ws.table_error + 1e-9, (
            f"fit reports {ws.table_error:.2e}, measured {error[worst]:.2e}")
