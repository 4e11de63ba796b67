"""How the moves of `solver: smc` mix at the target (docs/method.md §5.7): from the
particles one SMC run leaves at β = 1, each kind of crankshaft move runs at β = 1 and is
measured by its acceptance rate and the integrated autocorrelation time of log W (in
moves; Sokal's window). Kinds: `uniform` (θ uniform on the circle, §4.2's move, blocks
per chain), `small-angle` (θ in ±turn_scale / s at the run's final adapted scale,
blocks shared by groups of 16), and the small-angle move at a tenth and ten times that
scale. Used for the numbers in docs/method.md; `python -m fpi_cl.studies.smc_moves`.
"""
from __future__ import annotations

import json
import math
import sys
import time

import numpy as np

from fpi_cl.config.solve import parse_solve_config
from fpi_cl.model.geometry import boundary_conditions
from fpi_cl.solvers.perturbation import ChainPlan, attenuation_setup
from fpi_cl.solvers.smc import RUN_STRIDE, SmcSolver
from fpi_cl.studies.perturbation import autocorrelation, integrated_time
from fpi_cl.analytic.random_flight import log_normaliser


def move_study(config, device, trace_moves: int = 20_000, thinning: int = 10,
               accept_moves: int = 2_000, echo=print) -> list[dict]:
    solver = SmcSolver(config, device)
    bc = boundary_conditions(config)[0]
    ws = attenuation_setup(config, bc)
    particles = solver.particles(config.paths)
    run = solver.run_once(bc, ws, 0, particles, config.seed, log_normaliser(bc))
    start_steps = solver.last_chain_set.steps()
    scale = solver.last_turn_scale
    kinds = [("uniform", 0.0, False), ("small-angle", scale, True),
             ("small-angle x0.1", 0.1 * scale, True), ("small-angle x10", 10.0 * scale, True)]
    rows = []
    for k, (name, turn_scale, shared) in enumerate(kinds):
        # chain ids no run uses, so these moves draw fresh numbers
        cs = solver.chain_set(bc, (1000 + k) * RUN_STRIDE, particles, config.seed, ws)
        cs.load_steps(start_steps)
        plan = ChainPlan(particles, 1, 1 << 60, 1, config.smc.reproject_every if config.smc else 100)
        t0 = time.perf_counter()
        kept = cs.advance(accept_moves, plan, beta=1.0, turn_scale=turn_scale,
                          count_accepted=True, shared_blocks=shared)
        seconds = time.perf_counter() - t0
        acceptance = float(kept.sum()) / (particles * accept_moves)
        first = cs.moves_done
        trace_plan = ChainPlan(particles, trace_moves // thinning, first, thinning, plan.reproject_every)
        trace = cs.advance(trace_moves, trace_plan, trace=True, beta=1.0, turn_scale=turn_scale,
                           shared_blocks=shared)
        rho = autocorrelation(trace, max_lag=trace.shape[0] // 4)
        tau, window = integrated_time(rho)
        row = {"move": name, "turn_scale": turn_scale, "acceptance": acceptance,
               "tau_int_moves": tau * thinning, "window_moves": window * thinning,
               "moves_per_second": particles * accept_moves / seconds,
               "mean_log10_w": float(np.mean(trace) / math.log(10))}
        rows.append(row)
        echo(f"  {name:18s} scale {turn_scale:8.3g}: acceptance {acceptance:.3f}, "
             f"tau_int {row['tau_int_moves']:9.4g} moves, {row['moves_per_second']:.3g} moves/s")
    return [{"arclength": bc.arclength, "receiver_angle_deg": bc.receiver_angle_deg,
             "segments": bc.segments, "run_log10": run.log_z / math.log(10),
             "temperatures": run.temperatures, "moves": rows}]


def main(argv=None) -> None:
    from fpi_cl.device.opencl import open_device
    argv = sys.argv[1:] if argv is None else argv
    cells = [(12.0, 0.0), (20.0, 90.0)]
    out = []
    dev = open_device(None)
    for s, a in cells:
        cfg = parse_solve_config({
            "solver": "smc", "weight": "fpi-rt", "segments": 66, "seed": 1,
            "medium": {"sigma_a": 0.004, "sigma_b": 0.1, "mu": 1.0, "epsilon": 0.075},
            "source": {"position": [0, 0, 0], "direction": [1, 0, 0]},
            "receiver": {"position": [10, 0, 0], "direction": [1, 0, 0]},
            "sweep": {"arclength": [s], "receiver_angle_deg": [a]},
            "smc": {"particles": 256, "runs": 1, "check_runs": 0}}, "smc_moves")
        print(f"S = {s:g}, {a:g}°:")
        out += move_study(cfg, dev)
    if argv:
        with open(argv[0], "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
