"""Throughput: paths/s of the generation solver on a device, beside the numpy reference
in the same run (M in {6, 18, 66, 258} by default, float and double, FPI-RT weights);
beside it, the perturbation solver (crankshaft chains, same device, chain states/s, and
its numpy mirror) and the prior work's frenet-root-solve (numpy/scipy, double), so that
one run gives the dissertation's Tables 4.1/4.2/5.16 on this machine.

Time to a trustworthy answer (time_to_error): seconds to a 5 % relative standard error at
M = 66, FPI-RT, in the validation cells S = 12, 0° and S = 20, 90°, for `smc` (one default
solve, its time scaled by (rel. SE / 5 %)², since the error falls as 1/√runs) and for
`generation` (one solve of GENERATION_ERROR_PATHS paths, its time scaled to an ESS of
1/0.05² = 400 — optimistic: with ESS ~1 the ESS does not grow in proportion, and the
estimate is decades low, which the rows show beside smc's value).

Every throughput row runs the dissertation's validation condition (S = 12, receiver 10 away, aligned
directions, Table 5.1 medium). paths_per_second is wall time of a whole solve (host
reduction included) after a warm-up solve; kernel_paths_per_second counts kernel time
only. The reference, being slow, runs fewer paths.
"""
from __future__ import annotations

import time

from fpi_cl.config.solve import parse_solve_config
from fpi_cl.errors import Interrupted
from fpi_cl.model.geometry import boundary_conditions

BENCH_SEGMENTS = (6, 18, 66, 258)
DEVICE_PATHS = {6: 1 << 22, 18: 1 << 21, 66: 1 << 21, 258: 1 << 19}
REFERENCE_PATHS = {6: 1 << 15, 18: 1 << 14, 66: 1 << 13, 258: 1 << 11}
BENCH_SOLVERS = ("generation", "perturbation", "frenet-root-solve")
CHAIN_REFERENCE = (64, 256)             # numpy mirror of the chains: chains, moves
ERROR_TARGET = 0.05
ERROR_CELLS = ((12.0, 0.0), (20.0, 90.0))
GENERATION_ERROR_PATHS = 1 << 22
FRENET_PATHS = {6: 16, 18: 100, 66: 100, 258: 25}   # a few seconds each (M = 6 fails 96 %)


def bench_config(segments: int, precision: str, paths: int, solver: str = "generation"):
    return parse_solve_config({
        "solver": solver, "weight": "fpi-rt", "estimator": "measure", "segments": segments,
        "paths": paths, "seed": 1, "precision": precision, "arclength": 12.0,
        "medium": {"sigma_a": 0.004, "sigma_b": 0.1, "mu": 1.0, "epsilon": 0.075},
        "source": {"position": [0, 0, 0], "direction": [1, 0, 0]},
        "receiver": {"position": [10, 0, 0], "direction": [1, 0, 0]},
    }, "bench")


def _scaled(table: dict, segments: int) -> int:
    if segments in table:
        return table[segments]
    nearest = min(table, key=lambda m: abs(m - segments))
    return max(1 << 10, int(table[nearest] * nearest / segments))


def run(device=None, segments=BENCH_SEGMENTS, paths=None, precisions=("float", "double"),
        echo=print, reference_paths=None, solvers=BENCH_SOLVERS) -> list[dict]:
    """One row per (M, precision): device and reference paths/s and their ratio; with
    `solvers`, rows for the perturbation solver per (M, precision) and frenet-root-solve
    per M follow generation's."""
    from fpi_cl.device.opencl import Device, open_device
    from fpi_cl.reference import reference_estimate
    from fpi_cl.solvers.generation import GenerationSolver

    dev = device if isinstance(device, Device) else open_device(device)
    echo(f"device: {dev.label}")
    rows: list[dict] = []
    try:
        for m in segments:
            for precision in precisions:
                if precision == "double" and not dev.has_double:
                    continue
                n = paths or _scaled(DEVICE_PATHS, m)
                cfg = bench_config(m, precision, n)
                bc = boundary_conditions(cfg)[0]
                solver = GenerationSolver(cfg, dev)
                # The first run builds the program and lets the OpenCL driver compile its
                # launch specialisations (PoCL does so on first use); the second is timed.
                solver.run(bc, n, cfg.seed)
                result = solver.run(bc, n, cfg.seed)
                n_ref = reference_paths or min(n, _scaled(REFERENCE_PATHS, m))
                t0 = time.perf_counter()
                reference_estimate(cfg, bc, n_ref, cfg.seed)
                ref_rate = n_ref / (time.perf_counter() - t0)
                row = {
                    "solver": "generation",
                    "segments": m, "precision": precision, "weight": "fpi-rt",
                    "paths": n, "paths_per_second": result.paths_per_second,
                    "kernel_paths_per_second": n / solver.last_kernel_seconds,
                    "reference_paths": n_ref, "reference_paths_per_second": ref_rate,
                    "ratio": result.paths_per_second / ref_rate,
                    "lanes": solver.lanes, "work_group_size": solver.group,
                }
                rows.append(row)
                echo(f"M = {m:4d} {precision:6s} {row['paths_per_second']:10.4g} paths/s   "
                     f"reference {ref_rate:9.4g} paths/s   ratio {row['ratio']:7.1f}")
                if "perturbation" in solvers:
                    rows.append(_perturbation_row(dev, m, precision, n, row, echo))
            if "frenet-root-solve" in solvers:
                generation = [r for r in rows if r["segments"] == m and r["solver"] == "generation"]
                rows.append(_frenet_row(m, paths, generation[-1] if generation else None, echo))
    except KeyboardInterrupt:
        raise Interrupted(rows) from None
    return rows


def _perturbation_row(dev, m: int, precision: str, n: int, generation: dict, echo) -> dict:
    """Chain states/s of `solver: perturbation` (default chain block, burn-in included)
    and of its numpy mirror, for the same condition as the generation row."""
    from fpi_cl.solvers.perturbation import PerturbationSolver, attenuation_setup
    from fpi_cl.reference.perturb import run_chains
    from fpi_cl.model.weights import joint_log_weight_fn
    cfg = bench_config(m, precision, n, "perturbation")
    bc = boundary_conditions(cfg)[0]
    solver = PerturbationSolver(cfg, dev)
    solver.run(bc, n, cfg.seed)                 # build and launch specialisation
    result = solver.run(bc, n, cfg.seed)
    chains, moves = CHAIN_REFERENCE
    joint = joint_log_weight_fn(cfg, attenuation_setup(cfg, bc))
    t0 = time.perf_counter()
    run_chains(bc, range(chains), cfg.seed, moves, joint, reproject_every=100, precision=precision)
    ref_rate = chains * moves / (time.perf_counter() - t0)
    row = {"solver": "perturbation", "segments": m, "precision": precision, "weight": "fpi-rt",
           "paths": result.paths, "paths_per_second": result.paths_per_second,
           "kernel_paths_per_second": result.paths / solver.last_kernel_seconds,
           "reference_paths": chains * moves, "reference_paths_per_second": ref_rate,
           "ratio": result.paths_per_second / ref_rate, "lanes": solver.lanes,
           "work_group_size": solver.local_size,
           "vs_generation": result.paths_per_second / generation["paths_per_second"]}
    echo(f"M = {m:4d} {precision:6s} {row['paths_per_second']:10.4g} chain states/s (perturbation)   "
         f"numpy {ref_rate:9.4g}   {row['vs_generation']:.3g} x generation")
    return row


def _frenet_row(m: int, paths, generation: dict | None, echo) -> dict:
    """Paths/s of the prior work's root-solve perturbation (numpy/scipy, double, failed
    solves included in the time), with its failure rate."""
    from fpi_cl.solvers.frenet import FrenetRootSolver
    nearest = min(FRENET_PATHS, key=lambda k: abs(k - m))
    n = max(16, FRENET_PATHS[nearest] * nearest // m)
    n = min(paths, n) if paths else n
    cfg = parse_solve_config({**bench_config(m, "double", n, "frenet-root-solve").model_dump(exclude_none=True),
                              "chain": {"length": n, "burn_in": 0}}, "bench")
    bc = boundary_conditions(cfg)[0]
    result = FrenetRootSolver(cfg).run(bc, n, cfg.seed)
    row = {"solver": "frenet-root-solve", "segments": m, "precision": "double", "weight": "fpi-rt",
           "paths": result.paths, "paths_per_second": result.paths_per_second,
           "failure_rate": result.extra["failure_rate"],
           "vs_generation": (result.paths_per_second / generation["paths_per_second"]
                             if generation else None)}
    echo(f"M = {m:4d} double {row['paths_per_second']:10.4g} paths/s (frenet-root-solve, numpy)   "
         f"failure rate {row['failure_rate']:.2f}")
    return row


def _cell_config(solver: str, arclength: float, angle: float, paths=None):
    data = {**bench_config(66, "float", 1, solver).model_dump(exclude_none=True)}
    data.pop("arclength")
    data["sweep"] = {"arclength": [arclength], "receiver_angle_deg": [angle]}
    data.pop("paths")
    if paths is not None:
        data["paths"] = paths
    return parse_solve_config(data, "bench")


def time_to_error(device=None, echo=print, cells=ERROR_CELLS,
                  generation_paths: int = GENERATION_ERROR_PATHS) -> list[dict]:
    """Seconds to a 5 % relative standard error at M = 66 (FPI-RT) per cell, for smc
    (measured at its defaults and scaled) and generation (extrapolated from its ESS)."""
    from fpi_cl.device.opencl import Device, open_device
    from fpi_cl.solvers.registry import solve
    dev = device if isinstance(device, Device) else open_device(device)
    rows = []
    for arclength, angle in cells:
        smc_cfg = _cell_config("smc", arclength, angle)
        r = solve(smc_cfg, device=dev)[0]
        smc_t = r.seconds * (r.rel_stderr / ERROR_TARGET) ** 2 if r.rel_stderr else None
        rows.append({"solver": "smc", "segments": 66, "arclength": arclength,
                     "receiver_angle_deg": angle, "log10": r.log10, "rel_stderr": r.rel_stderr,
                     "seconds": r.seconds, "seconds_to_5_percent": smc_t,
                     "stability_z": r.extra.get("stability_z"), "warning": r.warning})
        echo(f"M =   66 S = {arclength:g} {angle:g}°: smc log10 {r.log10:.4f} ± "
             f"{r.rel_stderr:.3g} in {r.seconds:.1f} s -> {smc_t:.4g} s to 5 %")
        gen_cfg = _cell_config("generation", arclength, angle, generation_paths)
        solve(_cell_config("generation", arclength, angle, 1 << 12), device=dev)   # build
        g = solve(gen_cfg, device=dev)[0]
        ess_needed = 1.0 / ERROR_TARGET ** 2
        gen_t = g.seconds * ess_needed / g.ess if g.ess > 0 else None
        rows.append({"solver": "generation", "segments": 66, "arclength": arclength,
                     "receiver_angle_deg": angle, "log10": g.log10, "rel_stderr": g.rel_stderr,
                     "ess": g.ess, "paths": g.paths, "seconds": g.seconds,
                     "seconds_to_5_percent": gen_t,
                     "log10_below_smc": (r.log10 - g.log10) if (g.log10 is not None and r.log10 is not None) else None})
        echo(f"M =   66 S = {arclength:g} {angle:g}°: generation log10 {g.log10:.4f} ESS {g.ess:.3g} "
             f"in {g.seconds:.1f} s -> {gen_t:.4g} s to ESS 400 (extrapolated), "
             f"{rows[-1]['log10_below_smc']:.3g} decades below smc")
    return rows
