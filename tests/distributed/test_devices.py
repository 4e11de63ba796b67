"""Several OpenCL devices in one process: `--device 0,0` opens PoCL's CPU device twice (two
contexts and queues, one thread each), which is what two devices of one kind look like to
the split; the numbers must be a one-device run's, bit for bit."""
import json

import numpy as np
import pytest

from tests.helpers import invoke, make_config
from fpi_cl.device.opencl import is_device_list, open_device, open_devices, select_devices
from fpi_cl.distributed import DevicePool, open_pool
from fpi_cl.distributed import render as pool_render, solve as pool_solve
from fpi_cl.distributed.run import tiles
from fpi_cl.errors import Interrupted, UserError
from fpi_cl.model import records as logsum
from fpi_cl.render.renderer import Renderer, prepare_scene
from fpi_cl.solvers.registry import solve

pytestmark = pytest.mark.opencl

TIMINGS = ("seconds", "paths_per_second", "provenance")   # and where the run happened
SWEEP = dict(segments=6, paths=3000, seed=5, sweep=dict(arclength=[11, 12.5, 14, 17],
                                                      receiver_angle_deg=[0, 60, 150]))


def numbers(results):
    return [{k: v for k, v in r.to_dict().items() if k not in TIMINGS} for r in results]


@pytest.fixture(scope="module")
def pool():
    p = open_pool("0,0")
    yield p
    p.close()


def small_scene(pixels=(10, 7), spp=100, **keys):
    settings = [f"receiver.pixels=[{pixels[0]},{pixels[1]}]", "segments=6"]
    settings += [f"{k}={v}" for k, v in keys.items()]
    return prepare_scene("configs/render/demo.yaml", spp, 3, settings)


def test_device_lists():
    assert not is_device_list(None) and not is_device_list("0") and not is_device_list("pthread")
    assert is_device_list("all") and is_device_list("0,0")
    assert len(select_devices("0,0")) == 2
    assert select_devices("all")[0] == select_devices(None)[0]
    with pytest.raises(UserError, match="empty item"):
        select_devices("0,")
    with pytest.raises(UserError, match="names several devices"):
        open_device("0,0")
    with pytest.raises(UserError, match="no device 99"):
        select_devices("0,99")


def test_a_list_may_not_mix_kinds(monkeypatch):
    from fpi_cl.device import opencl
    real = opencl.device_label
    labels = iter(["A (x)", "B (y)"])
    monkeypatch.setattr(opencl, "device_label", lambda d: next(labels, real(d)))
    with pytest.raises(UserError, match="mixes kinds"):
        select_devices("0,0")


def test_solve_on_two_devices_has_one_devices_bits(device, pool):
    for solver in ("generation", "angle-integration"):
        cfg = make_config(solver=solver, **SWEEP)
        one = solve(cfg, device=device)
        two = pool_solve(cfg, pool)
        assert numbers(two) == numbers(one)
        assert len({r.value for r in one if r.feasible}) > 3      # a sweep of distinct numbers
    assert pool.device_labels == [device.label]


def test_api_solve_takes_a_device_list(device):
    """fpi_cl.solve(device="0,0") is the split run of `--device 0,0`: one device's numbers,
    the split in its provenance, the grid arrays as for one device."""
    import fpi_cl
    cfg = make_config(**SWEEP)
    one = fpi_cl.solve(cfg, device=device)
    two = fpi_cl.solve(cfg, device="0,0")
    assert numbers(two) == numbers(one)
    assert two.provenance["split"] == {"devices": 2}
    assert two.provenance["seed"] == one.provenance["seed"]
    np.testing.assert_array_equal(two.log10, one.log10)
    with pytest.raises(UserError, match="scheduler: each worker opens its own device"):
        fpi_cl.solve(cfg, device=device, scheduler="local:1")


def test_api_render_takes_a_device_list(device, tmp_path):
    """fpi_cl.render(device="0,0") returns one device's arrays (and writes its files), the
    split in the provenance."""
    import fpi_cl
    keys = dict(paths_per_pixel=100, seed=3, settings=["receiver.pixels=[10,7]", "segments=6"])
    one = fpi_cl.render("configs/render/demo.yaml", device=device, **keys)
    two = fpi_cl.render("configs/render/demo.yaml", device="0,0", **keys)
    assert np.array_equal(two.records, one.records)
    np.testing.assert_array_equal(two.log10, one.log10)
    assert two.statistics["provenance"]["split"] == {"devices": 2}
    written = fpi_cl.render("configs/render/demo.yaml", device="0,0", out=tmp_path, **keys)
    assert np.array_equal(written.records, one.records) and (tmp_path / "demo.json").exists()


def test_tiles_cover_the_image_in_powers_of_two():
    for n, workers in [(70, 2), (1, 2), (4096, 3), (9, 1)]:
        parts = tiles(n, workers)
        assert parts[0][0] == 0 and sum(c for _, c in parts) == n
        assert all(a + c == b for (a, c), (b, _) in zip(parts, parts[1:]))
        assert all(c & (c - 1) == 0 for _, c in parts[:-1])


def test_render_on_two_devices_has_one_devices_bits(device, pool):
    """10x7 pixels (tiles of 8, the last of 6), 7 passes; guided and generator samplers."""
    for sampler in ("guided", "generator"):
        scene = small_scene(sampler=sampler)
        one = Renderer(scene.config, device, media=scene.media).run()
        two = pool_render(scene, pool)
        assert np.array_equal(two.records, one.records)
        assert two.extra == one.extra and two.weights["max_error"] == one.weights["max_error"]
        assert np.isfinite(one.log10).sum() > 20


def test_a_render_cut_short_keeps_whole_passes(device, pool):
    """The time limit stops after a pass every tile has finished: the image is the fold of
    the first passes, as a one-device render of those passes."""
    scene = small_scene(spp=400)
    cut = pool_render(scene, pool, time_limit=1e-9)
    done = cut.extra["passes"]["done"]
    assert cut.extra["interrupted"] == "time limit" and 1 <= done < cut.extra["passes"]["planned"]
    r = Renderer(scene.config, device, media=scene.media)
    folded = logsum.PairwiseStream()
    for k in range(done):
        folded.push(r.tile_pass(k, 0, r.plane.n_pixels).records, 0)
    assert np.array_equal(cut.records, folded.total())


def test_ctrl_c_keeps_the_finished_conditions(device):
    """A Ctrl-C (here raised by the progress callback after some launches) cancels the rest;
    what finished is returned in condition order with one device's bits."""
    cfg = make_config(**{**SWEEP, "paths": 20000, "batch_paths": 4096})
    one = {(r.arclength, r.receiver_angle_deg): r for r in solve(cfg, device=device)}
    calls = []

    def progress(n):
        calls.append(n)
        if len(calls) == 25:
            raise KeyboardInterrupt
    p = DevicePool(open_devices("0,0"))
    try:
        with pytest.raises(Interrupted) as err:
            pool_solve(cfg, p, progress)
    finally:
        p.close()
    got = err.value.finished
    assert 0 < len(got) < len(one)
    want = [one[(r.arclength, r.receiver_angle_deg)] for r in got]
    assert numbers(got) == numbers(want)
    keys = [(r.arclength, r.receiver_angle_deg) for r in got]
    order = list(one)
    assert keys == sorted(keys, key=order.index)


def test_cli_device_list(tmp_path):
    cfg = tmp_path / "sweep.yaml"
    cfg.write_text(json.dumps({**make_config(**SWEEP).model_dump(exclude_none=True)}))
    a = invoke("solve", cfg, "--format", "json")
    b = invoke("solve", cfg, "--format", "json", "--device", "0,0")
    assert a.exit_code == 0 and b.exit_code == 0, (a.stderr, b.stderr)
    strip = lambda rows: [{k: v for k, v in r.items() if k not in TIMINGS} for r in rows]  # noqa: E731
    assert strip(json.loads(b.stdout)) == strip(json.loads(a.stdout))
    bad = invoke("solve", cfg, "--device", "0,7")
    assert bad.exit_code == 2 and bad.stderr.startswith("error: --device")


def test_cli_validate_on_two_devices(tmp_path):
    """A study's tables (every cell's numbers) do not depend on the device count."""
    import yaml
    study = dict(segments=5, paths=4096, seed=3, weights=["fpi-rt"],
                 methods=["generation-measure", "angles-uniform"],
                 medium=dict(sigma_a=0.004, sigma_b=0.1, mu=1.0, epsilon=0.075),
                 source=dict(position=[0, 0, 0], direction=[1, 0, 0]),
                 receiver=dict(position=[10, 0, 0], direction=[1, 0, 0]),
                 sweep=dict(arclength=[11, 16, 20], receiver_angle_deg=[0, 135]))
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump(study))
    reports = []
    for extra in ([], ["--device", "0,0"]):
        out = tmp_path / f"out{len(reports)}"
        result = invoke("validate", path, "--out", out, *extra)
        assert result.exit_code == 0, result.stderr
        reports.append(json.loads((out / "validation.json").read_text()))

    def tables(report):
        return [[{k: v for k, v in cell.items() if k not in TIMINGS} for cell in t["cells"]]
                for t in report[0]["tables"]]
    assert tables(reports[1]) == tables(reports[0]) and len(tables(reports[0])) == 2
    assert reports[1][0]["device"].startswith("2 × ")


def test_path_blocks_merge_to_the_whole_record(device):
    """GenerationSolver.reduce over aligned blocks of one condition's paths (the last one
    short, paths not a multiple of 16), merged in path order: the one-run record's bits."""
    from fpi_cl.model.weights import weight_setup
    from fpi_cl.solvers.generation import GenerationSolver
    from tests.helpers import first_bc
    cfg = make_config(segments=18, paths=200_003, seed=11, batch_paths=1 << 14)
    bc = first_bc(cfg)
    solver = GenerationSolver(cfg, device)
    ws = weight_setup(cfg, bc)
    whole = solver.reduce(bc, ws, cfg.paths, cfg.seed).records[0]
    for block in (1 << 12, 1 << 13):
        stream = logsum.PairwiseStream()
        for b in range(-(-(-(-cfg.paths // 16)) // block)):
            stream.push(solver.reduce(bc, ws, cfg.paths, cfg.seed, block, b).records[0],
                        block.bit_length() - 1)
        assert np.array_equal(stream.total(), whole)
    assert whole[3] == cfg.paths


def test_one_condition_split_over_two_devices(device, pool):
    from fpi_cl.distributed.run import path_blocks
    cfg = make_config(segments=18, paths=200_003, seed=11)
    assert path_blocks(cfg, 1, pool.workers) == 1 << 12       # 4 blocks, the last short
    assert numbers(pool_solve(cfg, pool)) == numbers(solve(cfg, device=device))
    sweep = make_config(segments=6, paths=100_000, seed=2,
                        sweep=dict(arclength=[10.5, 13], receiver_angle_deg=[0, 170]))
    assert path_blocks(sweep, 3, pool.workers) is not None
    assert numbers(pool_solve(sweep, pool)) == numbers(solve(sweep, device=device))


def test_cli_render_on_two_devices(tmp_path):
    args = ["render", "configs/render/demo.yaml", "--paths-per-pixel", "32",
            "--set", "receiver.pixels=[8,6]", "--set", "segments=6"]
    one = invoke(*args, "--out", tmp_path / "one")
    two = invoke(*args, "--out", tmp_path / "two", "--device", "0,0")
    assert one.exit_code == 0 and two.exit_code == 0, (one.stderr, two.stderr)
    assert (tmp_path / "two/demo.png").read_bytes() == (tmp_path / "one/demo.png").read_bytes()
    a, b = (json.loads((tmp_path / d / "demo.json").read_text()) for d in ("one", "two"))
    assert b["device"].startswith("2 × ")
    same = ("error", "value", "weights", "passes")
    assert [b[k] for k in same] == [a[k] for k in same]
