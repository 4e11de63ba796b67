"""Solves and renders split into tasks over a pool (several devices, or a Dask cluster),
merged in the canonical order.

Why the bits do not change: a solve's boundary conditions are independent (a solver's
result for one depends on the config, the seed and that condition only), and a render's
pixels are independent rows of its reduction whose passes fold in pass order
(docs/method.md §4). A task is a condition (for the generation solver with few conditions,
an aligned block of a condition's paths: a subtree of its canonical tree), or one pass of
a tile of pixels; the driver puts each result in its place whatever order they arrive in,
keeps the first copy of a result that arrives twice, and merges blocks in path order and
passes in pass order, as the one-device loops do.

Ctrl-C cancels the tasks not yet finished and keeps what has: the finished conditions
(Interrupted), or the render's passes that every tile has finished.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from fpi_cl.errors import Interrupted, UserError
from fpi_cl.distributed import tasks
from fpi_cl.model import records as logsum


def _collect(pool, futures: dict, on_result) -> None:
    """Feed each finished future's value to on_result(key, value), in the order they
    finish; on any exception (Ctrl-C included) cancel the rest, then re-raise."""
    try:
        for fut in pool.as_completed(futures):
            try:
                value = fut.result()
            except pool.lost as err:        # the scheduler gave up on a task after retries
                raise UserError(f"--scheduler: a task was lost with its workers ({err}); "
                                "nothing was written") from None
            on_result(futures[fut], value)
    except BaseException:
        pool.cancel(futures)
        # Tasks that finished while we were stopping still count.
        for fut, key in futures.items():
            try:
                if fut.done() and not fut.cancelled():
                    on_result(key, fut.result(timeout=0))
            except BaseException:     # noqa: BLE001 (a failed or lost task: not a result)
                pass
        raise


# A condition's paths are split only into blocks of at least this many work-items: the
# largest work group a config may ask for (MAX_WORK_GROUP), so a block is whole groups.
MIN_BLOCK_ITEMS = 1 << 12
TASKS_PER_WORKER = 4


def path_blocks(config, feasible: int, workers: int) -> Optional[int]:
    """Work-items per block of a condition's paths (a power of two), or None to keep each
    condition one task: blocks only for the generation solver, and only when there are
    fewer conditions than TASKS_PER_WORKER a worker."""
    from fpi_cl.model.records import CHUNK
    if config.solver != "generation" or not feasible or feasible >= TASKS_PER_WORKER * workers:
        return None
    row = logsum.pow2_at_least(-(-config.paths // CHUNK))
    want = logsum.pow2_at_least(-(-TASKS_PER_WORKER * workers // feasible))
    block = max(MIN_BLOCK_ITEMS, row // want)
    return block if block < row else None


def solve(config, pool, progress: Optional[Callable[[int], None]] = None) -> list:
    """The results of `config` (a SolveConfig, a dict or a YAML path) for every boundary
    condition: the same list as fpi_cl.solvers.registry.solve on one device of the pool's
    kind. A task is a condition, or (generation solver, few conditions) an aligned block of
    a condition's paths whose records merge in path order. Raises Interrupted on Ctrl-C
    with the finished conditions' results (in condition order)."""
    from fpi_cl.model.geometry import boundary_conditions
    from fpi_cl.model.records import CHUNK
    from fpi_cl.model.weights import check_weight_range, weight_setup
    from fpi_cl.solvers.generation import generation_result
    from fpi_cl.solvers.registry import as_config
    from fpi_cl.solvers.result import ProgressHook, SolveResults, infeasible_result
    cfg = as_config(config)
    bcs = boundary_conditions(cfg)
    check_weight_range(cfg, bcs)
    progress = ProgressHook(progress, len(bcs) * cfg.paths,
                            f"solving {len(bcs)} condition{'s' * (len(bcs) != 1)}")
    live = pool.progress(progress)
    spec = getattr(pool, "device_spec", None)
    block = path_blocks(cfg, sum(bc.feasible for bc in bcs), pool.workers)
    results, labels, futures = {}, set(), {}
    blocks = {}          # condition -> {block: (record, seconds)}
    n_blocks = -(-(-(-cfg.paths // CHUNK)) // block) if block else 1
    for i, bc in enumerate(bcs):
        if block is None:
            futures[pool.submit(tasks.solve_task, cfg, i, spec, live, priority=-i)] = (i, None)
        elif not bc.feasible:
            results[i] = infeasible_result(bc)
            if progress:
                progress(cfg.paths)
        else:
            blocks[i] = {}
            for b in range(n_blocks):
                futures[pool.submit(tasks.solve_block_task, cfg, i, block, b, spec, live,
                                    priority=-(i * n_blocks + b))] = (i, b)

    def on_result(key, value):
        i, b = key
        if i in results or (b is not None and b in blocks[i]):
            return          # a copy of a result already in (a task run twice)
        labels.add(value[-1])
        if b is None:
            results[i] = value[1]
            if live is None and progress:
                progress(cfg.paths)
            return
        blocks[i][b] = (value[2], value[3])
        if live is None and progress:
            progress(min(cfg.paths - b * block * CHUNK, block * CHUNK))
        if len(blocks[i]) == n_blocks:      # the condition's blocks, merged in path order
            stream = logsum.PairwiseStream()
            for k in range(n_blocks):
                stream.push(blocks[i][k][0], block.bit_length() - 1)
            seconds = sum(sec for _, sec in blocks[i].values())
            results[i] = generation_result(cfg, bcs[i], weight_setup(cfg, bcs[i]), stream.total(),
                                           cfg.paths, seconds)
    try:
        _collect(pool, futures, on_result)
    except KeyboardInterrupt:
        done = [results[i] for i in sorted(results)]
        # A SolveResults holds a prefix of the grid; finished conditions with gaps between
        # them come back as a plain list, in condition order.
        prefix = sorted(results) == list(range(len(results)))
        raise Interrupted(SolveResults.for_config(cfg, done) if prefix else done) from None
    finally:
        progress.close()
    _note_devices(pool, labels)
    return SolveResults.for_config(cfg, [results[i] for i in range(len(bcs))])


def _note_devices(pool, labels) -> None:
    """Record the devices the tasks ran on; warn when they differ in kind, as the numbers
    are then those of a mixture (each condition or tile has the bits of its device)."""
    pool.device_labels = sorted(labels)
    if len(pool.device_labels) > 1:
        import warnings
        warnings.warn("the workers ran on different kinds of device ("
                      + "; ".join(pool.device_labels) + "): the numbers are not those of one "
                      "device kind's run", RuntimeWarning, stacklevel=3)


def solve_function(device):
    """registry.solve's signature for a device or a pool: what a study that runs many
    solves calls, so that `--device all` or `--scheduler` reach it unchanged."""
    if getattr(device, "submit", None) is None:
        from fpi_cl.solvers.registry import solve as one_device
        return one_device
    return lambda config, device, progress=None, **_: solve(config, device, progress)


def tiles(n_pixels: int, workers: int) -> list[tuple[int, int]]:
    """(first pixel, count) of a render's tiles: powers of two of pixels (so no launch runs
    past its tile), about four per worker so that a slow one does not hold up a pass."""
    size = logsum.pow2_at_most(max(1, n_pixels // max(1, 4 * workers)))
    return [(p, min(size, n_pixels - p)) for p in range(0, n_pixels, size)]


def render(scene, pool, progress: Optional[Callable[[int], None]] = None,
           time_limit: Optional[float] = None):
    """Render a PreparedScene over the pool, pass by pass and tile by tile: the RenderResult
    of Renderer.run on one device of the pool's kind, bit for bit. Ctrl-C or the time limit
    (checked as each pass completes) keeps the passes every tile has finished (`interrupted`
    as in Renderer.run); Ctrl-C before the first pass is complete raises KeyboardInterrupt."""
    from fpi_cl.config.scene import ImagePlane
    from fpi_cl.model.records import CHUNK
    from fpi_cl.render.renderer import PixelEstimates, RenderResult, pass_plan
    cfg = scene.config
    base = str(Path(scene.source).resolve().parent) if scene.source else "."
    plane = ImagePlane(cfg.receiver)
    n_pix, spp = plane.n_pixels, cfg.paths_per_pixel
    per_pass, passes = pass_plan(spp)
    parts = tiles(n_pix, pool.workers)
    from fpi_cl.solvers.result import ProgressHook
    progress = ProgressHook(progress, n_pix * spp, f"rendering {cfg.output.name}")
    live = pool.progress(progress)
    spec = getattr(pool, "device_spec", None)
    media = scene.media if pool.in_process else None
    futures = {}
    for k in range(passes):       # pass-major: the first passes finish first
        for t, (first, count) in enumerate(parts):
            futures[pool.submit(tasks.render_task, cfg, base, k, first, count, spec, media, live,
                                priority=-(k * len(parts) + t))] = (k, t)
    got = [dict() for _ in range(passes)]
    info = {"kernel": 0.0, "setup": 0.0, "build": 0.0, "weights": None, "devices": set()}
    start = time.perf_counter()
    state = {"complete": 0, "stop": None}

    class _Stop(Exception):
        pass

    def on_result(key, value):
        k, t = key
        if t in got[k]:
            return
        got[k][t] = value["records"]
        info["kernel"] += value["kernel"]
        info["setup"] = max(info["setup"], value["setup"])
        info["build"] = max(info["build"], value["build"])
        info["weights"] = info["weights"] or value["weights"]
        info["devices"].add(value["device"])
        if live is None and progress:
            first, count = parts[t]
            progress(count * min(spp - k * per_pass * CHUNK, per_pass * CHUNK))
        while state["complete"] < passes and len(got[state["complete"]]) == len(parts):
            state["complete"] += 1
        done = state["complete"]
        if (state["stop"] is None and time_limit is not None and 0 < done < passes
                and (time.perf_counter() - start) * (done + 1) / done > time_limit):
            state["stop"] = "time limit"
            raise _Stop()
    interrupted = None
    try:
        _collect(pool, futures, on_result)
    except _Stop:
        interrupted = state["stop"]
    except KeyboardInterrupt:
        if not state["complete"]:
            raise
        interrupted = "ctrl-c"
    finally:
        progress.close()
    done = state["complete"]
    folded = logsum.PairwiseStream()
    for k in range(done):
        folded.push(np.concatenate([got[k][t] for t in range(len(parts))]), 0)
    recs = folded.total()
    seconds = {"setup": info["setup"], "build": info["build"],
               "render": time.perf_counter() - start, "kernel": info["kernel"]}
    est = PixelEstimates.from_records(recs, (plane.rows, plane.columns))
    extra = {"passes": {"done": done, "planned": passes,
                        "paths_per_pixel_done": min(spp, done * per_pass * CHUNK)},
             "interrupted": interrupted}
    _note_devices(pool, info["devices"])
    return RenderResult(cfg, recs, est, pool.label, seconds, dict(info["weights"] or {}), extra)


def render_scene(scene, pool, out_dir, progress=None, time_limit=None):
    """fpi_cl.render.renderer.render_scene over a pool: render, then write the image set."""
    from fpi_cl.io.images import write_render
    from fpi_cl.io.provenance import RunClock, provenance
    from fpi_cl.render.renderer import summary_line
    clock = RunClock()
    result = render(scene, pool, progress, time_limit)
    t0 = time.perf_counter()
    files = write_render(out_dir, scene.config.output.name, result.log10, result.rel_stderr,
                         result.sidecar(scene.source),
                         provenance(scene.config, pool, clock, scene.source, **pool.provenance_extra))
    result.seconds["write"] = time.perf_counter() - t0
    return files, summary_line(result), result
