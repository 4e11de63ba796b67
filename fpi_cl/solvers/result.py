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


# --- the Python API's views: arrays on the sweep grid, progress --------------------------

def split_log10(log10) -> tuple:
    """(mantissa, exponent) with value = mantissa · 10^exponent and 1 <= mantissa < 10:
    values run past float64 (1e+318 at M = 258), their logs do not. A value of 0
    (log10 = -inf) is 0 · 10^0; NaN (no result) gives a NaN mantissa and exponent 0."""
    import numpy as np
    lg = np.asarray(log10, dtype=np.float64)
    finite = np.isfinite(lg)
    exponent = np.floor(np.where(finite, lg, 0.0))
    with np.errstate(over="ignore", invalid="ignore"):
        mantissa = np.where(finite, np.power(10.0, np.where(finite, lg, 0.0) - exponent),
                            np.where(np.isnan(lg), np.nan, 0.0))
    carry = mantissa >= 10.0           # 10^frac rounded up to 10
    mantissa = np.where(carry, mantissa / 10.0, mantissa)
    exponent = (exponent + carry).astype(np.int64)
    return mantissa, exponent


class SolveResults(list):
    """What `fpi_cl.solve` returns: the list of Result it always was (iterate, index,
    len, compare with a list), plus arrays on the sweep grid.

    Grid: axis 0 is the sweep's arclengths, axis 1 its receiver angles (a single 0.0
    when the config sweeps none: the receiver's own direction, rotated by nothing), in the
    order of the config; result i is cell (i // angles, i % angles), the order
    `boundary_conditions` gives. Cells without a result (a solve interrupted part way)
    are NaN (mantissa, log10, rel_stderr, ess, valid_fraction), 0 (exponent, paths) and
    False (feasible, finished)."""

    def __init__(self, results=(), arclength=None, receiver_angle_deg=None, config=None):
        super().__init__(results)
        if arclength is None:      # a plain list: the grid from the results themselves
            arclength = list(dict.fromkeys(r.arclength for r in self))
            receiver_angle_deg = [a for a in dict.fromkeys(r.receiver_angle_deg for r in self)
                                  if a is not None] or None
        self.arclength_grid = [float(s) for s in arclength]
        self.swept_angle = bool(receiver_angle_deg)
        self.angle_grid = [float(a) for a in receiver_angle_deg] if receiver_angle_deg else [0.0]
        self.config = config
        self.provenance = None   # fpi_cl.solve sets it: the run's record (fpi_cl/io/provenance.py)

    @classmethod
    def for_config(cls, cfg, results=()) -> "SolveResults":
        sweep = cfg.sweep
        lengths = sweep.arclength if sweep and sweep.arclength else [cfg.arclength]
        angles = sweep.receiver_angle_deg if sweep and sweep.receiver_angle_deg else None
        return cls(results, lengths, angles, cfg)

    # --- the grid ----------------------------------------------------------------------

    @property
    def shape(self) -> tuple:
        return (len(self.arclength_grid), len(self.angle_grid))

    @property
    def arclength(self):
        """The grid's arclengths (axis 0)."""
        import numpy as np
        return np.array(self.arclength_grid, dtype=np.float64)

    @property
    def receiver_angle_deg(self):
        """The grid's receiver angles in degrees (axis 1)."""
        import numpy as np
        return np.array(self.angle_grid, dtype=np.float64)

    def _grid(self, get, dtype, missing):
        import numpy as np
        rows, cols = self.shape
        if len(self) > rows * cols:
            raise ValueError(f"{len(self)} results do not fit the {rows} x {cols} sweep grid")
        out = np.full(rows * cols, missing, dtype=dtype)
        for i, r in enumerate(self):
            angle = 0.0 if r.receiver_angle_deg is None else r.receiver_angle_deg
            if (r.arclength, angle) != (self.arclength_grid[i // cols], self.angle_grid[i % cols]):
                raise ValueError(f"result {i} (arclength {r.arclength}, angle {r.receiver_angle_deg}) "
                                 f"is not at cell {divmod(i, cols)} of the sweep grid")
            out[i] = get(r)
        return out.reshape(rows, cols)

    @property
    def finished(self):
        """True where the grid has a result."""
        return self._grid(lambda r: True, bool, False)

    @property
    def log10(self):
        """log10 of the value; -inf where it is 0."""
        import numpy as np
        return self._grid(lambda r: -np.inf if r.log10 is None else r.log10, np.float64, np.nan)

    @property
    def mantissa(self):
        """value = mantissa · 10^exponent, 1 <= mantissa < 10 (0 where the value is 0):
        the `value` strings, at the precision of log10 instead of 5 digits."""
        return split_log10(self.log10)[0]

    @property
    def exponent(self):
        return split_log10(self.log10)[1]

    @property
    def rel_stderr(self):
        """Relative standard error; NaN where it is undefined (value 0)."""
        import numpy as np
        return self._grid(lambda r: np.nan if r.rel_stderr is None else r.rel_stderr, np.float64, np.nan)

    @property
    def ess(self):
        import numpy as np
        return self._grid(lambda r: r.ess, np.float64, np.nan)

    @property
    def valid_fraction(self):
        import numpy as np
        return self._grid(lambda r: r.valid_fraction, np.float64, np.nan)

    @property
    def paths(self):
        import numpy as np
        return self._grid(lambda r: r.paths, np.int64, 0)

    @property
    def feasible(self):
        return self._grid(lambda r: r.feasible, bool, False)

    def arrays(self) -> dict:
        """Every grid array by name (what to_xarray holds)."""
        mantissa, exponent = split_log10(self.log10)
        return {"mantissa": mantissa, "exponent": exponent, "log10": self.log10,
                "rel_stderr": self.rel_stderr, "ess": self.ess,
                "valid_fraction": self.valid_fraction, "paths": self.paths,
                "feasible": self.feasible, "finished": self.finished}

    def to_xarray(self):
        """An xarray Dataset of arrays() with coordinates arclength and
        receiver_angle_deg (needs the optional xarray: pip install 'fpi-cl[xarray]')."""
        try:
            import xarray as xr
        except ImportError:
            raise ImportError("SolveResults.to_xarray needs xarray, an optional extra: "
                              "pip install 'fpi-cl[xarray]' (or pip install xarray)") from None
        import json
        dims = ("arclength", "receiver_angle_deg")
        attrs = {"swept_angle": int(self.swept_angle),
                 "value": "mantissa * 10**exponent (values run past float64)"}
        if self.config is not None:
            from fpi_cl import __version__
            attrs.update(fpi_cl_version=__version__, solver=self.config.solver,
                         weight=self.config.weight, segments=self.config.segments,
                         paths=self.config.paths, seed=self.config.seed,
                         config=json.dumps(self.config.model_dump(mode="json")))
        return xr.Dataset({k: (dims, v) for k, v in self.arrays().items()},
                          coords={"arclength": ("arclength", self.arclength),
                                  "receiver_angle_deg": ("receiver_angle_deg", self.receiver_angle_deg)},
                          attrs=attrs)


def two_argument(fn) -> bool:
    """Whether a progress callable takes (done, total); one that takes a single argument
    is the runs' own hook, called with each increment of paths (the CLI's bars)."""
    import inspect
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):      # a builtin without a signature (print): assume so
        return True
    try:
        sig.bind(0, 0)
    except TypeError:
        return False
    return True


class ProgressHook:
    """The runs' progress hook (called with each increment of paths or samples) turned
    into what a caller of the Python API asks for with `progress=`: True, a tqdm.auto
    bar (a widget in a notebook, text in a terminal); False or None, nothing; a callable,
    called as callable(done, total) after every launch. A one-argument callable is taken
    as the hook itself and gets the increments, as the CLI's progress does."""

    def __init__(self, progress, total: int, label: str):
        self.total, self.done, self.label = int(total), 0, label
        self._bar = self._callback = self._hook = None
        if progress is True:
            try:
                from tqdm.auto import tqdm
            except ImportError:
                from fpi_cl.errors import UserError
                raise UserError("progress=True needs tqdm, an optional extra: pip install "
                                "'fpi-cl[progress]' (or pip install tqdm), or pass a "
                                "callable(done, total)") from None
            self._bar = tqdm(total=self.total, desc=label, unit="path", unit_scale=True)
        elif progress is None or progress is False:
            pass
        elif callable(progress):
            if two_argument(progress):
                self._callback = progress
            else:
                self._hook = progress
        else:
            from fpi_cl.errors import UserError
            raise UserError(f"progress: must be True, False, None or a callable(done, total) "
                            f"(got {type(progress).__name__})")

    def __bool__(self) -> bool:        # the solvers skip the bookkeeping when nobody listens
        return any(x is not None for x in (self._bar, self._callback, self._hook))

    def __call__(self, n: int) -> None:
        self.done += n
        if self._bar is not None:
            self._bar.update(n)
        elif self._callback is not None:
            self._callback(self.done, self.total)
        elif self._hook is not None:
            self._hook(n)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
