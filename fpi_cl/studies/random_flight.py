"""The random-flight identity study (docs/method.md §2) that tests/solvers/test_random_flight.py asserts,
as a table anyone can regenerate:

    fpi-cl random-flight [--device D]     (or: python -m fpi_cl.flight_study)

With W ≡ 1 the measure estimator converges to Δs^{-3} (4π)^N p_N(|q|), p_N the
Rayleigh–Treloar density, evaluated exactly (mpmath). Each row prints the estimate, the
truth, z in standard errors and ESS/n, for N free steps at |q|/N = ratio.
"""
from __future__ import annotations

import argparse
import math

import numpy as np

from fpi_cl.analytic.random_flight import log_normaliser
from fpi_cl.config.solve import parse_solve_config
from fpi_cl.model.geometry import boundary_conditions

FLOAT_FLOOR = 1e-6       # relative: N = 2 has zero variance, float factors are ~1e-7 exact
FREE_STEPS = [2, 3, 4, 5, 7, 8, 16, 64]
RATIOS = [0.05, 0.5, 0.95]
AXIS = np.array([1.0, 2.0, 2.0]) / 3.0   # off the coordinate axes, so frames are exercised
CASES = [(n, r, "bridge") for n in FREE_STEPS for r in RATIOS] + \
        [(n, r, "uniform") for n in FREE_STEPS if n <= 8 for r in RATIOS]


def flight_paths(n_free: int) -> int:
    return 1 << 18 if n_free >= 16 else 1 << 16


def flight_config(n_free: int, ratio: float, midpoint: str, paths: int, precision: str = "float",
                  seed: int = 11):
    """Δs = 1 and ω_S = ω_R = AXIS, so q = ratio · N · AXIS."""
    reach = ratio * n_free + 2.0
    return parse_solve_config(dict(
        weight="unit", segments=n_free + 2, arclength=float(n_free + 2), paths=paths, seed=seed,
        midpoint=midpoint, precision=precision,
        medium=dict(sigma_a=0.004, sigma_b=0.1, mu=1.0, epsilon=0.075),
        source=dict(position=[0, 0, 0], direction=AXIS.tolist()),
        receiver=dict(position=(reach * AXIS).tolist(), direction=AXIS.tolist())))


def z_score(result, bc) -> float:
    """(estimate − exact) in standard errors, the SE floored at float's rounding."""
    truth = math.exp(log_normaliser(bc))
    value = 10.0 ** result.log10
    se = math.hypot(result.rel_stderr * value, FLOAT_FLOOR * truth)
    return (value - truth) / se


def main(argv=None) -> None:
    from fpi_cl import solve
    from fpi_cl.device.opencl import open_device
    parser = argparse.ArgumentParser(prog="python -m fpi_cl.flight_study", description=__doc__.split("\n\n")[0])
    parser.add_argument("--device", help="index from `fpi-cl devices` or a name substring")
    args = parser.parse_args(argv)
    device = open_device(args.device)
    print(f"{'N':>3} {'|q|/N':>6} {'midpoint':>8} {'estimate':>12} {'exact':>12} {'z':>6} {'ESS/n':>7}")
    worst = (0.0, None)
    for n_free, ratio, midpoint in CASES:
        cfg = flight_config(n_free, ratio, midpoint, flight_paths(n_free))
        result = solve(cfg, device=device)[0]
        bc = boundary_conditions(cfg)[0]
        z = z_score(result, bc)
        worst = max(worst, (abs(z), (n_free, ratio, midpoint, z)), key=lambda w: w[0])
        print(f"{n_free:3d} {ratio:6.2f} {midpoint:>8} {10.0 ** result.log10:12.5e} "
              f"{math.exp(log_normaliser(bc)):12.5e} {z:+6.2f} {result.ess / result.paths:7.4f}")
    n_free, ratio, midpoint, z = worst[1]
    print(f"worst: z = {z:+.2f} at N = {n_free}, |q|/N = {ratio}, {midpoint}")


if __name__ == "__main__":
    main()
