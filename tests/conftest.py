"""Shared fixtures. Tests run on the OpenCL device fpi-cl would pick (PoCL here): set
PYOPENCL_CTX or FPI_CL_TEST_DEVICE to choose another.

Markers (setup.cfg): `opencl` for tests that need a device, `slow` for those over ~20 s;
`pytest -m "not opencl"` runs the host-only tests. Tests that use OpenCL without the
`device` fixture (CLI solves and renders, fpi_cl.solve) carry the marker themselves;
every test that requests `device` gets it here too, so a new one cannot be missed."""
from __future__ import annotations

import os

import pytest

from fpi_cl.device.opencl import open_device


@pytest.hookimpl(tryfirst=True)     # before -m deselects
def pytest_collection_modifyitems(config, items):
    for item in items:
        if "device" in getattr(item, "fixturenames", ()) and item.get_closest_marker("opencl") is None:
            item.add_marker(pytest.mark.opencl)


@pytest.fixture(scope="session")
def device():
    return open_device(os.environ.get("FPI_CL_TEST_DEVICE"))
