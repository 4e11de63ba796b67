"""Every kernel header compiles on its own: a program that is nothing but
`#include "<header>"` builds, so each header includes what it uses and no program relies
on an unwritten include order. Each header gets only the build options it documents as
required; the rest have defaults.

Both precisions at 1 lane (GPUs) and 16 (CPU floats); real.clh and philox.clh, which
hold the lane machinery, at every lane count."""
from __future__ import annotations

import pyopencl as cl
import pytest

from fpi_cl.device.opencl import KERNEL_DIR
from fpi_cl.model.plan import build_defines

pytestmark = pytest.mark.opencl

N_FREE = 10
PLAN = build_defines(N_FREE)   # FPI_N_FREE and the generator's plan

# The build options a header documents as required (no default), by header.
REQUIRED = {
    "sink.clh": {"FPI_N_FREE": N_FREE},
    "crankshaft.clh": {"FPI_N_FREE": N_FREE},
    "paths.clh": PLAN,
    "generation.clh": PLAN,
    "generate_kernel.clh": {**PLAN, "FPI_CHUNK": 16},
    "render.clh": {**PLAN, "FPI_SEGMENTS": N_FREE + 2},
}

HEADERS = sorted(p.name for p in KERNEL_DIR.glob("*.clh"))
LANE_HEADERS = ("real.clh", "philox.clh")
CASES = ([(h, d, lanes) for h in HEADERS for d in (0, 1) for lanes in (1, 16)]
         + [(h, d, lanes) for h in LANE_HEADERS for d in (0, 1) for lanes in (2, 4, 8)])


def build_alone(device, header: str, double: int, lanes: int):
    defines = {"FPI_DOUBLE": double, "FPI_LANES": lanes, **REQUIRED.get(header, {})}
    options = [f"-I{KERNEL_DIR}"] + [f"-D{k}={v}" for k, v in sorted(defines.items())]
    program = cl.Program(device.context, f'#include "{header}"\n')
    try:
        program.build(options=options)
    except cl.RuntimeError as err:
        pytest.fail(f"{header} (FPI_DOUBLE={double}, FPI_LANES={lanes}) does not build on its own; "
                    f"the options it needs: {REQUIRED.get(header, {})}\n{err}")
    return program.get_build_info(device.device, cl.program_build_info.LOG)


def test_headers_found():
    assert {"real.clh", "records.clh", "proposals.clh", "paths.clh"} <= set(HEADERS)


@pytest.mark.parametrize("header, double, lanes", CASES,
                         ids=[f"{h}-{'double' if d else 'float'}-L{n}" for h, d, n in CASES])
def test_header_builds_alone(device, header, double, lanes):
    if double and not device.has_double:
        pytest.skip(f"{device.label} has no double precision")
    log = build_alone(device, header, double, lanes)
    assert "warning" not in log.lower(), f"{header}: the build warns\n{log}"
