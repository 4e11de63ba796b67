"""The kernel host binds arguments by the kernel's own names and types: a missing,
unknown or misspelt argument is an error before anything runs, and scalars take the
declared type (the argument order lives only in the kernel source)."""
from __future__ import annotations

import numpy as np
import pytest

from fpi_cl.device.host import AdaptiveSize, LAUNCH_SECONDS, first_launch_items
from fpi_cl.model.weights import weight_setup
from fpi_cl.solvers.generation import GenerationSolver
from tests.helpers import first_bc, make_config

@pytest.fixture(scope="module")
def generate(device):
    cfg = make_config(segments=6)
    solver = GenerationSolver(cfg, device)
    bc = first_bc(cfg)
    ws = weight_setup(cfg, bc)
    args = {"first_chunk": 0, "n_paths": 16, **solver.bc_args(bc, 1, 0), **solver.weight_args(ws)}
    return solver.generate_kernel(ws), args


@pytest.mark.opencl
def test_kernel_arguments_come_from_the_source(generate):
    kernel, _ = generate
    names = kernel.arg_names
    assert names[:5] == ["first_chunk", "n_paths", "key_lo", "key_hi", "stream"]
    assert names[-2:] == ["group_records", "scratch"]
    assert "weight_table" in names and "weight_sw_alpha" in names


@pytest.mark.opencl
def test_missing_and_unknown_arguments_are_errors(generate):
    kernel, args = generate
    with pytest.raises(TypeError, match="missing arguments.*group_records"):
        kernel.bind(args)
    with pytest.raises(TypeError, match="unknown.*n_path\\b"):
        kernel.bind({**args, "n_path": 16, "group_records": None, "scratch": None})


@pytest.mark.opencl
def test_scalars_take_the_declared_types(generate, device):
    kernel, args = generate
    bound = dict(zip(kernel.arg_names, kernel.bind({**args, "group_records": None, "scratch": None})))
    assert bound["first_chunk"].dtype == np.uint64 and bound["stream"].dtype == np.uint32
    real = np.float64 if kernel.host.precision == "double" else np.float32
    assert bound["weight_c0"].dtype == real and bound["weight_t_last"].dtype == np.int32
    assert tuple(bound["q4"].tolist())[3] == pytest.approx(args["q4"][1])   # (q, slack) packs w


def test_adaptive_launch_size():
    size = AdaptiveSize(1024, 64, 1 << 22)
    size.update(LAUNCH_SECONDS[0] / 2)
    assert size.value == 2048
    size.update(LAUNCH_SECONDS[1] * 2)
    size.update(LAUNCH_SECONDS[1] * 2)
    assert size.value == 512
    fixed = first_launch_items(batch_paths=16 * 1000, group=64)     # rounds down to 2^9 items
    fixed.update(0.0)
    assert fixed.value == 512
