"""Dask: a LocalCluster of two single-threaded worker processes gives a solve and a render
the bits of a one-device run in this process; a worker killed while it runs a task has
that task run again elsewhere, nothing lost or counted twice; `--scheduler local:1` from
the command line."""
import json
import os
import signal
import time

import numpy as np
import pytest

pytest.importorskip("distributed")

from tests.helpers import invoke, make_config        # noqa: E402
from fpi_cl.distributed import DaskPool              # noqa: E402
from fpi_cl.distributed import render as pool_render, solve as pool_solve   # noqa: E402
from fpi_cl.errors import UserError                  # noqa: E402
from fpi_cl.render.renderer import Renderer, prepare_scene   # noqa: E402
from fpi_cl.solvers.registry import solve            # noqa: E402

pytestmark = pytest.mark.opencl

TIMINGS = ("seconds", "paths_per_second", "provenance")   # and where the run happened
SWEEP = dict(segments=6, paths=4000, seed=7, sweep=dict(arclength=[11, 12.5, 14, 17],
                                                      receiver_angle_deg=[0, 60, 150]))


def numbers(results):
    return [{k: v for k, v in r.to_dict().items() if k not in TIMINGS} for r in results]


@pytest.fixture(scope="module")
def cluster():
    pool = DaskPool("local:2")
    yield pool
    pool.close()


def test_solve_on_two_workers_has_one_devices_bits(device, cluster):
    cfg = make_config(**SWEEP)
    assert numbers(pool_solve(cfg, cluster)) == numbers(solve(cfg, device=device))
    assert cluster.device_labels == [device.label]
    assert cluster.label.endswith(device.label)


def test_api_solve_on_a_running_scheduler(device, cluster):
    """fpi_cl.solve(scheduler=ADDRESS) reaches an existing cluster (here the fixture's, by
    its tcp address) and gives one device's numbers, the split in its provenance."""
    import fpi_cl
    cfg = make_config(**SWEEP)
    address = cluster.client.scheduler.address
    results = fpi_cl.solve(cfg, scheduler=address)
    assert numbers(results) == numbers(solve(cfg, device=device))
    split = results.provenance["split"]
    assert split["scheduler"] == address and split["workers"] == 2
    assert split["devices"] == [device.label]


def test_render_on_two_workers_has_one_devices_bits(device, cluster):
    scene = prepare_scene("configs/render/demo.yaml", 64, 2, ["receiver.pixels=[8,6]", "segments=6"])
    one = Renderer(scene.config, device, media=scene.media).run()
    two = pool_render(scene, cluster)
    assert np.array_equal(two.records, one.records) and two.extra == one.extra


def test_a_killed_worker_loses_and_doubles_nothing(device, cluster):
    """SIGKILL the worker process that is running a task once the first result is in: the
    scheduler runs its tasks again on the other worker (or the restarted one)."""
    cfg = make_config(**{**SWEEP, "paths": 60000, "seed": 8})
    want = numbers(solve(cfg, device=device))
    client = cluster.client
    pids = client.run(os.getpid)
    killed, retried = [], []

    def progress(n):
        if killed:      # the scheduler marks the lost worker's tasks as suspicious, to rerun
            retried.append(client.run_on_scheduler(_suspicious_tasks))
            return
        busy = [w for w, tasks in client.processing().items() if tasks]
        if busy:
            os.kill(pids[busy[0]], signal.SIGKILL)
            killed.append(pids[busy[0]])
    got = pool_solve(cfg, cluster, progress)
    assert killed, "no worker was busy to kill"
    assert retried and max(retried) >= 1, "no task was run again"
    assert numbers(got) == want
    assert sum(r.paths for r in got) == sum(w["paths"] for w in want)
    deadline = time.time() + 30     # the nanny restarts the worker for the next test
    while len(client.scheduler_info()["workers"]) < 2 and time.time() < deadline:
        time.sleep(0.2)


def _suspicious_tasks(dask_scheduler=None) -> int:
    return sum(1 for ts in dask_scheduler.tasks.values() if ts.suspicious)


def test_scheduler_refusals():
    with pytest.raises(UserError, match="worker count"):
        DaskPool("local:0")
    for address, message in [("foo", "cannot reach a Dask scheduler at 'foo'"),
                             ("/no/such/scheduler.json", "no scheduler file"), (" ", "empty")]:
        result = invoke("solve", "configs/solve/single.yaml", "--scheduler", address)
        assert result.exit_code == 2 and message in result.stderr, result.stderr
        assert len(result.stderr.strip().splitlines()) == 1
    result = invoke("solve", "configs/solve/single.yaml", "--scheduler", "local:1", "--device", "0,0")
    assert result.exit_code == 2 and "with --scheduler give one device" in result.stderr


def test_cli_scheduler_local(tmp_path):
    cfg = tmp_path / "sweep.yaml"
    cfg.write_text(json.dumps(make_config(**SWEEP).model_dump(exclude_none=True)))
    a = invoke("solve", cfg, "--format", "json")
    b = invoke("solve", cfg, "--format", "json", "--scheduler", "local:1")
    assert a.exit_code == 0 and b.exit_code == 0, (a.stderr, b.stderr)
    strip = lambda rows: [{k: v for k, v in r.items() if k not in TIMINGS} for r in rows]  # noqa: E731
    assert strip(json.loads(b.stdout)) == strip(json.loads(a.stdout))
