"""Scaling of a Dask LocalCluster: an M = 66 solve sweep (configs/solve/validation_m66.yaml,
50 conditions) on 1 and on 2 single-threaded worker processes, each worker's PoCL held to
one compute unit, so that two workers have two cores' worth and one has one. Reports the
wall time of each run (after a warm-up run that builds the kernels on every worker), the
speed-up, the CPU time the workers got (cores_used = worker CPU seconds per wall second:
on a machine shared with other programs, the speed-up follows it), and whether the JSON
values (every key but the timings) are identical.

    python -m fpi_cl.studies.cluster_bench [--paths N] [--workers 1,2] [--config FILE]
    python -m fpi_cl.studies.cluster_bench --idle SECONDS

--idle measures what an idle 2-worker LocalCluster itself costs (CPU seconds of all its
processes per wall second, psutil), with Dask's defaults and with the settings
`--scheduler local:N` uses (pool.LOCAL_CLUSTER_CONFIG).

PoCL 3 reads POCL_MAX_PTHREAD_COUNT (its pthread driver's thread count); PoCL >= 4 reads
POCL_CPU_MAX_CU_NUM: both are set to 1 for the workers. The load average before and after
is printed, since other programs on the machine change the numbers.
"""
from __future__ import annotations

import argparse
import json
import os
import time

TIMINGS = ("seconds", "paths_per_second")
ONE_UNIT = {"POCL_MAX_PTHREAD_COUNT": "1", "POCL_CPU_MAX_CU_NUM": "1"}


def _values(results) -> list:
    return [{k: v for k, v in r.to_dict().items() if k not in TIMINGS} for r in results]


def run(config: str, paths: int, workers: list[int], warmup_paths: int = 256) -> dict:
    from fpi_cl.config.solve import load_solve_config, parse_solve_config
    from fpi_cl.distributed import DaskPool, solve
    os.environ.update(ONE_UNIT)          # the workers inherit it (spawned after this)
    base = load_solve_config(config)
    cfg = parse_solve_config({**base.model_dump(exclude_none=True), "paths": paths})
    warm = parse_solve_config({**base.model_dump(exclude_none=True), "paths": warmup_paths})
    rows, values = [], {}
    for n in workers:
        pool = DaskPool(f"local:{n}")
        try:
            units = set(pool.client.run(_compute_units).values())
            # Every worker builds the kernels first: client.run reaches each one (a warm-up
            # solve could leave a worker idle, and it would build inside the timed run).
            pool.client.run(_warm_up, warm)
            cpu0 = pool.client.run(_cpu_seconds)
            t0 = time.perf_counter()
            results = solve(cfg, pool)
            seconds = time.perf_counter() - t0
            cpu1 = pool.client.run(_cpu_seconds)
        finally:
            pool.close()
        values[n] = _values(results)
        cpu = sum(cpu1[w] - cpu0[w] for w in cpu1 if w in cpu0)
        # CPU seconds the workers got per wall second: what the machine gave them (other
        # programs take the rest); the speed-up can be at most about this ratio.
        rows.append({"workers": n, "seconds": seconds, "worker_cpu_seconds": cpu,
                     "cores_used": cpu / seconds, "compute_units_per_worker": sorted(units),
                     "device": pool.device_labels})
    first = workers[0]
    for row in rows:
        row["speedup"] = rows[0]["seconds"] / row["seconds"]
        row["identical_values"] = values[row["workers"]] == values[first]
    return {"config": config, "paths_per_condition": paths, "conditions": len(values[first]),
            "runs": rows}


def _warm_up(config) -> None:
    from fpi_cl.distributed.tasks import solve_task
    from fpi_cl.model.geometry import boundary_conditions
    first = next(i for i, bc in enumerate(boundary_conditions(config)) if bc.feasible)
    solve_task(config, first)


def _cpu_seconds() -> float:
    t = os.times()
    return t.user + t.system


def _compute_units() -> int:
    from fpi_cl.distributed.tasks import worker_device
    return int(worker_device(None).device.max_compute_units)


def idle_cost(settings: dict, seconds: float, workers: int = 2) -> float:
    """Cores an idle LocalCluster of `workers` takes under the Dask `settings`."""
    import logging
    import dask
    import distributed
    import psutil
    with dask.config.set(settings):
        cluster = distributed.LocalCluster(n_workers=workers, threads_per_worker=1,
                                           processes=True, dashboard_address=":0",
                                           silence_logs=logging.ERROR)
        client = distributed.Client(cluster)
    try:
        time.sleep(3.0)             # past the start-up
        procs = [psutil.Process()] + psutil.Process().children(recursive=True)
        t0 = {p.pid: sum(p.cpu_times()[:2]) for p in procs}
        time.sleep(seconds)
        t1 = {p.pid: sum(p.cpu_times()[:2]) for p in procs}
    finally:
        client.close()
        cluster.close()
    return sum(t1[p] - t0[p] for p in t0) / seconds


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", default="configs/solve/validation_m66.yaml")
    p.add_argument("--paths", type=int, default=1 << 16, help="paths per condition")
    p.add_argument("--workers", default="1,2", help="worker counts, e.g. 1,2")
    p.add_argument("--out", help="also write the result as JSON to this file")
    p.add_argument("--idle", type=float, metavar="SECONDS",
                   help="measure an idle cluster's own CPU cost instead")
    args = p.parse_args(argv)
    if args.idle:
        from fpi_cl.distributed.pool import LOCAL_CLUSTER_CONFIG
        print(json.dumps({"idle_cores_dask_defaults": idle_cost({}, args.idle),
                          "idle_cores_local_cluster_config": idle_cost(LOCAL_CLUSTER_CONFIG, args.idle)},
                         indent=2))
        return
    load = os.getloadavg()
    out = run(args.config, args.paths, [int(w) for w in args.workers.split(",")])
    out["load_average_before"], out["load_average_after"] = load, os.getloadavg()
    text = json.dumps(out, indent=2)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
