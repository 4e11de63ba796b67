"""The tasks of split runs, as they run on a device thread or a Dask worker.

A task is a pure function of its arguments on one kind of device: a boundary condition's
result (every solver's run(bc, paths, seed) depends on nothing else), or one pass of a
tile of pixels (rows of the render's reduction). Built solvers and renderers are kept per
device and config, so a worker builds its kernels once per run, not once per task.
"""
from __future__ import annotations

import threading
import time
from collections import OrderedDict
from pathlib import Path
from typing import Optional

_thread = threading.local()      # a DevicePool thread's own device
_process_devices: dict = {}      # a Dask worker's devices, by --device spec
_cache: "OrderedDict[tuple, object]" = OrderedDict()
_cache_lock = threading.Lock()
CACHE_ENTRIES = 4                # solvers and renderers kept per process


def bind_thread_device(device) -> None:
    _thread.device = device


def worker_device(spec: Optional[str] = None):
    """This thread's device (DevicePool), else this process's device for `spec`."""
    dev = getattr(_thread, "device", None)
    if dev is not None:
        return dev
    with _cache_lock:
        dev = _process_devices.get(spec)
        if dev is None:
            from fpi_cl.device.opencl import open_device
            dev = _process_devices[spec] = open_device(spec)
    return dev


def _cached(device, kind: str, key: str, build):
    k = (id(device), threading.get_ident(), kind, key)
    with _cache_lock:
        hit = _cache.get(k)
        if hit is not None:
            _cache.move_to_end(k)
            return hit
    value = build()
    with _cache_lock:
        _cache[k] = value
        while len(_cache) > CACHE_ENTRIES:
            _cache.popitem(last=False)
    return value


def solve_task(config, index: int, device_spec: Optional[str] = None, progress=None):
    """(index, Result, device label) of boundary condition `index` of a SolveConfig."""
    from fpi_cl.model.geometry import boundary_conditions
    from fpi_cl.solvers.registry import solver_class
    dev = worker_device(device_spec)

    def build():
        return solver_class(config.solver)(config, dev), boundary_conditions(config)
    solver, bcs = _cached(dev, "solve", config.model_dump_json(), build)
    return index, solver.run(bcs[index], config.paths, config.seed, progress), dev.label


def solve_block_task(config, index: int, block_items: int, block: int,
                     device_spec: Optional[str] = None, progress=None):
    """(index, block, record, seconds, device label): the generation solver's record of
    block `block` of condition `index` (GenerationSolver.reduce)."""
    from fpi_cl.model.geometry import boundary_conditions
    from fpi_cl.model.weights import weight_setup
    from fpi_cl.solvers.generation import GenerationSolver
    dev = worker_device(device_spec)

    def build():
        return GenerationSolver(config, dev), boundary_conditions(config), {}
    solver, bcs, setups = _cached(dev, "solve-block", config.model_dump_json(), build)
    ws = setups.get(index)
    if ws is None:
        ws = setups[index] = weight_setup(config, bcs[index])
    run = solver.reduce(bcs[index], ws, config.paths, config.seed, block_items, block, progress)
    return index, block, run.records[0], run.seconds, dev.label


def render_task(config, base_dir: str, k: int, first_pixel: int, count: int,
                device_spec: Optional[str] = None, media=None, progress=None) -> dict:
    """Pass k of pixels first_pixel.. first_pixel+count-1 of a RenderConfig: their records
    and what the driver reports about the renderer (weights, timings, device)."""
    from fpi_cl.render.renderer import Renderer
    dev = worker_device(device_spec)
    built = []

    def build():
        built.append(True)
        return Renderer(config, dev, Path(base_dir), media=media)
    renderer = _cached(dev, "render", f"{base_dir}\n{config.model_dump_json()}", build)
    t0 = time.perf_counter()
    run = renderer.tile_pass(k, first_pixel, count, progress)
    return {"k": k, "first": first_pixel, "records": run.records, "kernel": run.kernel_seconds,
            "seconds": time.perf_counter() - t0, "weights": dict(renderer.weights),
            "setup": renderer.setup_seconds if built else 0.0,
            "build": renderer.build_seconds if built else 0.0, "device": dev.label}
