"""Runs split over several OpenCL devices of one process (`--device all`, `--device 0,2`)
or the workers of a Dask cluster (`--scheduler ADDRESS`, `--scheduler local:N`), with the
bits of a single-device run on the same kind of device (docs/cluster.md)."""
from fpi_cl.distributed.pool import DaskPool, DevicePool, open_pool
from fpi_cl.distributed.run import render, render_scene, solve, solve_function

__all__ = ["DaskPool", "DevicePool", "open_pool", "render", "render_scene", "solve", "solve_function"]
