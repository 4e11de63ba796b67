"""What a solver returns for one boundary condition (one row of `fpi-cl solve`'s output)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

from fpi_cl.model.geometry import BoundaryCondition


@dataclass
class Result:
    arclength: float
    receiver_angle_deg: Optional[float]
    value: str
    log10: Optional[float]
    rel_stderr: Optional[float]
    ess: float
    paths: int
    valid_fraction: float
    feasible: bool
    seconds: float
    warning: Optional[str] = None
    paths_per_second: Optional[float] = None
    extra: dict = field(default_factory=dict)

    def to_dict(self, swept_angle: Optional[bool] = None) -> dict:
        d = {"arclength": self.arclength}
        if swept_angle or (swept_angle is None and self.receiver_angle_deg is not None):
            d["receiver_angle_deg"] = self.receiver_angle_deg
        d.update(value=self.value, log10=self.log10, rel_stderr=self.rel_stderr, ess=self.ess,
                 paths=self.paths, valid_fraction=self.valid_fraction, feasible=self.feasible,
                 seconds=self.seconds)
        if self.warning:
            d["warning"] = self.warning
        d["paths_per_second"] = self.paths_per_second
        d.update(self.extra)
        return d



def infeasible_result(bc: BoundaryCondition) -> Result:
    return Result(bc.arclength, bc.receiver_angle_deg, "0", None, None, 0.0, 0, 0.0, False, 0.0)


def skip_infeasible(bc: BoundaryCondition, paths: int, progress=None) -> Optional[Result]:
    """The result of a condition no path meets (counted as done), else None: every
    solver's run() starts with it."""
    if bc.feasible:
        return None
    if progress:
        progress(paths)
    return infeasible_result(bc)
