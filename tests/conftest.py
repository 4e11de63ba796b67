"""Shared fixtures. Tests run on the OpenCL device fpi-cl would pick (PoCL here): set
PYOPENCL_CTX or FPI_CL_TEST_DEVICE to choose another."""
from __future__ import annotations

import os

import pytest

from fpi_cl.device.opencl import open_device


@pytest.fixture(scope="session")
def device():
    return open_device(os.environ.get("FPI_CL_TEST_DEVICE"))
