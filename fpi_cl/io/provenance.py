"""Provenance of an output (docs/method.md §7): what made a number, so it can be traced to
its run. The same record goes into solve JSON (each result's `provenance`) and CSV (a `#`
header comment), validation.json (each study's), a render's NAME.json and EXR headers,
perturb-diagnostics' summary.json and perturb-coiling's rows (`provenance`), and the Python
API's results (`.provenance`); bench's rows carry `run_record`, the config-free part:

  fpi_cl_version  the package version (fpi_cl.__version__)
  config          the resolved config (every default filled in; it reads back, through the
                  config's parser, to the same config that ran)
  config_file     the file it was read from (null for a config given as data)
  seed            the Philox key of the run
  device          name, platform and type (CPU, GPU, accelerator) of the OpenCL device
  started_utc     when the run started, ISO 8601 in UTC
  wall_seconds    wall-clock seconds from that start to the output
  host, python    the machine's name and the Python version
"""
from __future__ import annotations

import datetime
import platform
import time
from typing import Optional


class RunClock:
    """The start of a run: the UTC time and a monotonic clock for its wall seconds."""

    def __init__(self):
        self.started = datetime.datetime.now(datetime.timezone.utc)
        self._t0 = time.perf_counter()

    @property
    def started_utc(self) -> str:
        return self.started.isoformat(timespec="milliseconds")

    def wall_seconds(self) -> float:
        return time.perf_counter() - self._t0


def device_type(dev) -> str:
    """'GPU', 'CPU' or 'accelerator' (else OpenCL's own name) of a pyopencl device."""
    import pyopencl as cl
    for flag, name in ((cl.device_type.GPU, "GPU"), (cl.device_type.CPU, "CPU"),
                       (cl.device_type.ACCELERATOR, "accelerator")):
        if dev.type & flag:
            return name
    return cl.device_type.to_string(dev.type)


def device_info(device) -> Optional[dict]:
    """name, platform and type of a Device (fpi_cl.device.opencl) or a pyopencl device;
    a plain label (a string) gives its name only."""
    if device is None:
        return None
    dev = getattr(device, "device", device)
    if dev is None or isinstance(dev, str):     # a Dask pool's device is its workers' label
        return None if dev is None else {"name": dev, "platform": None, "type": None}
    return {"name": dev.name.strip(), "platform": dev.platform.name.strip(), "type": device_type(dev)}


def run_record(device, clock: RunClock, **extra) -> dict:
    """The part of a provenance record that needs no config (fpi-cl bench's rows: each
    measurement has its own): version, device, start, wall seconds, host, python."""
    from fpi_cl import __version__
    return {"fpi_cl_version": __version__, "device": device_info(device),
            "started_utc": clock.started_utc, "wall_seconds": clock.wall_seconds(),
            "host": platform.node(), "python": platform.python_version(), **extra}


def provenance(config, device, clock: RunClock, config_file: Optional[str] = None,
               **extra) -> dict:
    """The provenance record of an output of a run of `config` on `device` that started at
    `clock` (wall seconds up to now); `extra` keys follow the fixed ones."""
    from fpi_cl import __version__
    return {"fpi_cl_version": __version__,
            "config_file": None if config_file is None else str(config_file),
            "config": config.model_dump(mode="json"),
            "seed": config.seed,
            "device": device_info(device),
            "started_utc": clock.started_utc,
            "wall_seconds": clock.wall_seconds(),
            "host": platform.node(),
            "python": platform.python_version(),
            **extra}


def summary_line(record: dict) -> str:
    """One human line of a record (the CSV's first comment)."""
    dev = record.get("device") or {}
    where = dev.get("name") or "no device"
    if dev.get("platform"):
        where += f" ({dev['platform']}, {dev.get('type')})"
    return (f"fpi-cl {record['fpi_cl_version']}; seed {record['seed']}; device {where}; "
            f"started {record['started_utc']}, {record['wall_seconds']:.3f} s")
