"""The solvers by their `solver:` name, and `solve`, which runs one for every boundary
condition of a config. Each solver class takes (config, device) and has
run(bc, paths, seed, progress) -> Result."""
from __future__ import annotations

from typing import Optional

from fpi_cl.config.solve import SolveConfig, load_solve_config, parse_solve_config
from fpi_cl.errors import Interrupted, UserError
from fpi_cl.model.geometry import boundary_conditions
from fpi_cl.model.weights import check_weight_range
from fpi_cl.solvers.angles import AngleIntegrationSolver
from fpi_cl.solvers.forward import ForwardSolver
from fpi_cl.solvers.frenet import FrenetRootSolver
from fpi_cl.solvers.generation import GenerationSolver
from fpi_cl.solvers.perturbation import PerturbationSolver
from fpi_cl.solvers.result import ProgressHook, Result, SolveResults  # noqa: F401
from fpi_cl.solvers.smc import SmcSolver

SOLVERS = {
    "generation": GenerationSolver,
    "angle-integration": AngleIntegrationSolver,
    "perturbation": PerturbationSolver,
    "frenet-root-solve": FrenetRootSolver,
    "smc": SmcSolver,
    "forward": ForwardSolver,
}


def solver_class(name: str):
    try:
        return SOLVERS[name]
    except KeyError:
        raise UserError(f"solver: '{name}' is not available in this version "
                        f"(one of {', '.join(SOLVERS)})") from None


def as_config(config) -> SolveConfig:
    if isinstance(config, SolveConfig):
        return config
    if isinstance(config, dict):
        return parse_solve_config(config)
    return load_solve_config(config)


def solve(config, device=None, paths: Optional[int] = None, seed: Optional[int] = None,
          progress=None, scheduler: Optional[str] = None) -> SolveResults:
    """Evaluate G_M for every boundary condition of `config` (a SolveConfig, a dict or a
    YAML path). `device`: a Device, or a --device spec ("all" or a list such as "0,2"
    splits the run over those devices). `scheduler`: a Dask scheduler address or
    "local:N", as --scheduler (docs/cluster.md). A split run gives the same numbers as one
    device of its kind. Returns a SolveResults: the list of Result, one per condition
    (arclength major, angle minor), that also gives arrays on the sweep grid
    (docs/api.md). `progress`: True (a tqdm.auto bar), False or None, a callable(done,
    total) in paths, or a one-argument hook called with each increment (the CLI's bar).
    Raises Interrupted on Ctrl-C with the finished conditions' results (a SolveResults
    too)."""
    from fpi_cl.distributed.pool import open_device_or_pool
    from fpi_cl.io.provenance import RunClock, provenance
    clock = RunClock()
    cfg = as_config(config)
    updates = {k: v for k, v in (("paths", paths), ("seed", seed)) if v is not None}
    if updates:
        cfg = parse_solve_config({**cfg.model_dump(exclude_none=True), **updates})
    dev, pool = open_device_or_pool(device, scheduler)
    if pool is not None:
        return _split_solve(cfg, pool, progress, clock)
    bcs = boundary_conditions(cfg)
    check_weight_range(cfg, bcs)
    hook = ProgressHook(progress, len(bcs) * cfg.paths,
                        f"solving {len(bcs)} condition{'s' * (len(bcs) != 1)}")
    results = SolveResults.for_config(cfg)
    try:
        solver = solver_class(cfg.solver)(cfg, dev)
        for bc in bcs:
            results.append(solver.run(bc, cfg.paths, cfg.seed, hook))
    except KeyboardInterrupt:
        results.provenance = provenance(cfg, dev, clock, interrupted=True)
        raise Interrupted(results) from None
    finally:
        hook.close()
    results.provenance = provenance(cfg, dev, clock)
    return results


def _split_solve(cfg: SolveConfig, pool, progress, clock) -> SolveResults:
    """solve() over several devices or a Dask cluster (fpi_cl.distributed.run.solve), with
    the split in the provenance record as the CLI writes it."""
    from fpi_cl.distributed import solve as pool_solve
    from fpi_cl.io.provenance import provenance
    try:
        try:
            results = pool_solve(cfg, pool, progress=progress)
        except Interrupted as err:
            if isinstance(err.finished, SolveResults):
                err.finished.provenance = provenance(cfg, pool, clock, interrupted=True,
                                                     **pool.provenance_extra)
            raise
        results.provenance = provenance(cfg, pool, clock, **pool.provenance_extra)
        return results
    finally:
        pool.close()
