"""`fpi-cl devices`: the OpenCL devices, numbered for --device."""
from __future__ import annotations

import click

from fpi_cl.errors import UserError


def _device_type(cl, dev) -> str:
    from fpi_cl.io.provenance import device_type
    return device_type(dev)


def device_record(cl, index, plat, dev, default: bool) -> dict:
    """What `devices --format json` gives for one device (its index for --device)."""
    return {"index": index, "default": bool(default), "name": dev.name.strip(),
            "platform": plat.name.strip(), "type": _device_type(cl, dev),
            "vendor": dev.vendor.strip(), "version": dev.version.strip(),
            "driver_version": dev.driver_version.strip(),
            "compute_units": int(dev.max_compute_units),
            "global_memory_bytes": int(dev.global_mem_size),
            "max_allocation_bytes": int(dev.max_mem_alloc_size),
            "double": bool(dev.double_fp_config)}


@click.command()
@click.option("--format", "fmt", type=click.Choice(["table", "json"]), default="table",
              show_default=True, help="json: one object per device, for scripts.")
def devices(fmt):
    """List OpenCL platforms and devices, numbered for --device."""
    import pyopencl as cl

    from fpi_cl.device import opencl as devmod
    found = devmod.all_devices()
    if not found:
        raise UserError("no OpenCL device found (is an ICD such as pocl-opencl-icd installed?)")
    try:
        default = devmod.select_device(None)
    except UserError:
        default = None      # a bad PYOPENCL_CTX only matters to runs without --device
    if fmt == "json":
        import json
        click.echo(json.dumps([device_record(cl, i, plat, dev, dev == default)
                               for i, (plat, dev) in enumerate(found)], indent=2))
        return
    rows = []
    for i, (plat, dev) in enumerate(found):
        rows.append((str(i) + ("*" if dev == default else ""), dev.name.strip(), plat.name.strip(),
                     _device_type(cl, dev), str(dev.max_compute_units),
                     f"{dev.global_mem_size / 2 ** 30:.1f} GiB",
                     "yes" if dev.double_fp_config else "no"))
    heads = ("#", "device", "platform", "type", "units", "memory", "double")
    widths = [max(len(h), *(len(r[k]) for r in rows)) for k, h in enumerate(heads)]
    click.echo("  ".join(h.ljust(w) for h, w in zip(heads, widths)).rstrip())
    for r in rows:
        click.echo("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
    if default is not None:
        click.echo("* used without --device (PYOPENCL_CTX, else the first GPU, else the first CPU)")


COMMANDS = [devices]
