"""Validation studies (`fpi-cl validate`): run every method of a validation config over
its sweep, for each weight model, and compare them cell by cell.

The comparison is in standard-error units: for an unbiased estimate x with relative
standard error s_x against a reference t with relative error s_t,

    z = (x - t) / sqrt((x s_x)² + (t s_t)²),

computed from the ratio x/t so that values far outside double range compare exactly.
FPI-SW is compared against its quadrature (the truth), and so is FPI-RT at M = 5 and 6
(fpi_cl/analytic/fpi_rt_reference.py); elsewhere FPI-RT has none, and its unbiased
estimators are compared with each other (angles-measure against generation-measure).
The uniform estimators (the dissertation's) estimate a different quantity: they are
shown as ratios to the reference, with and without the random-flight normaliser K_M.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from typing import Callable, Optional

from fpi_cl.analytic.fpi_rt_reference import fpi_rt_reference
from fpi_cl.analytic.fpi_sw_reference import fpi_sw_reference
from fpi_cl.analytic.random_flight import log_normaliser
from fpi_cl.errors import Interrupted
from fpi_cl.model.geometry import boundary_conditions
from fpi_cl.model.records import ESS_TRUSTED, format_value
from fpi_cl.config.validation import UNBIASED, ValidationConfig
from fpi_cl.model.weights import sw_alpha

LN10 = math.log(10.0)
Z_LIMIT = 4.0          # agreement threshold, in standard errors
FPI_RT_QUADRATURE_SEGMENTS = (5, 6)   # where FPI-RT has a quadrature (fpi_rt_reference)


@dataclass
class Cell:
    arclength: float
    angle: Optional[float]
    feasible: bool
    log10: Optional[float]        # None: value 0; +inf: divergent (M = 4 at q = 0)
    rel_err: Optional[float]      # relative standard error, or the quadrature's relative error
    value: str
    ess: Optional[float] = None
    valid_fraction: Optional[float] = None
    warning: Optional[str] = None
    paths: int = 0
    seconds: float = 0.0

    @property
    def key(self):
        return (self.arclength, self.angle)

    @property
    def trusted(self) -> bool:
        """A usable error bar: an estimate with no warning (ESS >= 100 and more)."""
        return (self.feasible and self.log10 is not None and math.isfinite(self.log10)
                and self.rel_err is not None and not self.warning
                and (self.ess is None or self.ess >= ESS_TRUSTED))

    @classmethod
    def from_result(cls, r) -> "Cell":
        return cls(r.arclength, r.receiver_angle_deg, r.feasible, r.log10, r.rel_stderr, r.value,
                   r.ess, r.valid_fraction, r.warning, r.paths, r.seconds)


@dataclass
class Table:
    weight: str
    method: str
    paths: Optional[int]          # None for quadrature
    cells: dict = field(default_factory=dict)     # (S, angle) -> Cell
    seconds: float = 0.0
    complete: bool = False
    note: str = ""

    def cell(self, key) -> Optional[Cell]:
        return self.cells.get(key)


@dataclass
class Study:
    config: ValidationConfig
    source: str
    device: str
    tables: list = field(default_factory=list)          # comparison runs
    convergence: list = field(default_factory=list)     # convergence runs (M = 66)
    interrupted: bool = False
    seconds: float = 0.0

    @cached_property
    def conditions(self) -> dict:
        """(S, angle) -> BoundaryCondition, in the sweep's order."""
        cfg = self.config.solve_config(self.config.weights[0], "generation-measure")
        return {(bc.arclength, bc.receiver_angle_deg): bc for bc in boundary_conditions(cfg)}

    @property
    def keys(self):
        return list(self.conditions)

    @property
    def rows(self):
        return list(dict.fromkeys(k[0] for k in self.keys))

    @property
    def columns(self):
        return list(dict.fromkeys(k[1] for k in self.keys))

    def table(self, weight: str, method: str) -> Optional[Table]:
        return next((t for t in self.tables if t.weight == weight and t.method == method), None)

    def reference(self, weight: str) -> Optional[Table]:
        """The table others are measured against: quadrature, else smc (where generation's
        ESS collapses), else generation-measure."""
        return (self.table(weight, "quadrature") or self.table(weight, "smc")
                or self.table(weight, "generation-measure"))


# --- running ---------------------------------------------------------------------------

def quadrature_table(cfg: ValidationConfig, echo=None, weight: str = "fpi-sw") -> Table:
    """Ground truth for every cell of the sweep: FPI-SW's (M <= 6), or FPI-RT's (M = 5, 6)."""
    solve_cfg = cfg.solve_config(weight, "generation-measure")
    table = Table(weight, "quadrature", None)
    start = time.perf_counter()
    methods = set()
    for bc in boundary_conditions(solve_cfg):
        t0 = time.perf_counter()
        key = (bc.arclength, bc.receiver_angle_deg)
        if not bc.feasible:
            table.cells[key] = Cell(*key, False, None, None, "0")
            continue
        if weight == "fpi-rt":
            ref = fpi_rt_reference(bc, cfg.medium)
        else:
            ref = fpi_sw_reference(bc, sw_alpha(cfg.medium.sigma_b, cfg.medium.mu, bc.ds))
        methods.add(ref.method)
        log10 = ref.log_value / LN10
        if math.isinf(ref.log_value) and ref.log_value > 0:
            table.cells[key] = Cell(*key, True, math.inf, None, "inf",
                                    warning="G_4 diverges at q = 0")
        else:
            table.cells[key] = Cell(*key, True, log10, math.expm1(ref.log_error), format_value(log10, 8),
                                    seconds=time.perf_counter() - t0)
    table.seconds = time.perf_counter() - start
    table.complete = True
    table.note = "; ".join(sorted(methods))
    if echo:
        label = "FPI-RT" if weight == "fpi-rt" else "FPI-SW"
        echo(f"{cfg.name}: {label} quadrature of {len(table.cells)} cells in {table.seconds:.1f} s")
    return table


def monte_carlo_table(cfg: ValidationConfig, weight: str, method: str, paths: int, device,
                      progress=None) -> Table:
    """One solver over the sweep. On Ctrl-C raises Interrupted(table) with the cells that
    finished."""
    from fpi_cl.distributed import solve_function
    solve = solve_function(device)      # one device, several, or a Dask cluster
    solve_cfg = cfg.solve_config(weight, method, paths)
    # smc is sized by its own block: its table counts the samples it takes
    table = Table(weight, method, solve_cfg.paths if method == "smc" else paths)
    start = time.perf_counter()
    try:
        results = solve(solve_cfg, device=device, progress=progress)
    except Interrupted as err:
        for r in err.finished:
            c = Cell.from_result(r)
            table.cells[c.key] = c
        table.seconds = time.perf_counter() - start
        raise Interrupted(table) from None
    for r in results:
        c = Cell.from_result(r)
        table.cells[c.key] = c
    table.seconds = time.perf_counter() - start
    table.complete = True
    return table


def planned_runs(cfg: ValidationConfig, full: bool = False):
    """[(section, weight, method, paths)] in run order; section is 'compare' or
    'convergence'. Convergence runs at the comparison's path count reuse its table."""
    runs = []
    for weight in cfg.weights:
        for method in cfg.methods:
            if method == "quadrature" and not (
                    weight == "fpi-sw" or (weight == "fpi-rt" and cfg.segments in FPI_RT_QUADRATURE_SEGMENTS)):
                continue
            runs.append(("compare", weight, method, None if method == "quadrature" else cfg.paths))
    if cfg.convergence:
        counts = list(cfg.convergence.paths) + (list(cfg.convergence.full) if full else [])
        for weight in cfg.convergence_weights():
            for method in cfg.convergence.methods:
                for n in sorted(set(counts)):
                    if method in cfg.methods and n == cfg.paths:
                        continue
                    runs.append(("convergence", weight, method, n))
    return runs


def total_paths(cfg: ValidationConfig, full: bool = False) -> int:
    cells = len(boundary_conditions(cfg.solve_config(cfg.weights[0], "generation-measure")))
    return sum(cells * n for _, _, _, n in planned_runs(cfg, full) if n)


def run_study(cfg: ValidationConfig, source: str, device, full: bool = False,
              progress: Optional[Callable[[int], None]] = None, echo=None) -> Study:
    """Every planned run of `cfg` on `device`. Ctrl-C stops it: the study comes back with
    interrupted = True and what finished (a partial table included)."""
    study = Study(cfg, source, device.label)
    start = time.perf_counter()
    try:
        for section, weight, method, paths in planned_runs(cfg, full):
            if method == "quadrature":
                study.tables.append(quadrature_table(cfg, echo, weight=weight))
                continue
            try:
                table = monte_carlo_table(cfg, weight, method, paths, device, progress)
            except Interrupted as err:
                (study.tables if section == "compare" else study.convergence).append(err.finished)
                raise KeyboardInterrupt from None
            (study.tables if section == "compare" else study.convergence).append(table)
            if echo:
                echo(f"{cfg.name}: {weight} {method}, {paths:,} paths per cell: {table.seconds:.1f} s")
        if cfg.convergence:
            for weight in cfg.convergence_weights():
                for method in cfg.convergence.methods:
                    main = study.table(weight, method)
                    if main is not None and main.paths is not None:
                        study.convergence.append(main)
            study.convergence.sort(key=lambda t: (t.weight, t.method, t.paths))
    except KeyboardInterrupt:
        study.interrupted = True
    study.seconds = time.perf_counter() - start
    return study


# --- comparing -------------------------------------------------------------------------

def ratio(cell: Optional[Cell], ref: Optional[Cell]) -> Optional[float]:
    """cell / ref, or None where either is missing, zero or not finite."""
    if (cell is None or ref is None or cell.log10 is None or ref.log10 is None
            or not math.isfinite(cell.log10) or not math.isfinite(ref.log10)):
        return None
    return 10.0 ** (cell.log10 - ref.log10)


def z_score(cell: Optional[Cell], ref: Optional[Cell]) -> Optional[float]:
    rho = ratio(cell, ref)
    if rho is None or cell.rel_err is None:
        return None
    var = (rho * cell.rel_err) ** 2 + (ref.rel_err or 0.0) ** 2
    if var <= 0.0:
        return 0.0 if rho == 1.0 else math.copysign(math.inf, rho - 1.0)
    return (rho - 1.0) / math.sqrt(var)


def normalised_ratio(study: Study, cell: Optional[Cell], ref: Optional[Cell]) -> Optional[float]:
    """(uniform estimate × K_M) / reference: the dissertation's estimator with the
    random-flight normaliser it lacked (still biased: its samples are not uniform)."""
    rho = ratio(cell, ref)
    if rho is None:
        return None
    return rho * math.exp(_log_normaliser(study.conditions[cell.key]))


@lru_cache(maxsize=4096)
def _log_normaliser(bc) -> float:
    return log_normaliser(bc)


@dataclass
class Agreement:
    method: str
    reference: str
    compared: int = 0            # cells with a trusted error bar on both sides
    within: int = 0              # of those, |z| <= Z_LIMIT
    untrusted: int = 0           # feasible cells whose error bar is flagged
    worst: Optional[tuple] = None    # (|z|, z, cell, ref cell)
    z: dict = field(default_factory=dict)    # key -> z (all computable cells)


def agreement(study: Study, weight: str, method: str) -> Optional[Agreement]:
    """z of an unbiased method against the weight's reference, cell by cell."""
    ref_table = study.reference(weight)
    table = study.table(weight, method)
    if ref_table is None or table is None or ref_table is table or method not in UNBIASED:
        return None
    out = Agreement(method, ref_table.method)
    for key in study.keys:
        c, r = table.cell(key), ref_table.cell(key)
        if c is None or r is None or not c.feasible or not r.feasible:
            continue
        z = z_score(c, r)
        if z is None:
            if c.log10 is not None or (r.log10 is not None and math.isfinite(r.log10)):
                out.untrusted += 1
            continue
        out.z[key] = z
        if not (c.trusted and (r.trusted or ref_table.method == "quadrature")):
            out.untrusted += 1
            continue
        out.compared += 1
        out.within += abs(z) <= Z_LIMIT
        if out.worst is None or abs(z) > out.worst[0]:
            out.worst = (abs(z), z, c, r)
    return out


def ratio_range(study: Study, weight: str, method: str, normalised: bool = False):
    """(min, max) of method / reference (optionally × K_M) over the cells where both have
    trusted error bars; None if there are none."""
    ref_table, table = study.reference(weight), study.table(weight, method)
    if ref_table is None or table is None:
        return None
    values = []
    for key in study.keys:
        c, r = table.cell(key), ref_table.cell(key)
        if r is None or not r.trusted or c is None or not c.trusted:
            continue
        v = normalised_ratio(study, c, r) if normalised else ratio(c, r)
        if v is not None and v > 0:
            values.append(v)
    return (min(values), max(values)) if values else None
